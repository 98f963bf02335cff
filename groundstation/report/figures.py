"""The paper report's figures (matplotlib, Agg): one function per paper figure, same look throughout.

Each `figNN(..., path)` draws paper figure NN (Fig. 1-4, 7, 10-15) from the typed results of
groundstation.report.results (the experiment it shows, nothing else) and writes a PNG. Conventions:
angles in degrees on every axis, time in s, titles name the paper figure, the start-up calibration
(t < 1 s) is shaded, references are dashed grey, truth green and the onboard estimate black (the
paper's Fig. 11 colours).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from groundstation.report.results import (  # noqa: E402
    AoaResult,
    DesignResult,
    EstimatorsResult,
    ExperimentResults,
    FigureInfo,
    LoopsRun,
    RollRun,
    SineRun,
    SysidResult,
    YawRateFit,
    YawTry,
)

DPI = 120
STYLE = {
    "figure.dpi": DPI, "savefig.dpi": DPI, "font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9,
    "legend.fontsize": 8, "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False,
    "axes.spines.right": False, "legend.framealpha": 0.85, "lines.linewidth": 1.4,
}
C = {"ref": "0.45", "true": "#2ca02c", "est": "black", "pd": "#1f77b4", "ff": "#d62728", "model": "#ff7f0e",
     "meas": "#1f77b4", "gyro": "#9467bd", "accel": "#8c564b", "neutral": "#1f77b4",
     "bottom_heavy": "#d62728", "cal": "0.92"}
CALIBRATION_S = 1.0
POSES_S = 45.0  # Fig. 15: heading arrows over the first 45 s


def _series(n: int) -> list[Any]:
    return [plt.cm.viridis(x) for x in np.linspace(0.0, 0.85, n)]


def _deg(x: np.ndarray) -> np.ndarray:
    return np.degrees(np.asarray(x, dtype=float))


def _shade_calibration(ax: Any, label: bool = False) -> None:
    ax.axvspan(0.0, CALIBRATION_S, color=C["cal"], zorder=0, label="calibration" if label else None)


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _legend_below(fig: Any, axes: list[Any], ncol: int = 4) -> None:
    """One legend for several panels, below them, so that no curve is hidden behind it."""
    seen: dict[str, Any] = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=ncol, frameon=False)


def _title(fig: Any, n: int, text: str) -> None:
    fig.suptitle(f"Fig. {n} (simulated): {text}", fontsize=11, fontweight="bold")


# -- one function per paper figure -------------------------------------------------------------------
def fig01(aoa: Mapping[int, AoaResult], path: Path) -> Path:
    rows = list(aoa.values())
    a = np.array([r.aoa_deg for r in rows])
    v = np.array([r.speed_m_s for r in rows]) * 100.0
    auth = np.array([r.k_f / r.roll_inertia for r in rows])
    fig, ax = plt.subplots(figsize=(7.0, 4.2), layout="constrained")
    ax.plot(a, v, "o-", color=C["pd"], label="forward speed")
    ax.set_xlabel("fin angle of attack α (deg)")
    ax.set_ylabel("steady forward speed (cm/s)", color=C["pd"])
    ax.set_xticks(a)
    ax2 = ax.twinx()
    ax2.plot(a, auth, "s--", color=C["ff"], label="roll authority k = k_f / J")
    ax2.set_ylabel("roll authority k_f / J (rad/s² per unit u)", color=C["ff"])
    ax2.grid(False)
    ax2.spines["right"].set_visible(True)
    ax.axvline(60.0, color=C["ref"], ls=":", lw=1)
    ax.annotate("nominal α = 60°", (60.0, ax.get_ylim()[1]), xytext=(4, -12), textcoords="offset points",
                fontsize=8, color=C["ref"])
    lines = ax.get_lines()[:1] + ax2.get_lines()
    ax.legend(lines, [str(ln.get_label()) for ln in lines], loc="center left")
    _title(fig, 1, "speed vs pectoral-fin angle of attack (3 Hz beat, A = π/4)")
    return _save(fig, path)


def fig02(aoa_steps: Mapping[int, RollRun], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7.0, 4.2), layout="constrained")
    _shade_calibration(ax, label=True)
    for col, (a, run) in zip(_series(len(aoa_steps)), aoa_steps.items(), strict=True):
        c = run.cols
        ts = run.metrics.settling_s
        lab = f"α = {a}° (settles in {ts:.2f} s)" if math.isfinite(ts) else f"α = {a}° (not settled)"
        ax.plot(c["t"], _deg(c["true_roll"]), color=col, label=lab)
    ax.axhline(90.0, color=C["ref"], ls="--", label="φ_ref = π/2")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("roll φ (deg)")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5))
    _title(fig, 2, "roll step to π/2 on the holder at four fin angles of attack")
    return _save(fig, path)


def fig03(s: SysidResult, path: Path) -> Path:
    fs = s.fs
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), layout="constrained")
    n = min(len(s.u), int(10 * fs))
    t = np.arange(n) / fs
    ax = axes[0]
    ax.plot(t, _deg(s.p[:n]), color=C["meas"], lw=0.9, label="measured (bias-corrected gyro)")
    ax.plot(t, _deg(s.model_p[:n]), color=C["model"], lw=1.2, label="identified model")
    ax.set_ylabel("roll rate p (deg/s)")
    ax.set_title(f"white noise u ~ N(0, 0.3) on the holder (first 10 s of {s.duration_s:.0f} s)")
    ax.legend(loc="upper right", ncol=2)
    ax = axes[1]
    ax.plot(s.t_v, _deg(s.p_v), color=C["meas"], lw=0.9, label="measured (2.44 deg/s gyro resolution)")
    ax.plot(s.t_v, _deg(s.model_p_v), color=C["model"], label="identified model")
    ax.set_ylabel("roll rate p (deg/s)")
    ax.set_title(f"validation: sine u = {s.sine_amp} sin(2π {s.sine_freq} t), open loop")
    ax.legend(loc="upper right", ncol=2)
    ax = axes[2]
    ax.plot(s.t_v, _deg(s.roll_v), color=C["meas"], label="simulated fish")
    ax.plot(s.t_v, _deg(s.model_roll_v), color=C["model"], ls="--", label="identified model")
    ax.set_ylabel("roll φ (deg)")
    ax.set_xlabel("t (s)")
    ax.set_title("roll angle for the same sine input")
    ax.legend(loc="upper right", ncol=2)
    txt = (f"identified G(s) = {s.k:.3f} / (s (s + {s.a:.3f}))   paper: 21.001 / (s (s + 1.923))\n"
           f"fit {s.fit_percent:.1f} % on the {s.fit_on} record")
    axes[1].text(0.01, 0.04, txt, transform=axes[1].transAxes, fontsize=8, va="bottom",
                 bbox={"boxstyle": "round", "fc": "white", "ec": "0.7"})
    _title(fig, 3, "model validation of the identified roll plant")
    return _save(fig, path)


def fig04(de: DesignResult, path: Path) -> Path:
    b, d = de.bode, de.design
    w = np.asarray(b["omega"])
    fig, (am, ap) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True, layout="constrained")
    curves = (("plant", "plant G(s)", "0.5", ":"), ("controller", "PD controller C(s)", C["pd"], "-"),
              ("open_loop", "open loop C G", C["ff"], "-"),
              ("closed_loop", "closed loop φ/φ_ref", C["true"], "-"))
    for key, label, col, ls in curves:
        am.semilogx(w, b[f"{key}_mag_db"], color=col, ls=ls, label=label)
        ap.semilogx(w, b[f"{key}_phase_deg"], color=col, ls=ls, label=label)
    wc, pm = d.crossover_rad_s, d.phase_margin_deg
    for ax in (am, ap):
        ax.axvline(wc, color=C["ref"], ls="--", lw=1)
    am.axhline(0.0, color=C["ref"], lw=0.8)
    ap.axhline(-180.0, color=C["ref"], lw=0.8)
    ap.annotate("", xy=(wc, -180.0), xytext=(wc, -180.0 + pm),
                arrowprops={"arrowstyle": "<->", "color": C["ff"], "lw": 1.5})
    ap.text(wc / 1.12, -180.0 + 0.3 * pm, f"PM = {pm:.1f}°", color=C["ff"], va="center", ha="right",
            bbox={"fc": "white", "ec": "none", "pad": 1.0})
    am.text(wc * 1.1, 5, f"ω_c = {wc:.2f} rad/s", color=C["ref"])
    am.set_ylabel("magnitude (dB)")
    ap.set_ylabel("phase (deg)")
    ap.set_xlabel("ω (rad/s)")
    am.legend(loc="lower left")
    am.set_title(f"PD on the identified plant: Kp = {d.kp:.3f}, Kd = {d.kd:.4f} s "
                 f"(k = {d.k:.2f}, a = {d.a:.3f})")
    am.set_ylim(max(-60.0, float(np.min(b["closed_loop_mag_db"])) - 5), None)
    _title(fig, 4, "Bode plot of the controller and the open and closed loop")
    return _save(fig, path)


def fig07(e: EstimatorsResult, path: Path) -> Path:
    c, cold = e.cols, e.convergence
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), layout="constrained")
    for ax, ang in zip(axes[:2], ("roll", "pitch"), strict=True):
        _shade_calibration(ax, label=ang == "roll")
        ax.plot(c["t"], _deg(c[f"true_{ang}"]), color=C["true"], lw=2.2, label="true")
        ax.plot(c["t"], _deg(c[f"fused_{ang}"]), color=C["est"], label="complementary filter (both)")
        ax.plot(c["t"], _deg(c[f"gyro_only_{ang}"]), color=C["gyro"], ls="--", label="gyroscopes only")
        ax.plot(c["t"], _deg(c[f"accel_only_{ang}"]), color=C["accel"], ls="-.", label="accelerometers only")
        ax.set_ylabel(f"{ang} (deg)")
        rms = {k: e.rms_deg(k, ang) for k in ("fused", "gyro_only", "accel_only")}
        ax.set_title(f"{ang}: RMS error fused {rms['fused']:.2f}°, gyro-only {rms['gyro_only']:.2f}°, "
                     f"accel-only {rms['accel_only']:.2f}°")
    axes[1].legend(*axes[0].get_legend_handles_labels(), loc="upper center", bbox_to_anchor=(0.5, -0.2),
                   ncol=5, frameon=False)
    axes[1].set_xlabel("t (s)")
    ax = axes[2]
    ax.semilogy(cold.t, np.maximum(cold.cold_error_deg, 1e-3), color=C["est"],
                label="cold start (level guess)")
    ax.semilogy(cold.t, np.maximum(cold.calibrated_error_deg, 1e-3), color=C["pd"], ls="--",
                label="with start-up calibration")
    ax.axhline(cold.tol_deg, color=C["ref"], ls=":", label=f"{cold.tol_deg:.0f}° tolerance")
    ax.axvline(0.5, color=C["ff"], ls="--", lw=1, label="paper: first half second")
    tc = cold.cold_convergence_s
    ax.set_title(f"convergence, fish held still at roll {cold.true_roll_deg:.0f}°, pitch "
                 f"{cold.true_pitch_deg:.0f}°: within {cold.tol_deg:.0f}° after {tc:.3f} s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("max |roll, pitch error| (deg)")
    ax.legend(loc="upper right")
    _title(fig, 7, "attitude estimation: sensor fusion vs one sensor")
    return _save(fig, path)


def fig10(presets: Mapping[str, RollRun], path: Path) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True, layout="constrained")
    for preset, ls, label in (("neutral", "--", "neutrally buoyant"), ("bottom_heavy", "-", "bottom-heavy")):
        r = presets[preset]
        c = r.cols
        col = C[preset]
        axes[0].plot(c["t"], _deg(c["true_roll"]), color=col, ls=ls, label=label)
        axes[1].plot(c["t"], r.k_f * c["u"] * 1e3, color=col, ls=ls, label=label)
        axes[2].plot(c["t"], c["u"], color=col, ls=ls, label=label)
    ref = presets["neutral"].cols
    axes[0].plot(ref["t"], _deg(np.where(ref["t"] >= CALIBRATION_S, ref["roll_ref"], np.nan)), color=C["ref"],
                 ls=":", label="φ_ref")
    for ax in axes:
        _shade_calibration(ax)
    axes[0].set_ylabel("roll φ (deg)")
    axes[1].set_ylabel("τ_x = k_f u (mN m)")
    axes[2].set_ylabel("control input u")
    axes[2].set_xlabel("t (s)")
    axes[2].set_ylim(-0.55, 0.55)
    axes[0].legend(loc="lower right")
    bh = presets["bottom_heavy"].metrics.final_error_deg
    axes[0].set_title(f"roll step to π/4 with the PD; bottom-heavy steady error {bh:.1f}° (restoring torque)")
    axes[1].set_title("finbeat-averaged roll torque (Eq. 9)")
    _title(fig, 10, "roll control, neutrally buoyant (dashed) and bottom-heavy (solid)")
    return _save(fig, path)


def fig11(steps: Mapping[int, RollRun], path: Path) -> Path:
    targets = tuple(steps)
    fig, axes = plt.subplots(len(targets), 1, figsize=(7.5, 2.4 * len(targets) + 0.6), sharex=True,
                             layout="constrained")
    for ax, tgt in zip(axes, targets, strict=True):
        r = steps[tgt]
        c, m = r.cols, r.metrics
        _shade_calibration(ax, label=tgt == targets[0])
        ax.axhline(float(tgt), color=C["ref"], ls="--", label="φ_ref")
        ax.plot(c["t"], _deg(c["true_roll"]), color=C["true"], lw=2.2, label="actual (holder encoder)")
        ax.plot(c["t"], _deg(c["est_roll"]), color=C["est"], lw=1.0, label="estimate (sensor fusion)")
        ax.set_ylabel("roll φ (deg)")
        dev = float("nan") if m.max_deviation_deg is None else m.max_deviation_deg
        extra = (f"overshoot {m.overshoot_percent:.1f} %, settling {m.settling_s:.2f} s, "
                 if tgt != 0 else f"max deviation {dev:.2f}°, ")
        ax.set_title(f"φ_ref = {tgt}°: {extra}final error {m.final_error_deg:.2f}°, "
                     f"estimate RMS error {m.est_rms_error_deg:.2f}°")
    _legend_below(fig, axes[:1], ncol=4)
    axes[-1].set_xlabel("t (s)")
    _title(fig, 11, "roll stabilisation on the holder: estimate vs actual")
    return _save(fig, path)


def fig12(held_runs: Mapping[int, RollRun], held: YawRateFit, path: Path) -> Path:
    rolls = tuple(held_runs)
    fig = plt.figure(figsize=(9.5, 5.8), layout="constrained")
    gs = fig.add_gridspec(2, 2, width_ratios=(1.7, 1.0))
    ar, ay, af = fig.add_subplot(gs[0, 0]), fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[:, 1])
    ay.sharex(ar)
    for col, r in zip(_series(len(rolls)), rolls, strict=True):
        c = held_runs[r].cols
        ar.plot(c["t"], _deg(c["true_roll"]), color=col, label=f"φ_ref = {r}°")
        ay.plot(c["t"], _deg(np.unwrap(c["true_yaw"])), color=col)
    for ax in (ar, ay):
        _shade_calibration(ax)
        ax.axvline(held.t_from_s, color=C["ref"], ls=":", lw=1)
    ar.set_ylabel("roll φ (deg)")
    ay.set_ylabel("yaw ψ (deg)")
    ay.set_xlabel("t (s)")
    ay.legend(*ar.get_legend_handles_labels(), loc="upper left")
    ay.set_title(f"yaw grows linearly (rate fitted from t = {held.t_from_s:.0f} s, dotted)")
    x, y = np.asarray(held.roll_deg), np.asarray(held.yaw_rate_deg_s)
    af.scatter(x, y, c=_series(len(rolls)), s=40, zorder=3, label="held-roll runs")
    xx = np.linspace(0.0, max(x) * 1.1, 10)
    af.plot(xx, held.slope * xx, color=C["ff"], ls="--",
            label=f"slope {held.slope:.3f} (deg/s) per deg")
    af.set_xlabel("mean roll φ (deg)")
    af.set_ylabel("yaw rate dψ/dt (deg/s)")
    af.set_xlim(0.0, None)
    af.set_ylim(0.0, None)
    af.legend(loc="upper left")
    af.set_title("yaw rate vs roll")
    _title(fig, 12, "roll held by the fins turns the free-swimming fish")
    return _save(fig, path)


def fig13(yaw: Mapping[int, YawTry], path: Path) -> Path:
    """Yaw through roll on the holder: true heading (solid) and the IMU heading the controller flies by
    (thin dotted), which differ by the gyro's yaw drift (no magnetometer)."""
    fig, (ay, ar) = plt.subplots(2, 1, figsize=(7.5, 6.2), sharex=True, layout="constrained")
    sat = None
    for col, (tgt, r) in zip(_series(len(yaw)), yaw.items(), strict=True):
        c, m = r.cols, r.metrics
        sat = m.roll_sat_deg
        ay.plot(c["t"], _deg(np.unwrap(c["true_yaw"])), color=col, label=f"ψ_ref = {tgt}° "
                f"(IMU-yaw error {m.final_error_deg:.1f}°, true {m.true_final_error_deg:.1f}°)")
        if "est_yaw" in c:
            ay.plot(c["t"], _deg(np.unwrap(c["est_yaw"])), color=col, ls=":", lw=1.0)
        ay.axhline(float(tgt), color=col, ls="--", lw=0.9)
        ar.plot(c["t"], _deg(np.unwrap(c["true_roll"])), color=col)
    if sat is not None:
        for s in (sat, -sat):
            ar.axhline(s, color=C["ref"], ls=":", lw=1)
        ar.text(0.01, 0.93, f"roll saturation ±{sat:.0f}°", transform=ar.transAxes, fontsize=8,
                color=C["ref"])
    for ax in (ay, ar):
        _shade_calibration(ax)
    ay.set_ylabel("yaw ψ (deg): true —, IMU ···")
    ar.set_ylabel("roll φ (deg)")
    ar.set_xlabel("t (s)")
    _legend_below(fig, [ay], ncol=2)
    _title(fig, 13, "yaw control through roll: four tries on the 2-DoF holder")
    return _save(fig, path)


