"""The vehicle side: what a fish (simulated or real) offers on the bus.

sim_node serves the simulator as a vehicle, endpoint is the one vehicle endpoint both it and the MAVLink
bridge stand behind (setpoints, parameters, STOP, telemetry under the contract of groundstation.infra.protocol),
mavlink is the real robot's link (bridge) and its software-in-the-loop twin (sitl).
"""
