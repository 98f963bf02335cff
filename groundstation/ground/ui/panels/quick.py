"""The main panel's always-visible actions: STOP, Reset fish (with an optional auto-reset on wall
contact), heading/roll nudges and the key help line.

Why on the main panel and not in a tab: an operator must be able to stop the vehicle whatever tab is
open, and a new user whose simulated fish is stuck at a wall should find the reset without looking
for it. The keys (groundstation/ground/ui/page_script.py) click these very buttons.

Auto-reset is off by default: a wall contact is information (a controller that steers into a wall,
a tank too small for a turn), a real robot cannot be reset, and a reset restarts the vehicle's clock,
estimator and calibration under a running recording or identification. The untouched first minute
needs no reset (the in-process simulator circles the tank centre, docs/design.md). Switched on, it
resets the simulated fish at most once per AUTO_RESET_HOLDOFF_S and says so in a notification.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from groundstation.ground.telemetry import TelemetrySnapshot
from groundstation.ground.ui import page_script
from groundstation.ground.ui.context import UiContext
from groundstation.infra.protocol import Flags

log = logging.getLogger(__name__)

AUTO_RESET_HOLDOFF_S = 5.0  # a fish just reset needs a moment to leave the wall's flag behind


class QuickPanel:
    def __init__(self, ctx: UiContext, *, stop: Callable[[], None], nudge: Callable[[str], None],
                 reset: Callable[[], None]) -> None:
        self.ctx = ctx
        self._reset_fn = reset
        self._last_auto = -1e9
        self.auto_resets = 0
        gui = ctx.server.gui
        self.stop = gui.add_button(f"{page_script.STOP_LABEL}  (Space / Esc)", color="red",
                                   hint="Sends mode idle to the selected vehicle (fins beat symmetrically)")
        self.reset = gui.add_button("Reset fish", color="gray",
                                    hint="Simulator: back to the start position at rest, start-up calibration "
                                         "again; keeps the setpoint and the parameters")
        self.auto_reset = gui.add_checkbox("Auto-reset on wall contact", False,
                                           hint="Simulator only: reset the fish when it touches a wall, the floor "
                                                "or the surface (off: a contact is shown in the link card)")
        self.nudge = gui.add_button_group("Nudge", tuple(page_script.NUDGES.values()))
        self.help = gui.add_html(f'<div data-keys-help="1" style="font-size:0.72em;opacity:0.8;padding:0 0 4px '
                                 f'0">{page_script.HELP}</div>')
        self.stop.on_click(lambda _e: stop())
        self.reset.on_click(lambda _e: self._reset())
        self.nudge.on_click(lambda _e: nudge(str(self.nudge.value)))
        self._is_sim: bool | None = None

    def _reset(self) -> None:
        if self.ctx.vid is not None:
            self._reset_fn()

    def refresh(self, link: TelemetrySnapshot | None) -> None:
        """UI-loop tick (10 Hz): Reset only for a simulator; the auto-reset watch."""
        is_sim = link is not None and link.source == "sim"
        if is_sim != self._is_sim:
            self._is_sim = is_sim
            self.reset.disabled = not is_sim
            self.auto_reset.disabled = not is_sim
        if not (is_sim and link is not None and self.auto_reset.value and link.flags & Flags.CONTACT):
            return
        now = time.monotonic()
        if now - self._last_auto < AUTO_RESET_HOLDOFF_S:
            return
        self._last_auto = now
        self.auto_resets += 1
        self._reset_fn()
        self.notify("Fish reset", f"{link.vid} touched the tank (wall, floor or surface): auto-reset to its "
                                  "start position. Untick 'Auto-reset on wall contact' to keep it there.")

    def notify(self, title: str, body: str) -> None:
        for client in list(self.ctx.server.get_clients().values()):
            try:
                client.add_notification(title, body, auto_close_seconds=6.0, color="orange")
            except Exception:  # a page that is just closing
                log.debug("notification not shown", exc_info=True)


def nudge_of(label: str) -> tuple[str, float] | None:
    """('yaw' | 'roll', degrees) of a nudge button label (None for anything else)."""
    for axis, step in (("yaw", page_script.NUDGE_YAW_DEG), ("roll", page_script.NUDGE_ROLL_DEG)):
        if label == f"{axis} -{step:g}°":
            return axis, -step
        if label == f"{axis} +{step:g}°":
            return axis, step
    return None
