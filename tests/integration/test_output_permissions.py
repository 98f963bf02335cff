"""Every file a `boxfish` command writes gets the user's usual permissions: 0o666 less the umask.

Each writer runs as a real process under `umask 027`, where the right mode (0o640) differs both from the
0o644 of the common umask and from the 0o600 a temporary file (mkstemp) is made with: `boxfish sweep`
wrote its CSV through mkstemp + os.replace and so was left private. The commands: sweep, run (CSV and
JSON), record, export (files and the folder it creates), estimate. `boxfish paper` writes with plain
open() (Path.write_text, matplotlib's savefig), the same path as `run`; it is not run here (minutes).
"""

from __future__ import annotations

import shlex
import stat
import subprocess
import sys
from pathlib import Path

from tests.support.child import child_env
from tests.support.ports import ROOT, free_port

UMASK = 0o027
FILE_MODE = 0o666 & ~UMASK  # 0o640
DIR_MODE = 0o777 & ~UMASK  # 0o750


def boxfish_under_umask(*args: str) -> subprocess.CompletedProcess[str]:
    """`boxfish ARGS` in a shell that set the umask first (as a user's login shell does)."""
    cmd = f"umask {UMASK:03o} && exec {shlex.quote(sys.executable)} -m groundstation.cli " + shlex.join(args)
    r = subprocess.run(["sh", "-c", cmd], capture_output=True, text=True, timeout=400, cwd=ROOT, env=child_env())
    assert r.returncode == 0, (args, r.stdout, r.stderr)
    return r


def mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_every_output_file_gets_the_users_usual_permissions(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep.csv"
    boxfish_under_umask("sweep", "roll-step", "--duration", "0.5", "--mc", "2", "--workers", "1", "--out", str(sweep))
    run_csv, run_json = tmp_path / "run.csv", tmp_path / "run.json"
    boxfish_under_umask("run", "roll-step", "--duration", "1", "--out", str(run_csv))
    boxfish_under_umask("run", "roll-step", "--duration", "1", "--out", str(run_json))
    rec = tmp_path / "rec.mcap"
    boxfish_under_umask("record", "--out", str(rec), "--duration", "0.5", "--listen", f"tcp/127.0.0.1:{free_port()}")

    from groundstation.infra import protocol
    from groundstation.offline.recording import RecordingFile
    from tests.support.synth import STAMP0, synth_imu, synth_state

    data = tmp_path / "data.mcap"  # some telemetry to export (the recording above has no publisher)
    with RecordingFile(data) as out:
        for i in range(20):
            out.write(STAMP0 + i * 20_000_000, protocol.state_key("p1"), protocol.encode(synth_state("p1", i)))
            out.write(STAMP0 + i * 20_000_000 + 1, protocol.imu_key("p1"), protocol.encode(synth_imu("p1", i)))
    folder = tmp_path / "csv"
    boxfish_under_umask("export", str(data), "--csv", str(folder))
    exported = sorted(folder.glob("*.csv"))
    attitude = tmp_path / "attitude.csv"
    boxfish_under_umask("estimate", "--from", str(folder / "p1_tel_imu.csv"), "--out", str(attitude))

    files = [sweep, run_csv, run_json, rec, *exported, attitude]
    assert len(exported) == 2
    modes = {p.name: oct(mode(p)) for p in files}
    print(modes)
    assert modes == {p.name: oct(FILE_MODE) for p in files}
    assert oct(mode(folder)) == oct(DIR_MODE)
    assert not list(tmp_path.glob(".*.tmp")), "the sweep left its temporary file"
