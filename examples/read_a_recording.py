"""Read a recording made by `boxfish record`: its channels, how many messages each, and the range of the roll.

Shows the recording API that `boxfish export` and `boxfish replay` use (groundstation/__init__.py):
`groundstation.read_messages` yields the bus messages of an MCAP file in log-time order (the Foxglove channels the
recorder derived for its 3D panel are left out), and `RecordedMessage.message()` decodes one back to the contract's
type (`protocol.State`, `protocol.Imu`, ...). An unfinished file (a killed recorder) is read up to its last complete
record, with a warning. With a vehicle on the bus (`boxfish sim`, say):

    boxfish record --out run.mcap --duration 10
    .venv/bin/python examples/read_a_recording.py run.mcap --plot roll.png

prints one line per channel (``  boxfish/boxfish1/tel/state  500``) and per vehicle the min/max of the State's
roll (the vehicle's estimate), and with --plot draws the roll over vehicle time.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from pathlib import Path

from groundstation import RecordingError, Unfinished, protocol, read_messages


def warn(info: Unfinished) -> None:
    print(f"warning: {info.describe()}", file=sys.stderr)


def read(path: Path) -> tuple[Counter[str], float, dict[str, list[protocol.State]]]:
    """(messages per channel, seconds from the first message to the last, every State per vehicle)."""
    counts: Counter[str] = Counter()
    states: dict[str, list[protocol.State]] = {}
    first = last = None
    for m in read_messages(path, partial=True, on_unfinished=warn):
        counts[m.topic] += 1
        first = m.log_time if first is None else first
        last = m.log_time
        msg = m.message()
        if isinstance(msg, protocol.State):
            states.setdefault(msg.vid, []).append(msg)
    span = 0.0 if first is None or last is None else (last - first) / 1e9
    return counts, span, states


def plot(states: dict[str, list[protocol.State]], title: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")  # a file only: no display needed
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4), dpi=100)
    for vid, ss in states.items():
        line, = ax.plot([s.t for s in ss], [math.degrees(s.roll) for s in ss], label=f"{vid} roll (estimate)")
        truth = [(s.t, math.degrees(s.true_roll)) for s in ss if s.true_roll is not None]
        if truth:
            ax.plot(*zip(*truth, strict=True), ls="--", color=line.get_color(), alpha=0.6, label=f"{vid} true roll")
    ax.set_title(title)
    ax.set_xlabel("vehicle time (s)")
    ax.set_ylabel("roll (deg)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Channels, message counts and the roll range of a recording.")
    parser.add_argument("recording", type=Path, help="an .mcap file written by boxfish record")
    parser.add_argument("--plot", type=Path, default=None, help="also draw the roll into this PNG")
    args = parser.parse_args(argv)
    if not args.recording.is_file():
        parser.error(f"{args.recording}: no such file")
    try:
        counts, span, states = read(args.recording)
    except RecordingError as e:  # not MCAP, empty, damaged: one line naming the file
        parser.exit(1, f"{parser.prog}: error: {e}\n")

    print(f"{args.recording}: {span:.1f} s, {len(counts)} channels, {sum(counts.values())} messages")
    for topic, n in sorted(counts.items()):
        print(f"  {topic}  {n}")
    for vid, ss in sorted(states.items()):
        rolls = [math.degrees(s.roll) for s in ss]
        print(f"State roll of {vid}: min {min(rolls):+.2f} deg, max {max(rolls):+.2f} deg over {len(ss)} States")
    if args.plot is not None and states:
        plot(states, f"State roll in {args.recording.name}", args.plot)
        print(f"plot -> {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
