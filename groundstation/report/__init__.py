"""`boxfish paper --out DIR`: the paper's experiments in the simulator, as PNG figures and a summary.

Barbera, Pi, Deng, "Attitude Control for a Pectoral Fin Actuated Bio-inspired Robotic Fish": identify
G(s) (Eq. 10-11, Fig. 3), design the PD by the Bode method (Fig. 4), then fly Fig. 1-2, 7 and 10-15.
The package goes one way: experiments (run them, in a process pool) -> results (frozen dataclasses)
-> figures and summary (summary.json, summary.md, the table). `build_report` is the entry point of the
CLI (groundstation.cli.paper) and of the dashboard's Analysis tab.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from groundstation.report.experiments import Progress, choices, run_experiments
from groundstation.report.results import FIGURES
from groundstation.report.summary import summarise, summary_markdown, summary_table


def build_report(out_dir: str | Path, quick: bool = False, progress: Progress | None = None,
                 jobs: int | None = None) -> dict[str, Any]:
    """Run the experiments, write every figure PNG, summary.json and summary.md into out_dir.

    progress(fraction, label) is called as experiments and figures finish. Returns the content of
    summary.json: the summary, with "figures" (key -> {paper_figure, file, caption, path}), "table"
    (rows of summary.md) and "wall_s".
    """
    # matplotlib is loaded here only: the spawned workers import this package to run the experiments
    from groundstation.report.figures import make_all

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    frac_runs = 0.85

    def sub(frac: float, label: str) -> None:
        if progress is not None:
            progress(frac_runs * frac, label)

    results = run_experiments(quick, sub, jobs)
    summary = summarise(results, quick)
    made = make_all(results, summary.yaw_rate_per_roll, out, FIGURES,
                    progress=None if progress is None else
                    (lambda f, label: progress(frac_runs + (1 - frac_runs) * f, label)))
    table = summary_table(summary)
    doc: dict[str, Any] = summary.to_json()
    for key, path in made.items():
        doc["figures"][key]["path"] = str(path)
    doc["table"] = [list(r) for r in table]
    doc["wall_s"] = round(time.perf_counter() - t0, 2)
    (out / "summary.json").write_text(json.dumps(doc, indent=2))
    (out / "summary.md").write_text(summary_markdown(summary, table, choices()))
    return doc
