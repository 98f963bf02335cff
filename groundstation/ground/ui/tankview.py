"""Tank overview: a top view (x-y, like the paper's Fig. 15) and a side view (x-z) of the tank, with
the selected fish's trail, its heading and the heading setpoint, and the other vehicles of the fleet.

Why SVG in an HTML element: the 3D view follows the fish, so the tank and where the fish is in it
are off screen; an overview must be cheap to draw on any machine. An SVG of a few hundred points is
drawn by the browser's 2D path (no WebGL, no chart library), its update is a GUI-only message that
makes viser render no 3D frame, and at 2 Hz it is a few kB per second. Coordinates are the world
frame (sim/frames.py: x along the tank, y across, z down, origin at a top corner), in cm in the SVG:
the top view shows x to the right and y down, the side view x to the right and depth down, so the
numbers go straight in. `render` is pure (unit-tested); `TankViews` keeps the trail and the element.

Where the position comes from is said under the views (`position_source`): simulator truth (the in-process
or headless simulator, a SITL with truth), the vehicle's own report, or none (an IMU-only robot, `boxfish
sitl --no-truth`): then the tank is drawn with no fish and no trail, never a stale or invented track.
A camera that fixes the fish in the tank will be one more `PositionSource`, chosen in `position_source`.
"""

from __future__ import annotations

import enum
import html
import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from groundstation.ground.telemetry import YAW_REF_MODES
from groundstation.ground.ui import assets
from sim.params import TankParams

if TYPE_CHECKING:
    import viser

    from groundstation.infra.protocol import State

TRAIL_S = 60.0  # s of trail shown (a loop of the loops mode takes ~21 s)
TRAIL_SPACING_M = 0.01  # a trail point once the fish moved this far
HEADING_MODES = YAW_REF_MODES  # modes whose yaw reference is a heading setpoint (the charts' rule too)
CM = 100.0
MARGIN = 4.0  # cm around the tank in each view
OTHER_COLOURS = ("#e377c2", "#17becf", "#bcbd22", "#9467bd", "#8c564b")


class PositionSource(enum.StrEnum):
    """Where a drawn position comes from; the value is the caption's wording."""

    TRUTH = "simulator truth"
    VEHICLE = "reported by the vehicle"  # a position the vehicle itself sends without simulator truth
    CAMERA = "camera fixes"  # hook: a tank camera's fixes of the fish (not yet on the bus)
    NONE = "none (vehicle sends no position)"


def position_source(s: State | None) -> PositionSource:
    """From the State's fields: a position beside a true attitude is a simulator's truth (the simulator
    and a SITL with truth send both; a robot sends neither); a position alone is the vehicle's report.
    Camera fixes, once on the bus, take precedence over both here."""
    if s is None or s.x is None or s.y is None or s.z is None:
        return PositionSource.NONE
    if s.true_roll is not None and s.true_pitch is not None and s.true_yaw is not None:
        return PositionSource.TRUTH
    return PositionSource.VEHICLE


@dataclass(frozen=True)
class Fish:
    """What the overview draws of one vehicle (world frame, m and rad)."""

    vid: str
    x: float
    y: float
    z: float
    yaw: float
    pitch: float = 0.0
    yaw_ref: float | None = None  # a heading setpoint to draw (None: the mode has none)
    source: PositionSource = PositionSource.TRUTH  # where x, y, z come from


def _rgb(*path: str) -> str:
    r, g, b = assets.rgb(*path)
    return f"rgb({r},{g},{b})"


def _pts(xs: Sequence[tuple[float, float]]) -> str:
    return " ".join(f"{a * CM:.1f},{b * CM:.1f}" for a, b in xs)


def _marker(x: float, y: float, angle: float, length: float, colour: str, outline: str = "#000") -> str:
    """A dart pointing along `angle` (SVG degrees) centred on (x, y) cm, `length` cm long."""
    h = length / 2.0
    w = 0.38 * length
    return (f'<path transform="translate({x:.1f} {y:.1f}) rotate({angle:.1f})" '
            f'd="M{h:.1f},0 L{-h:.1f},{w / 2:.1f} L{-0.55 * h:.1f},0 L{-h:.1f},{-w / 2:.1f} Z" '
            f'fill="{colour}" stroke="{outline}" stroke-width="0.6"/>')


