"""`boxfish paper`: run the paper's experiments in the simulator, write figures and a summary."""

from __future__ import annotations

import argparse

from groundstation.cli.common import Subparsers, number_in, output_dir


def run(args: argparse.Namespace) -> int:
    out = output_dir(args.out, "--out folder")
    from tqdm import tqdm

    from groundstation.offline.report import build_report

    bar = tqdm(total=1000, desc="paper", unit="", bar_format="{l_bar}{bar}| {elapsed} {postfix}")

    def progress(frac: float, label: str) -> None:
        bar.n = int(round(1000 * frac))
        bar.set_postfix_str(label)
        bar.refresh()

    try:
        summary = build_report(out, quick=args.quick, progress=progress, jobs=args.jobs, seeds=args.seeds)
    finally:
        bar.close()
    table, figures, mc = summary["table"], summary["figures"], summary["monte_carlo"]
    experiment_cpu, figures_cpu = summary["experiment_cpu_s"], summary["figures_cpu_s"]
    # summary.json's own shapes (groundstation.offline.report.build_report)
    assert isinstance(table, list) and isinstance(figures, dict) and isinstance(mc, dict)
    assert isinstance(experiment_cpu, dict) and isinstance(figures_cpu, dict)
    for row in table:
        print(f"  {row[0]}: paper {row[1]}, ours {row[2]} -> {row[3]}")
    cpu = sum(experiment_cpu.values()) + sum(figures_cpu.values())
    print(f"wrote {len(figures)} figures, summary.json and summary.md to {out} in "
          f"{summary['wall_s']:.1f} s (every run in after {summary['runs_wall_s']:.1f} s; {cpu:.0f} CPU-s in the "
          f"jobs; {mc['seeds']} seeds)", flush=True)
    return 0


def register(sub: Subparsers) -> None:
    p = sub.add_parser("paper", help="run the paper's experiments; write figures and a summary")
    p.add_argument("--out", required=True, help="output folder (created if its parent exists)")
    p.add_argument("--quick", action="store_true", help="shorter runs (tests, previews)")
    p.add_argument("--jobs", type=number_in(1, 64, integer=True, what="--jobs"), default=None,
                   help="worker processes on the sweep's Dask LocalCluster (default 2; 1 = in-process)")
    p.add_argument("--seeds", type=number_in(1, 1000, integer=True, what="--seeds"), default=None,
                   help="Monte Carlo seeds of every closed-loop experiment (default 20, 5 with --quick)")
    p.set_defaults(handler=run)
