"""Live uPlot charts of the selected vehicle over a scrolling 10 s window, in degrees.

Three charts (the issue's three groups): roll & pitch (estimate solid, truth dashed, setpoint
dotted); yaw with the yaw rate on a second axis; the roll command u with the two fin amplitudes on
a second axis. Why uPlot: viser's uPlot costs ~0.1 ms per update (Plotly is ten times dearer).
Data are decimated to PLOT_HZ points per second (a 10 s window on a ~420 px chart needs no more),
and roll and yaw are unwrapped over the window (newest sample in [-180, 180) deg) so that a heading
through +-180 deg, or a capsize, draws no vertical jumps.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from groundstation.telemetry import COL
from groundstation.ui import assets

if TYPE_CHECKING:
    import viser
    from viser import uplot

WINDOW_S = 10.0
POINTS_PER_S = 25.0  # decimation of the 50 Hz telemetry for display
DEG = 180.0 / math.pi


def _series(label: str, colour: str, *, dash: tuple[float, ...] | None = None, width: float = 1.8,
            scale: str | None = None) -> uplot.Series:
    s: uplot.Series = {"label": label, "stroke": colour, "width": width, "points": {"show": False}}
    if dash:
        s["dash"] = dash
    if scale:
        s["scale"] = scale
    return s


def _axes(left: str, right: str | None = None, right_scale: str | None = None) -> tuple[uplot.Axis, ...]:
    time_axis: uplot.Axis = {"label": "vehicle time [s]", "size": 32, "labelSize": 16, "space": 60}
    left_axis: uplot.Axis = {"label": left, "size": 44, "labelSize": 16}
    if right and right_scale:
        right_axis: uplot.Axis = {"label": right, "scale": right_scale, "side": 1, "size": 44, "labelSize": 16,
                                  "grid": {"show": False}}
        return time_axis, left_axis, right_axis
    return time_axis, left_axis


def _scales(**scales: uplot.Scale) -> dict[str, uplot.Scale]:
    return scales


# The yaw-rate axis spans at least +-20 deg/s (uPlot soft limits, mode 1: the range grows past them with
# the data): auto-ranged alone, a steady turn's fin-beat ripple of a degree per second filled the chart.
RATE_SOFT_DEG_S = 20.0
RATE_RANGE = {"min": {"pad": 0.1, "soft": -RATE_SOFT_DEG_S, "mode": 1},
              "max": {"pad": 0.1, "soft": RATE_SOFT_DEG_S, "mode": 1}}
TRUTH_DASH = (6.0, 4.0)
REF_DASH = (2.0, 3.0)


def unwrap_window(yaw: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Continuous yaw over the window, shifted by whole turns so the newest sample is in [-pi, pi)."""
    ok = np.isfinite(yaw)
    if not ok.any():
        return yaw
    out = yaw.copy()
    out[ok] = np.unwrap(yaw[ok])
    last = out[ok][-1]
    out[ok] -= 2.0 * math.pi * math.floor((last + math.pi) / (2.0 * math.pi))
    return out


def align_to(ref: npt.NDArray[np.float64], target_last: float) -> npt.NDArray[np.float64]:
    """Unwrap `ref` and shift it by whole turns so its newest value is within pi of `target_last`."""
    ok = np.isfinite(ref)
    if not ok.any() or not math.isfinite(target_last):
        return ref
    out = ref.copy()
    out[ok] = np.unwrap(ref[ok])
    last = out[ok][-1]
    out[ok] -= 2.0 * math.pi * round((last - target_last) / (2.0 * math.pi))
    return out


def decimate(rows: npt.NDArray[np.float64], points_per_s: float = POINTS_PER_S) -> npt.NDArray[np.float64]:
    """Keep about `points_per_s` rows per second of vehicle time (always the newest row)."""
    if len(rows) < 3:
        return rows
    t = rows[:, COL["t"]]
    dt = (t[-1] - t[0]) / max(1, len(t) - 1)
    step = max(1, int(round((1.0 / points_per_s) / dt))) if dt > 0 else 1
    return rows[::-1][::step][::-1]