def fig14(pd: SineRun, ff: SineRun, path: Path) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True, layout="constrained")
    c0 = pd.cols
    axes[0].plot(c0["t"], _deg(np.where(c0["t"] >= CALIBRATION_S, c0["roll_ref"], np.nan)), color=C["ref"],
                 ls="--", label="φ_ref = (π/2) sin(2π 0.2 t)")
    for r, col, lab in ((pd, C["pd"], "PD"), (ff, C["ff"], "PD + feedforward")):
        c = r.cols
        rms = r.metrics.rms_error_deg
        axes[0].plot(c["t"], _deg(np.unwrap(c["est_roll"])), color=col, label=f"{lab} (RMS error {rms:.1f}°)")
        axes[1].plot(c["t"], _deg(c["est_pitch"]), color=col, label=lab)
        axes[2].plot(c["t"], _deg(np.unwrap(c["est_yaw"])), color=col, label=lab)
    for ax, name in zip(axes, ("roll φ", "pitch θ", "yaw ψ"), strict=True):
        _shade_calibration(ax, label=name == "roll φ")
        ax.set_ylabel(f"{name} (deg)")
    _legend_below(fig, axes[:1], ncol=4)
    axes[2].set_xlabel("t (s)")
    axes[0].set_title("estimated Euler angles (sensor fusion), free swimming")
    _title(fig, 14, "tracking a sinusoidal roll reference (Eq. 12)")
    return _save(fig, path)


