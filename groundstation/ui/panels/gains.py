"""Gains tab (live tuning): onboard gains as sliders, each showing the value the vehicle confirmed, beside the
predicted closed-loop roll step response and phase margin on the identified plant (Eq. 10-11).

Why the split "requested / confirmed": a slider position is only a wish until the vehicle's
parameter service answers with the applied value (it may clamp or refuse). Writes are coalesced per
parameter (while a slider is dragged only the newest value is sent) and run off the GUI threads.
The prediction uses sim/design.py on G(s) = k / (s (s + a)), by default the paper's Eq. 11, for the
slider values of Kp and Kd (Ki, feedforward and saturation are not part of the linear prediction).
"""

from __future__ import annotations

import html
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from groundstation.protocol import ParamValue
from groundstation.ui import assets
from groundstation.ui.context import UiContext
from groundstation.ui.gateway import ParamResult
from sim.design import loop_margins, step_metrics, step_response
from sim.params import PAPER_A, PAPER_K


@dataclass(frozen=True)
class Knob:
    name: str  # vehicle parameter
    label: str
    deg: bool = False  # the parameter is in rad; the slider shows degrees


KNOBS: tuple[Knob, ...] = (
    Knob("ROLL_KP", "Kp [1/rad]"),
    Knob("ROLL_KD", "Kd [s/rad]"),
    Knob("ROLL_KI", "Ki [1/(rad s)]"),
    Knob("ROLL_FF", "Feedforward [0-1]"),
    Knob("YAW_KP", "Yaw gain [rad/rad]"),
    Knob("ROLL_SAT", "Roll saturation [deg]", deg=True),
    Knob("CF_KP", "Filter Kp [1/s]"),
    Knob("CF_KI", "Filter Ki [1/s^2]"),
)
STEP_T = np.linspace(0.0, 5.0, 251)


def _nice_step(span: float) -> float:
    raw = span / 500.0
    mag = 10.0 ** math.floor(math.log10(raw)) if raw > 0 else 0.001
    for m in (1.0, 2.0, 5.0, 10.0):
        if raw <= m * mag:
            return m * mag
    return 10.0 * mag


def prediction(k: float, a: float, kp: float, kd: float) -> tuple[np.ndarray, dict[str, float]]:
    """Unit roll step of the linear loop and its figures (pm deg, wc rad/s, overshoot %, settling s)."""
    if kp <= 0.0:
        return np.zeros_like(STEP_T), {"pm": math.nan, "wc": math.nan, "overshoot": math.nan,
                                       "settling": math.nan}
    y = step_response(k, a, kp, kd, STEP_T)
    pm, _gm, wc = loop_margins(k, a, kp, kd)
    os_, ts, _tr = step_metrics(STEP_T, y)
    return y, {"pm": pm, "wc": wc, "overshoot": os_, "settling": ts}


