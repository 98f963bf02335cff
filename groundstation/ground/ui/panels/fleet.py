"""Fleet tab: every vehicle on the bus in one table, a picker for the one every panel follows, and
the other vehicles drawn in the tank as small markers.

Why: several vehicles and several ground stations share one zenoh network (docs/design.md); an operator
must see who is there, how their links are, and who last commanded each one (State.last_cmd_from:
two dashboards flying the same vehicle see each other's setpoints and who sent them). The table is
fed from `ctx.fleet` only (the bus snapshots the dashboard already keeps). A small thread refreshes
the markers and the table at 2 Hz, writing only what changed (the markers are in the shared scene, and
every scene message makes each browser render: docs/design.md "Rendering budget"); markers of vehicles that are
gone (liveliness lost or no State for TELEMETRY_LOST_AFTER_S) or that are now selected are removed.
"""

from __future__ import annotations

import html
import logging
import math
import threading
from typing import TYPE_CHECKING, TypedDict

from groundstation.ground.telemetry import TelemetrySnapshot
from groundstation.ground.ui import assets
from groundstation.ground.ui.context import UiContext
from groundstation.infra.protocol import State
from sim.frames import euler_to_quat

if TYPE_CHECKING:
    import viser

    from groundstation.ground.ui.geometry import Quat

log = logging.getLogger(__name__)

NO_VEHICLE = "(none)"
MARKER_HZ = 2.0
TABLE_EVERY = 1  # marker ticks per table refresh (2 Hz)
PREFIX = "/fleet"
MARKER_COLOURS = ((255, 140, 60), (120, 200, 90), (200, 110, 220), (240, 210, 70), (90, 200, 210))
MARKER_SCALE = 0.8  # of the selected fish's size: the others read as "other vehicles" at a glance


def _row_status(snap: TelemetrySnapshot) -> tuple[str, str]:
    if snap.lost:
        return "LOST", "#e53935"
    if snap.failsafe:
        return "FAILSAFE", "#fb8c00"
    return "OK", "#43a047"


class FleetRow(TypedDict):
    """One vehicle as the fleet table shows it."""

    vid: str
    source: str
    rate_hz: float
    link: str
    mode: str
    roll_deg: float  # NaN before its first State
    yaw_deg: float
    last_cmd_from: str
    selected: bool
    snap: TelemetrySnapshot


