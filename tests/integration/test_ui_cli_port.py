"""`boxfish ui --connect` to an endpoint nothing answers at, as real processes: it says so, then sees the
vehicle that comes later. (The busy --port refusal: tests/integration/test_ui_cli.py.)

zenoh opens a peer session whatever its connect endpoints do and retries them in the background, so the
only sign of a mistyped --connect would be a dashboard that waits in silence; the warning comes from the
session's own links (groundstation.ground.ui.gateway.VehicleLink.unanswered; the matching and the card's
wording: tests/unit/test_connect_check.py).
"""

from __future__ import annotations

import re
import signal

from groundstation.ground.ui.gateway import CONNECT_GRACE_S
from tests.support.child import Child, wait_until
from tests.support.ports import free_port

WARN_BOUND_S = 30.0  # the warning is due CONNECT_GRACE_S after start; a bound that holds under load


def test_ui_connect_to_nothing_warns_then_sees_the_vehicle_that_comes() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ui = Child.boxfish("ui", "--connect", endpoint, "--port", str(free_port()), name="ui")
    sim: Child | None = None
    try:
        ui.wait_line("boxfish dashboard:")
        warning = ui.wait_match(re.compile(r"^boxfish ui: warning: nothing answers at (\S+): no zenoh link after "
                                           r"(\d+) s"), WARN_BOUND_S)
        assert warning.group(1) == endpoint and float(warning.group(2)) == CONNECT_GRACE_S, warning.string
        assert ui.alive(), ui.output()  # a warning, not an exit: the dashboard keeps trying
        sim = Child.boxfish("sim", "--listen", endpoint, name="sim")
        sim.wait_line("listening on " + endpoint)
        ui.wait_line(f"boxfish ui: {endpoint} answers now")
        assert ui.output().count("nothing answers at") == 1, ui.output()  # said once, not every tick
        for child in (ui, sim):
            child.signal(signal.SIGTERM)
            assert wait_until(lambda c=child: not c.alive(), 10.0), child.output()
            assert "Traceback" not in child.output(), child.output()
    finally:
        ui.close()
        if sim is not None:
            sim.close()


def test_ui_connect_to_a_live_sim_says_nothing_of_the_kind() -> None:
    """The other side: an endpoint that answers gives no warning (so the warning is not always printed)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sim = Child.boxfish("sim", "--listen", endpoint, name="sim")
    ui: Child | None = None
    try:
        sim.wait_line("listening on " + endpoint)
        ui = Child.boxfish("ui", "--connect", endpoint, "--port", str(free_port()), "--duration",
                           str(CONNECT_GRACE_S + 5.0), name="ui")
        assert wait_until(lambda: not ui.alive(), 90.0), ui.output()  # ran its --duration past the grace
        assert ui.proc.returncode == 0 and "boxfish dashboard:" in ui.output(), ui.output()
        assert "nothing answers" not in ui.output(), ui.output()
    finally:
        if ui is not None:
            ui.close()
        sim.close()