class Plots:
    """Owns the three uPlot handles; `update(rows)` pushes a new window (call inside server.atomic())."""

    def __init__(self, gui: viser.GuiApi, height: int = 165) -> None:
        c = assets.palette()["plot"]
        self.roll = gui.add_uplot(
            data=self.placeholder(6),
            series=(
                {"label": "t"},
                _series("roll", c["roll"], width=2.2),
                _series("roll truth", c["roll"], dash=TRUTH_DASH, width=1.4),
                _series("roll setpoint", c["setpoint"], dash=REF_DASH, width=1.6),
                _series("pitch", c["pitch"], width=1.8),
                _series("pitch truth", c["pitch"], dash=TRUTH_DASH, width=1.2),
            ),
            title="Roll & pitch [deg]",
            axes=_axes("deg"),
            scales=_scales(x={"time": False}, y={"auto": True}),
            legend={"show": True, "live": True},
            cursor={"drag": {"x": True, "y": False}},
            height=height,
        )
        self.yaw = gui.add_uplot(
            data=self.placeholder(6),
            series=(
                {"label": "t"},
                _series("yaw", c["yaw"], width=2.2),
                _series("yaw truth", c["yaw"], dash=TRUTH_DASH, width=1.4),
                _series("yaw setpoint", c["setpoint"], dash=REF_DASH, width=1.6),
                _series("yaw rate", c["rate"], width=1.4, scale="rate"),
                _series("yaw rate truth", c["rate"], dash=TRUTH_DASH, width=1.0, scale="rate"),
            ),
            title="Yaw [deg, unwrapped] and yaw rate [deg/s]",
            axes=_axes("yaw [deg]", "rate [deg/s]", "rate"),
            scales=_scales(x={"time": False}, y={"auto": True}, rate={"auto": True, "range": RATE_RANGE}),
            legend={"show": True, "live": True},
            cursor={"drag": {"x": True, "y": False}},
            height=height,
        )
        self.control = gui.add_uplot(
            data=self.placeholder(4),
            series=(
                {"label": "t"},
                _series("u (roll command)", c["u"], width=2.0),
                _series("left fin amp", c["amp_l"], width=1.5, scale="amp"),
                _series("right fin amp", c["amp_r"], width=1.5, scale="amp", dash=(5.0, 2.0)),
            ),
            title="Control u [-] and fin amplitudes [deg]",
            axes=_axes("u [-]", "amp [deg]", "amp"),
            scales=_scales(x={"time": False}, y={"range": (-0.55, 0.55)}, amp={"range": (0.0, 75.0)}),
            legend={"show": True, "live": True},
            cursor={"drag": {"x": True, "y": False}},
            height=height,
        )
        self.handles = (self.roll, self.yaw, self.control)

    @staticmethod
    def placeholder(n: int) -> tuple[npt.NDArray[np.float64], ...]:
        """No data yet: a 10 s time axis with gaps. Never an empty x array: viser's uPlot keeps the
        x range relative to the data extent, and an empty extent (inf) poisons it for good."""
        t = np.array([-WINDOW_S, 0.0])
        return (t, *([np.full(2, np.nan)] * (n - 1)))

    @staticmethod
    def arrays(rows: npt.NDArray[np.float64]) -> dict[str, tuple[npt.NDArray[np.float64], ...]]:
        """The three charts' data tuples from ring rows (pure: unit-tested)."""
        if len(rows) < 2:
            return {"roll": Plots.placeholder(6), "yaw": Plots.placeholder(6), "control": Plots.placeholder(4)}
        r = decimate(rows)
        t = r[:, COL["t"]]
        deg = lambda name: np.round(r[:, COL[name]] * DEG, 2)  # noqa: E731
        roll = unwrap_window(r[:, COL["roll"]])  # a capsize (|roll| > 180 deg) stays one curve
        roll_last = float(roll[np.isfinite(roll)][-1]) if np.isfinite(roll).any() else math.nan
        true_roll = align_to(r[:, COL["true_roll"]], roll_last)
        yaw = unwrap_window(r[:, COL["yaw"]])
        last = float(yaw[np.isfinite(yaw)][-1]) if np.isfinite(yaw).any() else math.nan
        true_yaw = align_to(r[:, COL["true_yaw"]], last)
        yaw_ref = align_to(r[:, COL["yaw_ref"]], last)
        return {
            "roll": (t, np.round(roll * DEG, 2), np.round(true_roll * DEG, 2), deg("roll_ref"), deg("pitch"),
                     deg("true_pitch")),
            "yaw": (t, np.round(yaw * DEG, 2), np.round(true_yaw * DEG, 2), np.round(yaw_ref * DEG, 2),
                    deg("r"), deg("true_r")),
            "control": (t, np.round(r[:, COL["u"]], 4), deg("amp_l"), deg("amp_r")),
        }

    def update(self, rows: npt.NDArray[np.float64]) -> None:
        a = self.arrays(rows)
        self.roll.data = a["roll"]
        self.yaw.data = a["yaw"]
        self.control.data = a["control"]