def fig15(r: LoopsRun, path: Path) -> Path:
    c, m = r.cols, r.metrics
    length, width = r.tank
    fig, ax = plt.subplots(figsize=(9.0, 4.9), layout="constrained")
    ax.add_patch(Rectangle((0, 0), length, width, fill=False, ec="0.3", lw=2))
    pts = np.column_stack([c["x"], c["y"]])
    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    lc = LineCollection(list(segs), cmap="viridis", array=c["t"][:-1], lw=1.2)
    ax.add_collection(lc)
    cb = fig.colorbar(lc, ax=ax, shrink=0.85)
    cb.set_label("t (s)")
    every = max(1, int(round(3.0 / float(np.median(np.diff(c["t"]))))))  # a frame every 3 s, as Fig. 15
    idx = np.arange(0, len(c["t"]), every)
    idx = idx[c["t"][idx] <= POSES_S]  # the first loops only: 240 s of arrows would hide the path
    yaw = c["true_yaw"][idx]
    ax.quiver(c["x"][idx], c["y"][idx], np.cos(yaw), np.sin(yaw), color="k", scale=60, width=0.0035,
              headwidth=3.5, zorder=3, label=f"heading every 3 s (first {POSES_S:.0f} s)")
    ax.plot(c["x"][0], c["y"][0], "o", color=C["ff"], ms=7, zorder=4, label="start")
    ax.set_xlim(-0.05, length + 0.05)
    ax.set_ylim(width + 0.05, -0.05)  # top view: world y (starboard) points down the page, z into it
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, along the tank)")
    ax.set_ylabel("y (m, across the tank)")
    ax.legend(loc="upper right", fontsize=8)
    inside = "stayed clear of the walls" if m.stayed_inside else (
        f"touched a wall (min clearance {m.min_clearance_m * 100:.1f} cm)")
    ax.set_title(f"{m.loops_completed:.1f} loops in {c['t'][-1]:.0f} s, mean speed "
                 f"{m.mean_speed_m_s * 100:.1f} cm/s, {inside}")
    _title(fig, 15, f"banked-turn loops around the {length:g} m x {width:g} m tank (top view)")
    return _save(fig, path)


