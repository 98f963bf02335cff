"""Auto-tune tab: one-click model-based tuning of the roll PD (identify -> design -> apply, with undo).

Why a panel over `groundstation.ground.tune.Tuner`: the flow (closed-loop white-noise identification of
G(s) = k / (s (s + a)), Eq. 10, Fig. 3; PD design for a phase margin, Fig. 4; apply/undo of
ROLL_KP/ROLL_KD) lives in the Tuner, shared with `boxfish tune`; this tab only drives it for the
selected vehicle and shows the result. Everything blocking (identify, parameter reads/writes, the
design) runs on `ctx.submit`; GUI callbacks only read handles and schedule work.
One Tuner per vehicle (created on first use, announce=False: the dashboard already announces itself
and its gs id is the one the vehicle's failsafe watches), so each vehicle keeps its own undo history.

Safety is the Tuner's, the same code path as `boxfish tune`: on a vehicle that does not report the holder
the first Identify sends nothing and shows the risk with a confirm button ("Identify free-swimming"; the
CLI's --free); an abort leaves the vehicle idle and the tab says whether it is upright again.
"""

from __future__ import annotations

import html
import math
import threading
import time

import numpy as np

from groundstation.ground.tune import (
    DEFAULT_DURATION_S,
    DEFAULT_SIGMA,
    FREE_SWIMMING_RISK,
    HOLDER_REMEDY,
    NotOnHolder,
    TuneAborted,
    Tuner,
)
from groundstation.ground.ui import assets
from groundstation.ground.ui.context import UiContext
from sim.closed_loop_id import Identification, Proposal
from sim.control import DEFAULT_DELAY_S
from sim.design import DEFAULT_PM_DEG, DEFAULT_WC, bode_data

BODE_W = np.logspace(-1.0, 1.5, 100)  # rad/s: 0.1-30, where the margins are read (Fig. 4)
_SMALL = '<div style="font-size:0.8em;opacity:0.85">{}</div>'


def _fmt(x: float, spec: str = ".3g") -> str:
    return "&infin;" if isinstance(x, float) and math.isinf(x) else ("&ndash;" if x != x else format(x, spec))


