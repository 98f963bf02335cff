"""Analysis tab: run the paper's experiments (groundstation.offline.report.build_report) from the dashboard.

Why in the dashboard: the summary table (our identified plant, designed phase margin, estimator
convergence, step and tracking figures beside the paper's) and the figure PNGs are the project's
answer to "does this reproduce the paper"; one button gives it without a terminal. The job runs on
ctx.submit (never in the UI loop) with jobs=1 by default: build_report's spawn pool would start fresh
interpreters from inside the dashboard, in-process is the safer choice there. The run is simulation
only: it never touches the bus or the selected vehicle.
"""

from __future__ import annotations

import html
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from groundstation.ground.ui.context import UiContext
from groundstation.offline.report.plan import n_seeds

log = logging.getLogger(__name__)

DEFAULT_OUT = "reports/paper"
IMAGE_WIDTH = 720  # px sent to the browser: the panel is ~370 px wide, so this is sharp enough
MAX_SEEDS = 1000  # as `boxfish paper --seeds`
MIN_INTERVAL_N = 3  # the report's rule (groundstation/offline/report/stats.py): no 95 % interval from fewer seeds

Builder = Callable[..., dict[str, Any]]  # the signature of groundstation.offline.report.build_report


def load_png(path: str | Path, width: int = IMAGE_WIDTH) -> npt.NDArray[np.uint8]:
    """An RGB uint8 array of a PNG, scaled down to `width` (viser re-encodes it for the page)."""
    from PIL import Image

    with Image.open(path) as src:
        im = src.convert("RGB")
        if im.width > width:
            im = im.resize((width, max(1, round(im.height * width / im.width))), Image.Resampling.LANCZOS)
        return np.asarray(im, dtype=np.uint8)


def table_html(rows: list[list[str]]) -> str:
    """The summary rows (quantity, paper, ours, verdict, how) as a compact table; verdict and how under the
    name."""
    cell = "padding:3px 4px;border-bottom:1px solid rgba(128,128,128,0.25);vertical-align:top"
    out = ['<table style="width:100%;border-collapse:collapse;font-size:0.78em;line-height:1.35">',
           f'<tr style="text-align:left;opacity:0.75"><th style="{cell}">quantity</th>'
           f'<th style="{cell}">paper</th><th style="{cell}">ours</th></tr>']
    for row in rows:
        name, paper, ours = (html.escape(str(c)) for c in row[:3])
        note = html.escape(" · ".join(str(c) for c in row[3:] if c))
        sub = f'<div style="opacity:0.6;font-size:0.9em">{note}</div>' if note else ""
        out.append(f'<tr><td style="{cell}">{name}{sub}</td><td style="{cell}">{paper}</td>'
                   f'<td style="{cell};font-weight:600">{ours}</td></tr>')
    out.append("</table>")
    return "".join(out)


class Cancelled(Exception):
    """Raised from the progress callback to abort a run when the dashboard closes."""