def _frame(width_m: float, height_m: float, water_top: bool) -> str:
    w, h = width_m * CM, height_m * CM
    grid = []
    for k in range(1, int(round(width_m / 0.5))):
        grid.append(f'<line x1="{k * 50:.0f}" y1="0" x2="{k * 50:.0f}" y2="{h:.1f}"/>')
    for k in range(1, int(round(height_m / 0.5))):
        grid.append(f'<line x1="0" y1="{k * 50:.0f}" x2="{w:.1f}" y2="{k * 50:.0f}"/>')
    water = _rgb("tank", "water")
    top = (f'<line x1="0" y1="0" x2="{w:.1f}" y2="0" stroke="{water}" stroke-width="1.6"/>' if water_top else "")
    return (f'<rect x="0" y="0" width="{w:.1f}" height="{h:.1f}" fill="rgba(70,150,215,0.10)" '
            f'stroke="{_rgb("tank", "edge")}" stroke-width="0.8"/>'
            f'<g stroke="rgba(200,220,240,0.18)" stroke-width="0.4">{"".join(grid)}</g>{top}')


def _svg(view: str, width_m: float, height_m: float, body: str) -> str:
    vb = f"{-MARGIN:.0f} {-MARGIN:.0f} {width_m * CM + 2 * MARGIN:.0f} {height_m * CM + 2 * MARGIN:.0f}"
    return (f'<svg data-view="{view}" viewBox="{vb}" preserveAspectRatio="xMidYMid meet" '
            f'style="width:100%;height:auto;display:block">{body}</svg>')


def top_view(tank: TankParams, trail: Sequence[tuple[float, float, float]], fish: Fish | None,
             others: Sequence[Fish] = ()) -> str:
    """The tank seen from above (x right, y down): trail, fish dart (estimated heading), dashed heading
    setpoint, other vehicles as labelled darts."""
    parts = [_frame(tank.length, tank.width, water_top=False)]
    if len(trail) >= 2:
        parts.append(f'<polyline points="{_pts([(p[0], p[1]) for p in trail])}" fill="none" '
                     f'stroke="{_rgb("trail", "new")}" stroke-width="0.9" stroke-opacity="0.85" '
                     f'stroke-linejoin="round"/>')
    for k, o in enumerate(others):
        colour = OTHER_COLOURS[k % len(OTHER_COLOURS)]
        parts.append(_marker(o.x * CM, o.y * CM, math.degrees(o.yaw), 9.0, colour))
        parts.append(f'<text x="{o.x * CM + 5:.1f}" y="{o.y * CM - 5:.1f}" font-size="6" fill="{colour}">'
                     f'{html.escape(o.vid)}</text>')
    if fish is not None:
        x, y = fish.x * CM, fish.y * CM
        if fish.yaw_ref is not None and math.isfinite(fish.yaw_ref):
            ex, ey = x + 22.0 * math.cos(fish.yaw_ref), y + 22.0 * math.sin(fish.yaw_ref)
            parts.append(f'<line data-setpoint="heading" x1="{x:.1f}" y1="{y:.1f}" x2="{ex:.1f}" y2="{ey:.1f}" '
                         f'stroke="{assets.css("plot", "setpoint")}" stroke-width="1.2" stroke-dasharray="3 2"/>')
        parts.append(_marker(x, y, math.degrees(fish.yaw), 12.0, _rgb("fish", "flank"), outline="#fff"))
    return _svg("top", tank.length, tank.width, "".join(parts))


def side_view(tank: TankParams, trail: Sequence[tuple[float, float, float]], fish: Fish | None,
              others: Sequence[Fish] = ()) -> str:
    """The tank seen from its long side (x right, depth down): water surface on top, trail, fish dart
    along its body axis projected on x-z (nose up = up), other vehicles."""
    parts = [_frame(tank.length, tank.depth, water_top=True)]
    if len(trail) >= 2:
        parts.append(f'<polyline points="{_pts([(p[0], p[2]) for p in trail])}" fill="none" '
                     f'stroke="{_rgb("trail", "new")}" stroke-width="0.9" stroke-opacity="0.85" '
                     f'stroke-linejoin="round"/>')

    def dart(f: Fish, length: float, colour: str, outline: str) -> str:
        # body x axis in the world: (cos psi cos theta, sin psi cos theta, -sin theta); its x-z projection
        dx, dz = math.cos(f.yaw) * math.cos(f.pitch), -math.sin(f.pitch)
        scale = max(0.35, math.hypot(dx, dz))  # heading across the tank: a short dart
        return _marker(f.x * CM, f.z * CM, math.degrees(math.atan2(dz, dx)), length * scale, colour, outline)

    for k, o in enumerate(others):
        parts.append(dart(o, 9.0, OTHER_COLOURS[k % len(OTHER_COLOURS)], "#000"))
    if fish is not None:
        parts.append(dart(fish, 12.0, _rgb("fish", "flank"), "#fff"))
    return _svg("side", tank.length, tank.depth, "".join(parts))


