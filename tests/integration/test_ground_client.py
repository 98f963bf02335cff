"""The one ground-station client (groundstation.ground.client) against a simulator on real zenoh (loopback):
discovery, setpoints stamped with one rising seq, parameters with the vehicle's confirmation, STOP."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from groundstation.ground.client import GroundClient
from groundstation.infra import protocol
from groundstation.infra.bus import Bus, BusConfig, open_session, wait_for
from groundstation.vehicle.sim_node import SimNode
from sim.params import neutral
from sim.vehicle import Vehicle, VehicleConfig
from tests.support.bus import StateLog
from tests.support.ports import free_port

VID = "clientfish"


@pytest.fixture
def sim_bus() -> Iterator[Bus]:
    """A listening bus with a simulated vehicle on it."""
    bus = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    node = SimNode(bus, VID, Vehicle(neutral(), VehicleConfig(seed=0))).start()
    try:
        yield bus
    finally:
        node.stop()
        bus.close()


def test_the_client_finds_commands_tunes_and_stops_a_vehicle(sim_bus: Bus) -> None:
    log = StateLog(sim_bus, VID)
    with GroundClient(sim_bus, prefix="client") as gs:
        assert wait_for(lambda: VID in gs.vehicles(), 10.0), gs.vehicles()
        sent = [gs.send_setpoint(VID, protocol.Setpoint(mode="roll_hold", roll_ref=0.2)) for _ in range(3)]
        assert [sp.seq for sp in sent] == [1, 2, 3] and {sp.gs_id for sp in sent} == {gs.gs_id}
        assert gs.sent_setpoints == 3 and gs.last_setpoint == sent[-1]
        assert log.wait(lambda s: s.last_cmd_from == gs.gs_id and s.mode == "roll_hold"
                        and s.roll_ref == pytest.approx(0.2), 10.0) is not None
        assert gs.sim_command(VID, "noise", 1.0).seq == 4  # one seq for every command of this station

        confirmed = gs.set_param(VID, "ROLL_KP", 0.5)
        assert confirmed.value == pytest.approx(0.5) and confirmed.error is None and confirmed.spec is not None
        assert gs.get_param(VID, "ROLL_KP").value == confirmed.value
        assert "ROLL_KP" in gs.list_params(VID)
        refused = gs.set_param(VID, "ROLL_KP", 1e6)  # outside the vehicle's range: refused with its reason
        assert refused.value is None and refused.error is not None and "outside" in refused.error
        assert gs.get_param(VID, "ROLL_KP").value == confirmed.value
        unknown = gs.get_param(VID, "NO_SUCH_PARAM")
        assert unknown.value is None and unknown.error

        assert gs.on_holder(VID) == (False, "its info says tethered: no")
        gs.stop(VID)
        assert log.wait(lambda s: s.mode == "idle" and s.last_cmd_from == gs.gs_id, 10.0) is not None


def test_a_setpoint_outside_the_contract_is_refused_unsent(sim_bus: Bus) -> None:
    with GroundClient(sim_bus, prefix="client", announce=False) as gs:
        with pytest.raises(protocol.ProtocolError, match="roll_ref"):
            gs.send_setpoint(VID, protocol.Setpoint(mode="roll_hold", roll_ref=3.0))
        assert gs.sent_setpoints == 0 and gs.last_setpoint is None
        sent = gs.send_setpoint(VID, protocol.clamp_setpoint(protocol.Setpoint(mode="roll_hold", roll_ref=3.0)))
        assert sent.roll_ref == pytest.approx(protocol.SETPOINT_RANGES["roll_ref"][1])