class AnalysisPanel:
    """Run button, quick/full choice, progress bar, then the summary table and the figures."""

    def __init__(self, ctx: UiContext, builder: Builder | None = None, jobs: int = 1) -> None:
        self.ctx = ctx
        self._builder = builder
        self.jobs = int(jobs)
        self._lock = threading.Lock()
        self.running = False
        self.result: dict[str, Any] | None = None
        self.error = ""
        self.progress_log: list[tuple[float, str]] = []
        self._results: list[Any] = []  # handles of the last result, removed on the next run
        self.done = threading.Event()
        self.done.set()  # nothing running
        self._cancel = threading.Event()
        self.shown_images = 0
        gui = ctx.server.gui
        self.intro = gui.add_html(
            '<div style="font-size:0.8em;opacity:0.85">The paper\'s experiments in the simulator: identify '
            "G(s) from white noise (Fig. 3), design the PD by the Bode method (Fig. 4), then fly Fig. 1-2 and "
            "10-15 with those gains. Simulation only: no vehicle is commanded.</div>")
        self.quick = gui.add_checkbox("Quick (shorter runs)", True,
                                      hint="Shorter experiments (~15 s); untick for the full report (minutes)")
        # The number shows the seeds the run will use: the report's default for the quick or full run (as
        # `boxfish paper`), following the Quick box until the operator types another number.
        self.seeds = gui.add_number("Seeds (Monte Carlo)", n_seeds(True), min=1, max=MAX_SEEDS, step=1,
                                    hint=f"Runs per closed-loop experiment, for the mean and its 95 % interval "
                                         f"(default {n_seeds(True)} quick, {n_seeds(False)} full)")
        self.seeds_note = gui.add_html(self._seeds_note(True))
        self.out = gui.add_text("Output folder", DEFAULT_OUT, hint="Figures, summary.json and summary.md")
        self.run = gui.add_button("Run the paper's experiments", color="blue")
        self.bar = gui.add_progress_bar(0.0, visible=False, animated=True, color="blue")
        self.status = gui.add_html("")
        self.results = gui.add_folder("Results", expand_by_default=True, visible=False)
        self.run.on_click(lambda _e: self.start())
        self.quick.on_update(lambda _e: self._follow_quick())
        self.seeds.on_update(lambda _e: self._show_seeds_note())

    def _follow_quick(self) -> None:
        """Quick ticked or unticked: a seed count still at the other run's default takes this run's."""
        quick = bool(self.quick.value)
        if int(self.seeds.value) == n_seeds(not quick):
            self.seeds.value = n_seeds(quick)
        self._show_seeds_note()

    def _show_seeds_note(self) -> None:
        self.seeds_note.content = self._seeds_note(bool(self.quick.value), int(self.seeds.value))

    @staticmethod
    def _seeds_note(quick: bool, seeds: int | None = None) -> str:
        """`5 seeds: the default of the quick run` or `7 seeds (the quick run's default is 5)`."""
        default = n_seeds(quick)
        run = "quick" if quick else "full"
        seeds = default if seeds is None else seeds
        text = (f"{seeds} seeds: the default of the {run} run" if seeds == default
                else f"{seeds} seeds (the {run} run's default is {default})")
        if seeds < MIN_INTERVAL_N:
            text += f"; fewer than {MIN_INTERVAL_N}: means without a 95 % interval"
        return f'<div data-seeds-note style="font-size:0.8em;opacity:0.75;padding:0 10px 0.5em">{text}</div>'

    # -- the job ----------------------------------------------------------------------------------
    def start(self) -> bool:
        """Start a run in the background; False if one is already running."""
        with self._lock:
            if self.running:
                return False
            self.running = True
            self.error = ""
            self.progress_log = []
        self.done.clear()
        quick = bool(self.quick.value)
        seeds = max(1, int(self.seeds.value))
        out = Path(self.out.value.strip() or DEFAULT_OUT).expanduser()
        for h in (self.run, self.quick, self.seeds, self.out):
            h.disabled = True
        self.bar.value = 0.0
        self.bar.visible = True
        self._set_status(f"starting ({'quick' if quick else 'full'} run) &hellip;")
        self.ctx.submit(self._job, out, quick, seeds)
        return True

    def _progress(self, frac: float, label: str) -> None:  # called from the job's thread
        if self._cancel.is_set():
            raise Cancelled("dashboard closing")
        frac = min(1.0, max(0.0, float(frac)))
        with self._lock:
            self.progress_log.append((frac, label))
        self.bar.value = round(100.0 * frac, 1)
        self._set_status(f"{100 * frac:.0f} % &middot; {html.escape(label)}")

    def _job(self, out: Path, quick: bool, seeds: int) -> None:
        t0 = time.perf_counter()
        try:
            if self._builder is not None:
                build = self._builder
            else:
                from groundstation.offline.report import build_report as build
            result = build(out, quick=quick, progress=self._progress, jobs=self.jobs, seeds=seeds)
            with self._lock:
                self.result = result
            self._show(result, out, time.perf_counter() - t0)
        except Cancelled:
            log.info("paper report cancelled")
            with self._lock:
                self.error = "cancelled"
        except Exception as e:
            log.exception("paper report failed")
            with self._lock:
                self.error = f"{type(e).__name__}: {e}"
            self._set_status(f'<span style="color:#e03131">failed: {html.escape(self.error)}</span>')
        finally:
            self.bar.visible = False
            for h in (self.run, self.quick, self.seeds, self.out):
                h.disabled = False
            with self._lock:
                self.running = False
            self.done.set()

    def close(self, timeout: float = 30.0) -> None:
        """Abort a running report at its next progress step (the dashboard calls this on stop)."""
        self._cancel.set()
        self.done.wait(timeout)

    # -- results ----------------------------------------------------------------------------------
    def _set_status(self, text: str) -> None:
        self.status.content = f'<div style="font-size:0.8em;opacity:0.9">{text}</div>'

    def _show(self, result: dict[str, Any], out: Path, took: float) -> None:
        gui = self.ctx.server.gui
        for h in self._results:
            h.remove()
        self._results = []
        figures = sorted(result.get("figures", {}).values(),  # the paper's figures in order, then ours
                         key=lambda f: (f.get("paper_figure") is None, f.get("paper_figure") or 0))
        images: list[tuple[str, npt.NDArray[np.uint8]]] = []
        for f in figures:
            path = f.get("path")
            if not path or not Path(path).exists():
                continue
            name = f"Fig. {f['paper_figure']}" if f.get("paper_figure") else "Not in the paper"
            images.append((f"{name}: {f.get('caption', '')}", load_png(path)))
        with self.results:
            self._results.append(gui.add_html(table_html(result.get("table", []))))
            figs = gui.add_folder(f"Figures ({len(images)}; PNGs in the output folder)", expand_by_default=True)
            with figs:
                for label, img in images:
                    self._results.append(gui.add_image(img, label=label, format="png"))
            self._results.append(figs)
        self.results.visible = True
        self.shown_images = len(images)
        self._set_status(f"done in {took:.0f} s &middot; {len(images)} figures &middot; "
                         f"<code>{html.escape(str(out))}</code>")