def caption(fish: Fish | None) -> str:
    """The line under the views: where the position comes from, then where the fish is."""
    if fish is None:
        return f"position: {PositionSource.NONE}"
    return f"position: {fish.source} · x {fish.x:.2f} m, y {fish.y:.2f} m · depth {fish.z:.2f} m"


def render(tank: TankParams, trail: Sequence[tuple[float, float, float]], fish: Fish | None,
           others: Sequence[Fish] = ()) -> str:
    """Both views side by side with their titles and a one-line key (the HTML element's content). No
    position: the tank alone, whatever trail there was."""
    if fish is None:
        trail = ()
    title = 'style="font-size:0.78em;font-weight:600;margin:0 0 1px 2px"'
    cell = 'style="flex:1 1 0;min-width:0"'
    source = fish.source if fish is not None else PositionSource.NONE
    key = (f'<div style="font-size:0.68em;opacity:0.75;margin:1px 2px 0 2px">'
           f'<span data-position-source="{source.name.lower()}">{html.escape(caption(fish))}</span> &middot; '
           f'tank {tank.length:g} &times; {tank.width:g} &times; {tank.depth:g} m'
           f' &middot; <span style="color:{assets.css("plot", "setpoint")}">- - heading setpoint</span>'
           f'{" &middot; other vehicles labelled" if others else ""}</div>')
    return (f'<div data-tank-overview="1" style="padding:2px 4px 4px 4px">'
            f'<div style="display:flex;gap:6px">'
            f'<div {cell}><div {title}>Tank (top view)</div>{top_view(tank, trail, fish, others)}</div>'
            f'<div {cell}><div {title}>Depth (side view)</div>{side_view(tank, trail, fish, others)}</div>'
            f'</div>{key}</div>')


def fish_of(s: State | None, heading: bool = True) -> Fish | None:
    """A `Fish` from a protocol State that reports a position (None otherwise)."""
    if s is None or s.x is None or s.y is None or s.z is None:
        return None
    ref = float(s.yaw_ref) if heading and s.mode in HEADING_MODES else None
    return Fish(vid=str(s.vid), x=float(s.x), y=float(s.y), z=float(s.z), yaw=float(s.yaw), pitch=float(s.pitch),
                yaw_ref=ref, source=position_source(s))


class TankViews:
    """The overview element and the selected vehicle's trail. `push` from the UI loop at the pose rate
    (cheap: a distance check), `refresh` at a few Hz (re-renders only when something changed)."""

    def __init__(self, gui: viser.GuiApi, tank: TankParams | None = None) -> None:
        self.tank = tank or TankParams()
        self._lock = threading.Lock()
        self._trail: deque[tuple[float, float, float]] = deque(maxlen=4096)
        self._trail_t: deque[float] = deque(maxlen=self._trail.maxlen)
        self._last = ""
        self.element = gui.add_html(render(self.tank, [], None))

    def set_tank(self, tank: TankParams) -> None:
        with self._lock:
            self.tank = tank
            self._trail.clear()
            self._trail_t.clear()

    def clear_trail(self) -> None:
        with self._lock:
            self._trail.clear()
            self._trail_t.clear()

    def push(self, t: float, x: float | None, y: float | None, z: float | None) -> None:
        """One position of the selected vehicle at vehicle time `t` (kept if it moved TRAIL_SPACING_M)."""
        if x is None or y is None or z is None:
            return
        p = (float(x), float(y), float(z))
        with self._lock:
            if self._trail_t and t < self._trail_t[-1]:  # the vehicle restarted (reset): a new trail
                self._trail.clear()
                self._trail_t.clear()
            if not self._trail or math.dist(self._trail[-1], p) >= TRAIL_SPACING_M:
                self._trail.append(p)
                self._trail_t.append(t)
            while self._trail_t and self._trail_t[0] < t - TRAIL_S:
                self._trail_t.popleft()
                self._trail.popleft()

    def trail(self) -> list[tuple[float, float, float]]:
        with self._lock:
            return list(self._trail)

    def refresh(self, fish: Fish | None, others: Sequence[Fish] = ()) -> bool:
        """Re-render; send only if the content changed. True if sent. No position (`fish` None): the trail
        is dropped, so a position that comes back starts a new one."""
        with self._lock:
            if fish is None:
                self._trail.clear()
                self._trail_t.clear()
            trail = list(self._trail)
            tank = self.tank
        content = render(tank, trail, fish, others)
        if content == self._last:
            return False
        self._last = content
        self.element.content = content
        return True
