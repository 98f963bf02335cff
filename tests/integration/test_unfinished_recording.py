"""An unfinished recording (a recorder killed before it wrote its footer) through the real commands.

A real recording (`boxfish record` of a synthetic vehicle in another process, over zenoh on loopback) is
cut as a crash would leave it: in the middle of a chunk, and just before the footer. `boxfish export`,
`boxfish estimate` and `boxfish replay` each read it up to its last complete record, say so in one warning
line (`boxfish X: warning: F is unfinished (no footer): read N messages up to t=T s`), and give exactly what
the finished file gives for those messages.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.opcode import Opcode
from mcap.reader import make_reader

from tests.support.child import child_env
from tests.support.ports import ROOT, free_port
from tests.support.synth import record_cli, start_publisher, wait_exit

TICKS = 3000  # 3000 State + 3000 Imu batches (and the Foxglove messages of each State): several chunks
FOOTER_BYTES = 1 + 8 + 20  # opcode, record length, summary start + summary offset start + summary crc
MAGIC_BYTES = 8
WARNING = re.compile(r"^boxfish (\w+): warning: (.+) is unfinished \(no footer\): read (\d+) messages up to "
                     r"t=(\d+\.\d) s$")


def boxfish(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], capture_output=True, text=True,
                          timeout=300, cwd=ROOT, env=child_env())


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("unfinished") / "run.mcap"
    port = free_port()
    with start_publisher(port, TICKS) as _pub, \
            record_cli(port, out, "--max-messages", str(2 * TICKS), "--duration", "240") as rec:
        assert wait_exit(rec, 300.0) == 0, rec.output()
    return out


def _cut(recording: Path, where: str) -> Path:
    """A copy of the recording as a crash leaves it: cut inside its third chunk, or just before the footer."""
    data = recording.read_bytes()
    with open(recording, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) >= 4, "the recording needs several chunks"
    if where == "mid-chunk":
        chunk = summary.chunk_indexes[2]
        at = chunk.chunk_start_offset + chunk.chunk_length // 2
        assert chunk.chunk_start_offset < at < chunk.chunk_start_offset + chunk.chunk_length
    else:
        at = len(data) - MAGIC_BYTES - FOOTER_BYTES
        assert data[at] == Opcode.FOOTER, "the footer record starts here"
    cut = recording.with_name(f"{where}.mcap")
    cut.write_bytes(data[:at])
    return cut


def _warning(stderr: str, command: str, path: Path) -> tuple[int, float]:
    """(N, T) of the one warning line; the command said nothing else on stderr."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    m = WARNING.match(lines[0])
    assert m is not None, lines[0]
    assert (m.group(1), m.group(2)) == (command, str(path)), lines[0]
    return int(m.group(3)), float(m.group(4))


def _csv_lines(folder: Path) -> dict[str, list[str]]:
    return {p.name: p.read_text().splitlines() for p in sorted(folder.glob("*.csv"))}


@pytest.fixture(scope="module")
def finished(recording: Path) -> dict[str, dict[str, list[str]]]:
    """What the commands give for the finished file (no warning)."""
    folder = recording.with_name("full_csv")
    r = boxfish("export", str(recording), "--csv", str(folder))
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr
    q = recording.with_name("full_q.csv")
    r = boxfish("estimate", "--from", str(recording), "--out", str(q))
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr
    return {"csv": _csv_lines(folder), "q": {"q": q.read_text().splitlines()}}


@pytest.mark.parametrize("where", ["mid-chunk", "before-footer"])
def test_export_and_estimate_read_an_unfinished_recording_as_far_as_it_goes(
        recording: Path, finished: dict[str, dict[str, list[str]]], where: str) -> None:
    cut = _cut(recording, where)
    folder = cut.with_name(f"{where}_csv")
    r = boxfish("export", str(cut), "--csv", str(folder))
    assert r.returncode == 0, r.stderr
    n, t = _warning(r.stderr, "export", cut)
    got = _csv_lines(folder)
    full = finished["csv"]
    assert set(got) == set(full) == {"synth1_tel_state.csv", "synth1_tel_imu.csv"}
    states, imu_rows = len(got["synth1_tel_state.csv"]) - 1, len(got["synth1_tel_imu.csv"]) - 1
    assert n == states + imu_rows // 4  # N counts messages: an Imu batch is 4 rows
    for name, lines in got.items():  # the first N messages of the finished file, exactly
        assert lines == full[name][: len(lines)], name
    if where == "mid-chunk":
        assert 0 < n < 2 * TICKS, n  # the chunks before the cut, nothing of the cut one
    else:
        assert n == 2 * TICKS and got == full  # only the footer is missing: everything is there
    first, last = (int(got["synth1_tel_state.csv"][k].split(",")[0]) for k in (1, -1))
    assert abs(t - (last - first) / 1e9) <= 0.05 + 0.01  # the span said is the span read (to 0.1 s)
    print(f"{where}: cut at {cut.stat().st_size} of {recording.stat().st_size} bytes: {r.stderr.strip()}")

    q = cut.with_name(f"{where}_q.csv")
    r = boxfish("estimate", "--from", str(cut), "--out", str(q))
    assert r.returncode == 0, r.stderr
    assert _warning(r.stderr, "estimate", cut) == (n, t)
    lines = q.read_text().splitlines()
    assert len(lines) - 1 == imu_rows  # one attitude per IMU sample read
    assert lines == finished["q"]["q"][: len(lines)]  # the estimate of the finished file, up to the cut


def test_replay_warns_once_and_plays_what_export_reads(recording: Path) -> None:
    cut = _cut(recording, "mid-chunk")
    r = boxfish("replay", str(cut), "--speed", "0", "--exit-at-end", "--listen", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode == 0, r.stderr
    n, _t = _warning(r.stderr, "replay", cut)
    sent = re.search(r"replay sent (\d+) messages \(0 skipped\)", r.stdout)
    assert sent is not None and int(sent.group(1)) == n, r.stdout


def test_an_unfinished_file_without_a_complete_message_is_one_error_line(recording: Path) -> None:
    head = recording.with_name("head.mcap")
    head.write_bytes(recording.read_bytes()[:200])  # the header and the start of the first chunk
    for argv in (["export", str(head), "--csv", str(head.with_name("head_csv"))],
                 ["estimate", "--from", str(head), "--out", str(head.with_name("head_q.csv"))]):
        r = boxfish(*argv)
        assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
        assert r.stderr.strip().splitlines() == [
            f"boxfish {argv[0]}: error: {head} is an unfinished MCAP recording (no footer) that stops before its "
            f"first complete message: " + ("nothing to export" if argv[0] == "export" else "no IMU samples")]
    assert not head.with_name("head_csv").exists() and not head.with_name("head_q.csv").exists()