class FleetPanel:
    def __init__(self, ctx: UiContext) -> None:
        self.ctx = ctx
        self._lock = threading.Lock()
        self._quiet = threading.local()
        self.markers: dict[str, viser.FrameHandle] = {}  # vid -> scene frame under /fleet/<vid>
        self._sent: dict[str, tuple[tuple[float, float, float], Quat]] = {}  # vid -> (position, wxyz) last written
        self._colour: dict[str, tuple[int, int, int]] = {}
        self._stop = threading.Event()
        gui = ctx.server.gui
        self.note = gui.add_html('<div style="font-size:0.8em;opacity:0.8">Every vehicle on the bus. The '
                                 'selected one is flown and shown by all tabs; the others appear in the tank '
                                 'as small coloured fish.</div>')
        self.picker = gui.add_dropdown("Fly vehicle", (NO_VEHICLE,), initial_value=NO_VEHICLE,
                                       hint="select the vehicle every tab commands and shows")
        self.table = gui.add_html("")
        self.show_others = gui.add_checkbox("Show other vehicles in the tank", True)
        self.picker.on_update(lambda _e: self._on_pick())
        ctx.selection.on_change(lambda _vid: self._sync_picker(value=True))
        ctx.fleet.on_change(self._sync_picker)
        self._table_html = ""
        self._sync_picker(value=True)
        self._thread = threading.Thread(target=self._run, name="ui-fleet", daemon=True)
        self._thread.start()

    # -- selection ---------------------------------------------------------------------------------------
    def _on_pick(self) -> None:
        if getattr(self._quiet, "on", False):
            return
        value = self.picker.value
        self.ctx.selection.set(None if value == NO_VEHICLE else value)

    def _sync_picker(self, value: bool = False) -> None:
        """Options follow the fleet; the shown value follows the selection only when the selection
        changes (`value`), so a periodic refresh never races an operator's pick."""
        vids = self.ctx.fleet.vids()
        options = tuple(vids) if vids else (NO_VEHICLE,)
        current = self.ctx.selection.vid
        self._quiet.on = True
        try:
            with self._lock:
                if tuple(self.picker.options) != options:
                    self.picker.options = options  # viser keeps the value if it is still an option
                    value = True
                if value:
                    want = current if current in options else NO_VEHICLE if not vids else None
                    if want is not None and self.picker.value != want:
                        self.picker.value = want
        finally:
            self._quiet.on = False

    def select(self, vid: str) -> None:
        """Select `vid` as from the picker (scripts, tests)."""
        self.picker.value = vid

    # -- table --------------------------------------------------------------------------------------------
    def table_rows(self) -> list[FleetRow]:
        """One dict per vehicle: what the table shows (also for tests and scripts)."""
        rows: list[FleetRow] = []
        selected = self.ctx.selection.vid
        for vid in self.ctx.fleet.vids():
            track = self.ctx.fleet.get(vid)
            if track is None:
                continue
            snap = track.snapshot()
            s: State | None = track.latest
            rows.append({"vid": vid, "source": snap.source, "rate_hz": snap.rate_hz, "link": _row_status(snap)[0],
                         "mode": snap.mode, "roll_deg": math.degrees(s.roll) if s is not None else math.nan,
                         "yaw_deg": math.degrees(s.yaw) if s is not None else math.nan,
                         "last_cmd_from": s.last_cmd_from if s is not None else "",
                         "selected": vid == selected, "snap": snap})
        return rows

    def table_html(self) -> str:
        rows = self.table_rows()
        if not rows:
            return '<div style="font-size:0.8em;opacity:0.7">no vehicle on the bus yet</div>'
        me = self.ctx.link.gs_id
        out = []
        for r in rows:
            status, colour = _row_status(r["snap"])
            sender = r["last_cmd_from"]
            who = ("&ndash;" if not sender else
                   "<b>you</b>" if sender == me else f'<span style="color:#fb8c00">{html.escape(sender)}</span>')
            bg = "background:rgba(40,110,190,0.28);" if r["selected"] else ""
            att = ("&ndash;" if math.isnan(r["roll_deg"]) else f"{r['roll_deg']:+.0f}/{r['yaw_deg']:+.0f}")
            out.append(
                f'<tr style="{bg}"><td>{"&#9656; " if r["selected"] else ""}<b>{html.escape(r["vid"])}</b></td>'
                f'<td>{html.escape(r["source"])}</td><td style="text-align:right">{r["rate_hz"]:.0f}</td>'
                f'<td style="color:{colour}">{status}</td><td>{html.escape(r["mode"])}</td>'
                f'<td style="text-align:right;padding-right:0.5em">{att}</td><td>{who}</td></tr>')
        return ('<table style="width:100%;font-size:0.72em;border-collapse:collapse;margin:0 0.4em">'
                '<tr style="opacity:0.7"><th style="text-align:left">id</th><th style="text-align:left">src</th>'
                '<th>Hz</th><th style="text-align:left">link</th><th style="text-align:left">mode</th>'
                '<th>roll/yaw&deg;</th><th style="text-align:left">last cmd</th></tr>' + "".join(out) + "</table>")

    # -- scene markers ------------------------------------------------------------------------------------
    def _marker(self, vid: str) -> viser.FrameHandle:
        m = self.markers.get(vid)
        if m is None:
            scene = self.ctx.server.scene
            a = assets.boxfish_light()  # software WebGL pays per triangle (scene.py)
            colour = self._colour.setdefault(vid, MARKER_COLOURS[len(self._colour) % len(MARKER_COLOURS)])
            m = scene.add_frame(f"{PREFIX}/{vid}", show_axes=False)
            scene.add_mesh_simple(f"{PREFIX}/{vid}/hull", a.ghost_vertices * MARKER_SCALE, a.ghost_faces,
                                  color=colour, opacity=0.85, flat_shading=False)
            scene.add_label(f"{PREFIX}/{vid}/label", vid, position=(0.0, 0.0, -0.05))
            self.markers[vid] = m
        return m

    def _remove(self, vid: str) -> None:
        m = self.markers.pop(vid, None)
        self._sent.pop(vid, None)
        if m is not None:
            m.remove()

    def update_markers(self) -> None:
        """Draw every live, non-selected vehicle that reports a position; drop the rest."""
        selected = self.ctx.selection.vid
        want: dict[str, State] = {}
        if self.show_others.value:
            for vid in self.ctx.fleet.vids():
                track = self.ctx.fleet.get(vid)
                if vid == selected or track is None:
                    continue
                s = track.latest
                if s is None or s.x is None or s.y is None or s.z is None or track.snapshot().lost:
                    continue
                want[vid] = s
        with self._lock:
            for vid in [v for v in self.markers if v not in want]:
                self._remove(vid)
            for vid, s in want.items():
                m = self._marker(vid)
                pose = ((float(s.x), float(s.y), float(s.z)), euler_to_quat(s.roll, s.pitch, s.yaw))  # type: ignore[arg-type]
                if pose != self._sent.get(vid):  # a still vehicle costs no message
                    self._sent[vid] = pose
                    m.position, m.wxyz = pose

    # -- loop -----------------------------------------------------------------------------------------------
    def _run(self) -> None:
        tick = 0
        while not self._stop.wait(1.0 / MARKER_HZ):
            if tick % 10 == 0 and not self._dashboard_alive():
                break
            try:
                with self.ctx.server.atomic():
                    self.update_markers()
                    if tick % TABLE_EVERY == 0:
                        self._sync_picker()
                        content = self.table_html()
                        if content != self._table_html:
                            self._table_html = content
                            self.table.content = content
            except Exception:
                log.exception("fleet panel refresh failed")
            tick += 1

    def _dashboard_alive(self) -> bool:
        """The dashboard stops by shutting its executor down: then this thread ends too."""
        try:
            self.ctx.submit(lambda: None)
        except RuntimeError:
            return False
        return True

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