class GainsPanel:
    def __init__(self, ctx: UiContext) -> None:
        self.ctx = ctx
        self._lock = threading.Lock()
        self._quiet = threading.local()
        self._specs: dict[str, ParamValue] = {}
        self._requested: dict[str, float] = {}
        self._confirmed: dict[str, float] = {}
        self._errors: dict[str, str] = {}
        self._pending: dict[str, float] = {}
        self._writer_busy = False
        self._plant = (PAPER_K, PAPER_A, "Eq. 11")
        self._predict_lock = threading.Lock()
        self._listeners: list[Callable[[str, float], None]] = []
        self.prediction_figures: dict[str, float] = {}
        gui = ctx.server.gui
        self.status = gui.add_html(self._status_html("waiting for the vehicle's parameters"))
        self.sliders: dict[str, Any] = {}
        with gui.add_folder("Roll controller", expand_by_default=True):
            for knob in KNOBS[:6]:
                self.sliders[knob.name] = self._make_slider(gui, knob)
        with gui.add_folder("Complementary filter", expand_by_default=True):
            for knob in KNOBS[6:]:
                self.sliders[knob.name] = self._make_slider(gui, knob)
        self.table = gui.add_html("")
        with gui.add_folder("Predicted roll step (linear model)", expand_by_default=True):
            c = assets.palette()["plot"]
            self.step_plot = gui.add_uplot(
                data=(STEP_T, np.zeros_like(STEP_T), np.ones_like(STEP_T)),
                series=({"label": "t [s]"},
                        {"label": "roll / ref", "stroke": c["roll"], "width": 2.0, "points": {"show": False}},
                        {"label": "ref", "stroke": c["setpoint"], "width": 1.2, "dash": (2.0, 3.0),
                         "points": {"show": False}}),
                axes=({"label": "time after step [s]", "size": 30, "labelSize": 16},
                      {"label": "roll / ref [-]", "size": 40, "labelSize": 16}),
                scales={"x": {"time": False}, "y": {"range": (0.0, 1.6)}},
                legend={"show": False}, height=150)
            self.margins = gui.add_html("")
        with gui.add_folder("Actions", expand_by_default=False):
            self.reload = gui.add_button("Reload from vehicle")
            self.defaults = gui.add_button("Restore vehicle defaults")
        self.reload.on_click(lambda _e: self.ctx.submit(self.load))
        self.defaults.on_click(lambda _e: self._restore_defaults())
        ctx.selection.on_change(self._on_selection)
        self._update_prediction()
        if ctx.vid is not None:  # selected before this panel existed
            self.ctx.submit(self.load)

    # -- construction -------------------------------------------------------------------------------
    def _make_slider(self, gui: Any, knob: Knob) -> Any:
        s = gui.add_slider(knob.label, 0.0, 1.0, 0.001, 0.0, disabled=True)
        s.on_update(lambda _e, k=knob: self._on_slider(k))
        return s

    # -- parameters ---------------------------------------------------------------------------------
    def _on_selection(self, _vid: str | None) -> None:
        self.ctx.submit(self.load)

    def load(self) -> None:
        """Read every parameter of the selected vehicle and set the sliders (blocking: run in submit)."""
        vid = self.ctx.vid
        if vid is None:
            return
        specs = self.ctx.link.list_params(vid)
        if vid != self.ctx.vid:
            return  # selection moved on meanwhile
        with self._lock:
            self._specs = specs
            self._confirmed = {n: p.value for n, p in specs.items()}
            self._requested = dict(self._confirmed)
            self._errors.clear()
        self._quiet.on = True
        try:
            for knob in KNOBS:
                spec = specs.get(knob.name)
                slider = self.sliders[knob.name]
                if spec is None:
                    slider.disabled = True
                    continue
                f = math.degrees if knob.deg else float
                lo, hi = f(spec.minimum), f(spec.maximum)
                slider.min, slider.max = lo, hi
                slider.step = _nice_step(hi - lo)
                slider.value = float(f(spec.value))
                slider.hint = f"{spec.description} ({spec.unit}, default {f(spec.default):.4g})"
                slider.disabled = False
        finally:
            self._quiet.on = False
        for name, spec in specs.items():
            self._notify(name, spec.value)
        n = sum(1 for k in KNOBS if k.name in specs)
        self.status.content = self._status_html(f"{n} parameters read from {html.escape(vid)}" if specs
                                                else f"no parameters from {html.escape(vid)}")
        self._render_table()
        self._update_prediction()

    def _on_slider(self, knob: Knob) -> None:
        if getattr(self._quiet, "on", False):
            return
        value = float(self.sliders[knob.name].value)
        value = math.radians(value) if knob.deg else value
        with self._lock:
            self._requested[knob.name] = value
            self._pending[knob.name] = value
            start = not self._writer_busy
            self._writer_busy = True
        if knob.name in ("ROLL_KP", "ROLL_KD"):
            self._update_prediction()
        self._render_table()
        if start:
            self.ctx.submit(self._write_pending)

    def _write_pending(self) -> None:
        """Drain the pending writes, newest value per parameter, one query at a time."""
        while True:
            with self._lock:
                if not self._pending:
                    self._writer_busy = False
                    return
                name, value = next(iter(self._pending.items()))
                del self._pending[name]
            vid = self.ctx.vid
            result = self.ctx.link.set_param(vid, name, value) if vid else ParamResult(name, None, "no vehicle")
            self._record(result)

    def set_now(self, name: str, value: float) -> ParamResult:
        """Write one parameter synchronously (tests, scripted tuning); returns the vehicle's answer."""
        vid = self.ctx.vid
        result = self.ctx.link.set_param(vid, name, value) if vid else ParamResult(name, None, "no vehicle")
        self._record(result)
        return result

    def _record(self, result: ParamResult) -> None:
        ok = result.error is None and result.value is not None
        with self._lock:
            if ok:
                self._confirmed[result.name] = result.value  # type: ignore[assignment]
                self._errors.pop(result.name, None)
                if result.spec is not None:
                    self._specs[result.name] = result.spec
            else:
                self._errors[result.name] = result.error or "error"
        if ok:
            self._notify(result.name, float(result.value))  # type: ignore[arg-type]
        self._render_table()

    def on_confirmed(self, fn: Callable[[str, float], None]) -> None:
        """Call fn(name, value) whenever the vehicle reports a parameter value (read or write)."""
        self._listeners.append(fn)

    def _notify(self, name: str, value: float) -> None:
        for fn in list(self._listeners):
            fn(name, value)

    def _restore_defaults(self) -> None:
        with self._lock:
            specs = dict(self._specs)
        for knob in KNOBS:
            spec = specs.get(knob.name)
            if spec is not None:
                f = math.degrees if knob.deg else float
                self.sliders[knob.name].value = float(f(spec.default))

    def confirmed(self, name: str) -> float | None:
        with self._lock:
            return self._confirmed.get(name)

    # -- display ------------------------------------------------------------------------------------
    @staticmethod
    def _status_html(text: str) -> str:
        return f'<div style="font-size:0.8em;opacity:0.8">{text}</div>'

    def table_html(self) -> str:
        with self._lock:
            specs, req, conf, errs = dict(self._specs), dict(self._requested), dict(self._confirmed), dict(self._errors)
            pending = set(self._pending) | ({n for n in req if self._writer_busy})
        rows = []
        for knob in KNOBS:
            if knob.name not in specs and knob.name not in conf:
                continue
            f = math.degrees if knob.deg else float
            r, c = req.get(knob.name), conf.get(knob.name)
            if knob.name in errs:
                status, colour = "&#10007; " + html.escape(errs[knob.name])[:60], "#e53935"
            elif r is not None and c is not None and abs(r - c) > 1e-9 * max(1.0, abs(r)):
                # Still being written, or the vehicle applied something else (e.g. clamped it).
                status, colour = ("pending", "#fb8c00") if knob.name in pending else ("&ne; asked", "#fb8c00")
            else:
                status, colour = "&#10003;", "#43a047"
            unit = "deg" if knob.deg else html.escape(specs[knob.name].unit if knob.name in specs else "")
            rows.append(
                f"<tr><td>{knob.name}</td><td style='text-align:right'>{'' if r is None else f'{f(r):.4g}'}</td>"
                f"<td style='text-align:right'><b>{'' if c is None else f'{f(c):.4g}'}</b></td>"
                f"<td>{unit}</td><td style='color:{colour}'>{status}</td></tr>")
        if not rows:
            return ""
        return ("<table style='width:100%;font-size:0.75em;border-collapse:collapse'>"
                "<tr style='opacity:0.7'><th style='text-align:left'>param</th><th>asked</th>"
                "<th>vehicle</th><th></th><th></th></tr>" + "".join(rows) + "</table>")

    def _render_table(self) -> None:
        self.table.content = self.table_html()

    def set_plant(self, k: float, a: float, label: str) -> None:
        """Predict on another identified plant (the Auto-tune tab calls this)."""
        self._plant = (k, a, label)
        self._update_prediction()

    def _update_prediction(self) -> None:
        with self._predict_lock:
            self._predict()

    def _predict(self) -> None:
        k, a, label = self._plant
        kp = float(self.sliders["ROLL_KP"].value)
        kd = float(self.sliders["ROLL_KD"].value)
        y, fig = prediction(k, a, kp, kd)
        self.step_plot.data = (STEP_T, np.round(y, 4), np.ones_like(STEP_T))
        if math.isnan(fig["pm"]):
            text = "set Kp &gt; 0 for a prediction"
        else:
            text = (f"phase margin <b>{fig['pm']:.1f}&deg;</b> at &omega;c <b>{fig['wc']:.2f} rad/s</b> &middot; "
                    f"overshoot <b>{fig['overshoot']:.0f} %</b> &middot; settling (2 %) "
                    f"<b>{fig['settling']:.2f} s</b>")
        self.margins.content = (f'<div style="font-size:0.8em">{text}<br><span style="opacity:0.7">'
                                f'Kp {kp:.3g}, Kd {kd:.3g} on G(s) = {k:.3f} / (s (s + {a:.3f})) ({label}); '
                                f'no saturation</span></div>')
        self.prediction_figures = fig