class AutotunePanel:
    def __init__(self, ctx: UiContext) -> None:
        self.ctx = ctx
        self._lock = threading.Lock()
        self._tuners: dict[str, Tuner] = {}
        self._busy_vid: str | None = None  # vehicle being identified
        self._ident: dict[str, Identification] = {}
        self._proposal: dict[str, Proposal] = {}
        self._design_gen = 0
        self.last_error = ""
        self.needs_confirm: str | None = None  # vehicle whose free-swimming run waits for the operator's confirm
        self.last_confirmed: dict[str, float] = {}
        c = assets.plot_colours()
        gui = ctx.server.gui
        self.status = gui.add_html(_SMALL.format("Identify the roll plant of the selected vehicle. It runs on "
                                                 "the holder; a free-swimming fish asks for a confirm first (it "
                                                 "is excited in roll and swims). An abort leaves it idle."))
        self._build_identify(c)
        self._build_design(c)
        self._build_apply()
        self.identify_btn.on_click(lambda _e: self.start_identify())
        self.confirm_btn.on_click(lambda _e: self.start_identify(free=True))
        self.abort_btn.on_click(lambda _e: self.abort())
        self.pm.on_update(lambda _e: self._schedule_design())
        self.wc.on_update(lambda _e: self._schedule_design())
        self.apply_btn.on_click(lambda _e: self.ctx.submit(self.apply))
        self.undo_btn.on_click(lambda _e: self.ctx.submit(self.undo))
        ctx.selection.on_change(lambda _vid: self._show_vehicle())

    def _build_identify(self, c: dict[str, str]) -> None:
        """Step 1: the excitation's sliders, the buttons that start, confirm and abort it, its fit."""
        gui = self.ctx.server.gui
        with gui.add_folder("1. Identify (closed loop, Fig. 3)"):
            self.sigma = gui.add_slider("Excitation std [u]", 0.05, 0.3, 0.01, DEFAULT_SIGMA,
                                        hint="white noise added to u onboard on a roll hold at 0 deg")
            self.duration = gui.add_slider("Duration [s]", 6.0, 90.0, 1.0, DEFAULT_DURATION_S,
                                           hint="s of vehicle time recorded (75 % fit, 25 % validation)")
            self.identify_btn = gui.add_button("Identify", color="blue", icon=None)
            self.confirm_html = gui.add_html("")
            self.confirm_btn = gui.add_button("Identify free-swimming", color="orange", visible=False,
                                              hint="run on a fish that is not on the holder, accepting the risk")
            self.abort_btn = gui.add_button("Abort", color="red", disabled=True)
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.progress_text = gui.add_html(_SMALL.format("idle"))
            self.result = gui.add_html("")
            self.fit_plot = gui.add_uplot(
                data=(np.array([0.0, 1.0]), np.zeros(2), np.zeros(2)),
                series=({"label": "t [s]"},
                        {"label": "measured p", "stroke": c["roll"], "width": 1.6, "points": {"show": False}},
                        {"label": "model p", "stroke": c["setpoint"], "width": 1.4, "dash": (4.0, 3.0),
                         "points": {"show": False}}),
                title="Roll rate on validation data [deg/s]",
                axes=({"size": 26}, {"size": 40}),
                scales={"x": {"time": False}, "y": {"auto": True}},
                legend={"show": True, "live": False}, height=150)

    def _build_design(self, c: dict[str, str]) -> None:
        """Step 2: the design targets and the predicted step and open-loop Bode of the proposal."""
        gui = self.ctx.server.gui
        with gui.add_folder("2. Design (Bode, Fig. 4)"):
            self.pm = gui.add_slider("Phase margin [deg]", 20.0, 80.0, 1.0, DEFAULT_PM_DEG)
            self.wc = gui.add_slider("Crossover [rad/s]", 1.0, 12.0, 0.1, DEFAULT_WC)
            self.proposal_html = gui.add_html(_SMALL.format("identify first"))
            self.step_plot = gui.add_uplot(
                data=(np.array([0.0, 1.0]), np.zeros(2), np.zeros(2), np.ones(2)),
                series=({"label": "t [s]"},
                        {"label": "proposed", "stroke": c["roll"], "width": 2.0, "points": {"show": False}},
                        {"label": "current", "stroke": c["pitch"], "width": 1.4, "dash": (4.0, 3.0),
                         "points": {"show": False}},
                        {"label": "ref", "stroke": c["setpoint"], "width": 1.0, "dash": (2.0, 3.0),
                         "points": {"show": False}}),
                title="Predicted roll step [roll / ref]",
                axes=({"size": 26}, {"size": 40}),
                scales={"x": {"time": False}, "y": {"auto": True}},
                legend={"show": True, "live": False}, height=150)
            self.bode_plot = gui.add_uplot(
                data=(BODE_W, np.zeros_like(BODE_W), np.zeros_like(BODE_W), np.full_like(BODE_W, -180.0)),
                series=({"label": "w [rad/s]"},
                        {"label": "|L| [dB]", "stroke": c["roll"], "width": 1.8, "points": {"show": False}},
                        {"label": "phase L [deg]", "stroke": c["yaw"], "width": 1.5, "scale": "deg",
                         "points": {"show": False}},
                        {"label": "-180 deg", "stroke": c["setpoint"], "width": 1.0, "dash": (2.0, 3.0),
                         "scale": "deg", "points": {"show": False}}),
                title="Open loop L = C G (proposed), Bode",
                axes=({"size": 26}, {"size": 40, "label": "dB"},
                      {"side": 1, "scale": "deg", "size": 44, "grid": {"show": False}, "label": "deg"}),
                scales={"x": {"time": False, "distr": 3}, "y": {"auto": True}, "deg": {"auto": True}},
                legend={"show": True, "live": False}, height=160)

    def _build_apply(self) -> None:
        """Step 3: apply / undo and what the vehicle confirmed."""
        gui = self.ctx.server.gui
        with gui.add_folder("3. Apply"):
            self.apply_btn = gui.add_button("Apply", color="green", disabled=True,
                                            hint="write ROLL_KP / ROLL_KD to the vehicle")
            self.undo_btn = gui.add_button("Undo", color="gray", disabled=True,
                                           hint="restore the gains the last Apply replaced")
            self.applied_html = gui.add_html("")
            self.history_html = gui.add_html("")

    # -- tuners -------------------------------------------------------------------------------------
    def tuner(self, vid: str) -> Tuner:
        with self._lock:
            t = self._tuners.get(vid)
            if t is None:
                t = self._tuners[vid] = Tuner(self.ctx.link, vid).start()
            return t

    def close(self) -> None:
        with self._lock:
            tuners, self._tuners = list(self._tuners.values()), {}
        for t in tuners:
            t.close()

    @property
    def running(self) -> bool:
        with self._lock:
            return self._busy_vid is not None

    # -- 1. identify ----------------------------------------------------------------------------------
    def start_identify(self, free: bool = False) -> bool:
        """Start an identification of the selected vehicle on a worker (False if busy or none). free: the
        operator confirmed a run on a vehicle that does not report the holder (the confirm button)."""
        vid = self.ctx.vid
        with self._lock:
            if vid is None or self._busy_vid is not None:
                return False
            if free and self.needs_confirm != vid:
                return False  # a confirm stands only for the vehicle it was shown for
            self._busy_vid = vid
            self.needs_confirm = None
        self._hide_confirm()
        sigma, duration = float(self.sigma.value), float(self.duration.value)
        self.identify_btn.disabled = True
        self.apply_btn.disabled = True
        self.abort_btn.disabled = False
        self.progress.value = 0.0
        self.progress.color = "blue"
        self.last_error = ""
        self.progress_text.content = _SMALL.format(f"starting on <b>{html.escape(vid)}</b>&hellip;")
        self.ctx.submit(self._identify, vid, sigma, duration, free)
        return True

    def _identify(self, vid: str, sigma: float, duration: float, free: bool = False) -> None:
        last = [0.0]

        def progress(f: float, msg: str) -> None:
            now = time.monotonic()
            if now - last[0] < 0.25 and f < 1.0:
                return
            last[0] = now
            self.progress.value = round(100.0 * f, 1)
            self.progress_text.content = _SMALL.format(f"{html.escape(vid)}: {html.escape(msg)} "
                                                       f"({100.0 * f:.0f} %)")

        try:
            ident = self.tuner(vid).identify(sigma=sigma, duration=duration, progress=progress, free=free)
        except NotOnHolder as e:
            self._ask_confirm(vid, e)
            return
        except TuneAborted as e:
            after = e.recovery.describe() if e.recovery is not None else "the vehicle was told to idle"
            self._failed(vid, f"Aborted: {e.reason}. {after[:1].upper()}{after[1:]}. Gains restored.")
            return
        except (TimeoutError, ValueError) as e:
            self._failed(vid, f"Identification failed: {e}")
            return
        except Exception as e:  # never leave the panel stuck in "running"
            self._failed(vid, f"Identification failed: {type(e).__name__}: {e}")
            raise
        with self._lock:
            self._ident[vid] = ident
        self.progress.value = 100.0
        self.progress.color = "green"
        self.progress_text.content = _SMALL.format(f"{html.escape(vid)}: identified")
        if vid == self.ctx.vid:
            self._show_ident(ident)
        with self._lock:
            self._busy_vid = None
        self._finish_buttons()
        if vid == self.ctx.vid:
            self.design()

    def _failed(self, vid: str, text: str) -> None:
        with self._lock:
            self._busy_vid = None
            self.last_error = text
        self.progress.color = "red"
        self.progress_text.content = (f'<div style="font-size:0.85em;color:#e53935"><b>{html.escape(vid)}:</b> '
                                      f'{html.escape(text)}</div>')
        self._finish_buttons()

    def _ask_confirm(self, vid: str, e: NotOnHolder) -> None:
        """Nothing was sent: show the risk and the confirm button for this vehicle."""
        with self._lock:
            self._busy_vid = None
            self.needs_confirm = vid
        self.progress.value = 0.0
        self.progress_text.content = _SMALL.format("waiting for a confirm")
        self.confirm_html.content = (
            '<div style="font-size:0.85em;color:#e65100;border-left:3px solid #e65100;padding-left:6px">'
            f'<b>{html.escape(vid)} is not on the holder</b> ({html.escape(e.why)}): '
            f'{html.escape(FREE_SWIMMING_RISK)}, and the run is then aborted. On an abort the fish is left idle '
            f'and the tab says whether it is upright again. To tune: {html.escape(HOLDER_REMEDY)}, or confirm '
            'below.</div>')
        self.confirm_btn.visible = True
        self._finish_buttons()

    def _hide_confirm(self) -> None:
        self.confirm_html.content = ""
        self.confirm_btn.visible = False

    def _finish_buttons(self) -> None:
        self.identify_btn.disabled = False
        self.abort_btn.disabled = True

    def abort(self) -> None:
        """Stop a running identification (the Tuner leaves the vehicle idle, checks that it is upright,
        restores the gains, then reports why)."""
        with self._lock:
            vid = self._busy_vid
            t = self._tuners.get(vid) if vid is not None else None
        if t is not None:
            t.abort()

    def _show_ident(self, ident: Identification) -> None:
        self.result.content = (
            f'<div style="font-size:0.85em">G(s) = <b>{ident.k:.3f}</b> / (s (s + <b>{ident.a:.3f}</b>)) '
            f'&middot; fit <b>{ident.fit_percent:.1f} %</b> (validation NRMSE)<br>'
            f'<span style="opacity:0.75">{ident.n_samples} samples at {ident.fs:.0f} Hz, &sigma; {ident.sigma:g}, '
            f'max roll {ident.max_roll_deg:.0f}&deg;, {ident.method.upper()}; paper Eq. 11: 21.001 / (s (s + 1.923))'
            f'</span></div>')
        t = np.asarray(ident.t, dtype=float)
        if t.size >= 2:
            self.fit_plot.data = (np.round(t - t[0], 3), np.round(np.degrees(ident.p), 2),
                                  np.round(np.degrees(ident.p_model), 2))

    # -- 2. design ------------------------------------------------------------------------------------
    def _schedule_design(self) -> None:
        vid = self.ctx.vid
        with self._lock:
            have = vid is not None and vid in self._ident
        if have:
            self.ctx.submit(self.design)

    def design(self) -> Proposal | None:
        """Propose gains for the selected vehicle's identified plant at the sliders' margin/crossover."""
        vid = self.ctx.vid
        with self._lock:
            ident = self._ident.get(vid) if vid is not None else None
            self._design_gen += 1
            gen = self._design_gen
        if vid is None or ident is None:
            return None
        pm, wc = float(self.pm.value), float(self.wc.value)
        try:
            prop = self.tuner(vid).propose(ident, pm_deg=pm, wc=wc, delay=DEFAULT_DELAY_S)
        except ValueError as e:
            with self._lock:
                self._proposal.pop(vid, None)
            self.proposal_html.content = f'<div style="font-size:0.85em;color:#e53935">{html.escape(str(e))}</div>'
            self.apply_btn.disabled = True
            return None
        with self._lock:
            if gen != self._design_gen or vid != self.ctx.vid:
                return prop  # a newer design request (or another vehicle) owns the display
            self._proposal[vid] = prop
        self._show_proposal(prop)
        self.apply_btn.disabled = self.running
        return prop

    def _show_proposal(self, p: Proposal) -> None:
        self.proposal_html.content = (
            '<table style="width:100%;font-size:0.8em;border-collapse:collapse">'
            '<tr style="opacity:0.7"><th></th><th style="text-align:right">proposed</th>'
            '<th style="text-align:right">current</th></tr>'
            f'<tr><td>Kp [1/rad]</td><td style="text-align:right"><b>{p.kp:.4f}</b></td>'
            f'<td style="text-align:right">{p.current_kp:.4f}</td></tr>'
            f'<tr><td>Kd [s/rad]</td><td style="text-align:right"><b>{p.kd:.4f}</b></td>'
            f'<td style="text-align:right">{p.current_kd:.4f}</td></tr>'
            f'<tr><td>phase margin</td><td style="text-align:right">{_fmt(p.phase_margin_deg, ".1f")}&deg;</td>'
            f'<td style="text-align:right">{_fmt(p.current_phase_margin_deg, ".1f")}&deg;</td></tr>'
            f'<tr><td>gain margin</td><td style="text-align:right">{_fmt(p.gain_margin_db, ".1f")} dB</td>'
            f'<td style="text-align:right">{_fmt(p.current_gain_margin_db, ".1f")} dB</td></tr>'
            f'<tr><td>crossover</td><td style="text-align:right">{_fmt(p.crossover_rad_s, ".2f")} rad/s</td>'
            f'<td style="text-align:right">{_fmt(p.current_crossover_rad_s, ".2f")} rad/s</td></tr>'
            '</table>'
            f'<div style="font-size:0.75em;opacity:0.75">overshoot {p.overshoot_percent:.0f} %, settling (2 %) '
            f'{p.settling_s:.2f} s; fin delay {1000 * p.delay_s:.0f} ms in the loop</div>')
        t = np.asarray(p.t, dtype=float)
        cur = np.nan_to_num(np.asarray(p.step_current, dtype=float), nan=0.0)
        self.step_plot.data = (t, np.round(np.asarray(p.step_proposed), 4), np.round(cur, 4), np.ones_like(t))
        b = bode_data(p.k, p.a, p.kp, p.kd, BODE_W, p.delay_s)
        self.bode_plot.data = (BODE_W, np.round(b["open_loop_mag_db"], 2), np.round(b["open_loop_phase_deg"], 2),
                               np.full_like(BODE_W, -180.0))

    # -- 3. apply / undo ---------------------------------------------------------------------------------
    def apply(self) -> dict[str, float] | None:
        """Write the shown proposal to the selected vehicle; returns what it confirmed (blocking)."""
        vid = self.ctx.vid
        with self._lock:
            prop = self._proposal.get(vid) if vid is not None else None
        if vid is None or prop is None or self.running:
            return None
        tuner = self.tuner(vid)
        try:
            confirmed = tuner.apply(prop)
        except ValueError as e:
            self.applied_html.content = f'<div style="font-size:0.85em;color:#e53935">{html.escape(str(e))}</div>'
            return None
        self._after_write(vid, confirmed, "applied")
        return confirmed

    def undo(self) -> dict[str, float] | None:
        vid = self.ctx.vid
        if vid is None:
            return None
        try:
            confirmed = self.tuner(vid).undo()
        except ValueError as e:
            self.applied_html.content = f'<div style="font-size:0.85em;color:#e53935">{html.escape(str(e))}</div>'
            return None
        self._after_write(vid, confirmed, "restored")
        return confirmed

    def _after_write(self, vid: str, confirmed: dict[str, float], what: str) -> None:
        self.last_confirmed = dict(confirmed)
        vals = ", ".join(f"{n} = <b>{v:.4f}</b>" for n, v in confirmed.items())
        self.applied_html.content = (f'<div style="font-size:0.85em;color:#43a047">{html.escape(vid)} {what}: '
                                     f'{vals} (confirmed by the vehicle)</div>')
        self._show_history(vid)
        if vid == self.ctx.vid:
            self.design()  # the "current" column follows the vehicle's gains

    def _show_history(self, vid: str) -> None:
        t = self.tuner(vid)
        depth = sum(1 if h.action == "apply" else -1 for h in t.history)  # the Tuner's undo stack
        self.undo_btn.disabled = depth <= 0
        rows = []
        for h in reversed(t.history[-8:]):
            rows.append(f"<tr><td>{time.strftime('%H:%M:%S', time.localtime(h.stamp))}</td><td>{h.action}</td>"
                        f"<td>{_fmt(h.k, '.2f')}/{_fmt(h.a, '.2f')}</td>"
                        f"<td>{h.gains.get('ROLL_KP', math.nan):.3f}</td>"
                        f"<td>{h.gains.get('ROLL_KD', math.nan):.3f}</td></tr>")
        self.history_html.content = (
            "" if not rows else
            '<table style="width:100%;font-size:0.75em;border-collapse:collapse">'
            '<tr style="opacity:0.7"><th style="text-align:left">time</th><th></th><th>k/a</th><th>Kp</th>'
            '<th>Kd</th></tr>' + "".join(rows) + "</table>")

    # -- selection ---------------------------------------------------------------------------------------
    def _show_vehicle(self) -> None:
        """Another vehicle was selected: show what this tab knows about it (a running identification of
        the previous vehicle goes on; its result is kept for when it is selected again)."""
        vid = self.ctx.vid
        with self._lock:
            ident = self._ident.get(vid) if vid is not None else None
            prop = self._proposal.get(vid) if vid is not None else None
            known = vid in self._tuners if vid is not None else False
        if ident is not None:
            self._show_ident(ident)
        else:
            self.result.content = ""
        if prop is not None:
            self._show_proposal(prop)
        else:
            self.proposal_html.content = _SMALL.format("identify first")
        self.apply_btn.disabled = prop is None or self.running
        with self._lock:
            stale_confirm = self.needs_confirm is not None and self.needs_confirm != vid
            if stale_confirm:
                self.needs_confirm = None
        if stale_confirm:
            self._hide_confirm()  # the confirm was for the vehicle no longer selected
        if known and vid is not None:
            self._show_history(vid)
        else:
            self.history_html.content = ""
            self.undo_btn.disabled = True
        self.applied_html.content = ""