def make_all(results: ExperimentResults, yaw_rate: YawRateFit, out: Path, figures: Mapping[str, FigureInfo],
             progress: Callable[[float, str], None] | None = None) -> dict[str, Path]:
    """Every figure into `out`; returns key -> path."""
    draw: dict[str, Callable[[Path], Path]] = {
        "fig01": lambda p: fig01(results.aoa, p),
        "fig02": lambda p: fig02(results.aoa_steps, p),
        "fig03": lambda p: fig03(results.sysid, p),
        "fig04": lambda p: fig04(results.design, p),
        "fig07": lambda p: fig07(results.estimators, p),
        "fig10": lambda p: fig10(results.presets, p),
        "fig11": lambda p: fig11(results.steps, p),
        "fig12": lambda p: fig12(results.held, yaw_rate, p),
        "fig13": lambda p: fig13(results.yaw, p),
        "fig14": lambda p: fig14(results.sine_pd, results.sine_ff, p),
        "fig15": lambda p: fig15(results.loops, p),
    }
    made: dict[str, Path] = {}
    with plt.rc_context(STYLE):  # type: ignore[arg-type]  # matplotlib types rc keys as a Literal
        for i, (key, info) in enumerate(figures.items()):
            made[key] = draw[key](out / info.file)
            if progress is not None:
                progress((i + 1) / len(figures), info.file)
    return made
