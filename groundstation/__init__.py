"""Everything that talks: the zenoh bus, the sim node, the MAVLink bridge, the dashboard, recording."""
