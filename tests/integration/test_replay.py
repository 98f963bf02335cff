"""Replay and export: `boxfish replay` puts a recording back on the bus as a vehicle (source "replay"),
driven from the bus (play/pause/seek/speed); record -> replay -> export reproduces every sample.

Processes talk over real zenoh on loopback: a synthetic vehicle or `boxfish sim`, `boxfish record`,
`boxfish replay`, and this test's own session.
"""

from __future__ import annotations

import csv
import subprocess
import time
from pathlib import Path

import msgspec
import pytest

from groundstation.infra import protocol as P
from groundstation.infra.bus import BusConfig, open_session, wait_for
from groundstation.infra.protocol import ReplayCommand, ReplayStatus, replay_cmd_key, replay_status_key
from groundstation.offline.recording import Recorder, RecordingFile, Replayer, read_messages, recording_span
from tests.support.bus import StateLog, client, start_sim
from tests.support.child import Child, child_env
from tests.support.ports import PYTHON, ROOT, free_port
from tests.support.synth import (
    IMU_PER_TICK,
    STAMP0,
    record_cli,
    start_publisher,
    synth_imu,
    synth_state,
    wait_exit,
)


def replay_cli(path: Path, *extra: str) -> Child:
    return Child([PYTHON, "-m", "groundstation.cli", "replay", str(path), *extra], f"replay:{path.name}")


def export_cli(path: Path, out: Path) -> None:
    subprocess.run([PYTHON, "-m", "groundstation.cli", "export", str(path), "--csv", str(out)], check=True,
                   env=child_env(), cwd=str(ROOT), timeout=120, capture_output=True)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_record_replay_export_reproduces_every_sample_exactly(tmp_path: Path) -> None:
    ticks = 500
    p1, p2 = free_port(), free_port()
    first = tmp_path / "first.mcap"
    again = tmp_path / "again.mcap"
    with start_publisher(p1, ticks) as _pub, record_cli(p1, first, "--max-messages", str(2 * ticks)) as rec:
        assert wait_exit(rec, 120.0) == 0, rec.output()
    # replay it (renamed) to a recorder in this process
    with open_session(BusConfig(listen=(f"tcp/127.0.0.1:{p2}",))) as bus:
        rec2 = Recorder(bus, again, "boxfish/r1/tel/**")
        with replay_cli(first, "--speed", "0", "--exit-at-end", "--vehicle-id", "r1", "--connect",
                        f"tcp/127.0.0.1:{p2}", "--wait-subscribers", "60") as rep:
            assert wait_exit(rep, 120.0) == 0, rep.output()
            assert f"replay sent {2 * ticks} messages (0 skipped)" in rep.output()
        want = {"boxfish/r1/tel/state": ticks, "boxfish/r1/tel/imu": ticks}
        done = lambda: all(rec2.stats.by_topic.get(k) == n for k, n in want.items())  # noqa: E731
        assert wait_for(done, 30.0), rec2.stats
        rec2.close()
    export_cli(first, tmp_path / "csv1")
    export_cli(again, tmp_path / "csv2")

    # the first recording holds exactly what the vehicle sent ...
    s1 = read_csv(tmp_path / "csv1" / "synth1_tel_state.csv")
    i1 = read_csv(tmp_path / "csv1" / "synth1_tel_imu.csv")
    assert len(s1) == ticks and len(i1) == ticks * IMU_PER_TICK
    for i, row in enumerate(s1):
        s = synth_state("synth1", i)
        for name in s.__struct_fields__:
            value = getattr(s, name)
            text = "" if value is None else repr(value) if isinstance(value, float) else str(value)
            assert row[name] == text
    for n, row in enumerate(i1):
        i, k = divmod(n, IMU_PER_TICK)
        m = synth_imu("synth1", i)
        got = [float(row[f"{s}_{a}"]) for s in ("gyro", "accel") for a in "xyz"]
        assert got == [*m.gyro[k], *m.accel[k]] and int(row["seq"]) == i
    # ... and the replayed one the same samples, under the new id and marked as a replay
    s2 = read_csv(tmp_path / "csv2" / "r1_tel_state.csv")
    i2 = read_csv(tmp_path / "csv2" / "r1_tel_imu.csv")
    assert len(s2) == len(s1) and len(i2) == len(i1)
    for a, b in zip(s1, s2, strict=True):
        assert b["source"] == "replay" and b["vid"] == "r1" and a["source"] == "sim"
        same = set(a) - {"log_time_ns", "source", "vid"}
        assert {k: a[k] for k in same} == {k: b[k] for k in same}
    for a, b in zip(i1, i2, strict=True):
        same = set(a) - {"log_time_ns", "publish_time_ns", "vid"}
        assert {k: a[k] for k in same} == {k: b[k] for k in same} and b["vid"] == "r1"


@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three seconds of a real `boxfish sim` (state + imu) recorded by `boxfish record`."""
    out = tmp_path_factory.mktemp("simrec") / "sim.mcap"
    port = free_port()
    with start_sim(port, vid="fish7") as _sim, record_cli(port, out, "--duration", "3") as rec:
        assert wait_exit(rec, 120.0) == 0, rec.output()
    return out


class StatusLog:
    def __init__(self, bus, vid: str) -> None:
        self.items: list[ReplayStatus] = []
        self.sub = bus.subscribe_raw(replay_status_key(vid), self._on)

    def _on(self, key: str, payload: bytes) -> None:
        self.items.append(msgspec.msgpack.decode(payload, type=ReplayStatus))

    def wait(self, pred, timeout: float = 20.0) -> ReplayStatus:
        start = len(self.items)
        found: list[ReplayStatus] = []

        def check() -> bool:
            found.extend(s for s in self.items[start:] if pred(s))
            return bool(found)

        assert wait_for(check, timeout), self.items[-3:]
        return found[0]


def test_replay_is_a_vehicle_driven_from_the_bus(sim_recording: Path) -> None:
    t_first, t_last, counts = recording_span(sim_recording)
    assert counts["boxfish/fish7/tel/state"] > 100  # ~50 Hz for 3 s
    states = [m.message() for m in read_messages(sim_recording) if m.topic.endswith("/tel/state")]
    port = free_port()
    listen = f"tcp/127.0.0.1:{port}"
    with replay_cli(sim_recording, "--paused", "--vehicle-id", "rp1", "--listen", listen) as rep:
        rep.wait_line("replaying")
        with client(port) as bus:
            log = StateLog(bus, "rp1")
            status = StatusLog(bus, "rp1")
            cmd = bus.publisher(replay_cmd_key("rp1"))

            def send(**kw) -> None:
                cmd.put_raw(msgspec.msgpack.encode(ReplayCommand(**kw)))

            st = status.wait(lambda s: True)
            assert not st.playing and st.position_s == 0.0
            assert abs(st.duration_s - (t_last - t_first) / 1e9) < 1e-6
            assert wait_for(lambda: bus.alive("boxfish/rp1/alive") == ["boxfish/rp1/alive"], 10.0)
            time.sleep(0.5)
            assert log.snapshot() == []  # paused: nothing is sent

            send(action="play")
            assert log.wait(lambda s: True, 20.0) is not None
            status.wait(lambda s: s.playing)
            send(action="pause")
            status.wait(lambda s: not s.playing)
            time.sleep(0.3)
            n = len(log.snapshot())
            time.sleep(0.5)
            assert len(log.snapshot()) == n  # paused again
            got = [s for _, s in log.snapshot()]
            assert all(s.source == "replay" and s.vid == "rp1" for s in got)
            assert [msgspec.structs.replace(s, source="sim", vid="fish7") for s in got] == states[:len(got)]

            cmd.put_raw(b"\x00garbage")  # invalid commands are dropped ...
            send(action="explode")
            send(action="seek", position_s=2.0)  # ... and the replay still obeys the next one
            seek_state = next(m.message() for m in read_messages(sim_recording, t_first + 2_000_000_000)
                              if m.topic.endswith("/tel/state"))
            status.wait(lambda s: abs(s.position_s - 2.0) < 1e-6)
            send(action="play")
            hit = log.wait(lambda s: True, 20.0)
            assert hit is not None and hit[1].seq == seek_state.seq and hit[1].t == seek_state.t

            send(action="speed", speed=0.0)  # as fast as possible to the end, then pause there
            end = status.wait(lambda s: s.finished, 30.0)
            assert not end.playing and end.position_s == pytest.approx(end.duration_s)
            # "finished" says the replayer has sent the last sample; at full speed on a loaded machine the
            # subscriber may still be taking the last ones in (BLOCK congestion control: none is dropped)
            assert wait_for(lambda: getattr(log.latest(), "seq", None) == states[-1].seq, 5.0), log.latest()
            assert rep.proc.poll() is None  # without --exit-at-end it keeps serving
            send(action="play")  # play after the end starts over
            assert log.wait(lambda s: s.seq == states[0].seq, 20.0) is not None


def test_replay_keeps_the_recorded_timing_scaled_by_speed(sim_recording: Path) -> None:
    """Lower bounds only (a loaded machine may be slower, never faster): at --speed 2 from --start 1 s,
    the replayed states span at least half of the recorded span after 1 s."""
    t_first, t_last, _ = recording_span(sim_recording)
    after = [m for m in read_messages(sim_recording, start_ns=t_first + 1_000_000_000)
             if m.topic.endswith("/tel/state")]
    recorded_span = (after[-1].log_time - after[0].log_time) / 1e9
    port = free_port()
    with open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",))) as bus:
        log = StateLog(bus, "fish7")
        with replay_cli(sim_recording, "--speed", "2", "--start", "1", "--exit-at-end", "--connect",
                        f"tcp/127.0.0.1:{port}", "--wait-subscribers", "60") as rep:
            assert wait_exit(rep, 60.0) == 0, rep.output()
        assert wait_for(lambda: len(log.snapshot()) == len(after), 10.0), (len(log.snapshot()), len(after))
        got = log.snapshot()
    assert [s.seq for _, s in got] == [m.message().seq for m in after]
    assert got[-1][0] - got[0][0] >= 0.9 * recorded_span / 2.0


def test_loop_starts_over_from_the_first_sample_at_full_rate(sim_recording: Path) -> None:
    """--loop: after the end the whole recording plays again, from its first State, at speed."""
    states = [m.message() for m in read_messages(sim_recording) if m.topic.endswith("/tel/state")]
    port = free_port()
    with open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",))) as bus:
        log = StateLog(bus, "fish7")
        with replay_cli(sim_recording, "--speed", "0", "--loop", "--connect", f"tcp/127.0.0.1:{port}",
                        "--wait-subscribers", "60"):
            # three passes of the whole file: every State three times, in recorded order each time
            assert wait_for(lambda: len(log.snapshot()) >= 3 * len(states), 60.0), len(log.snapshot())
    seqs = [s.seq for _, s in log.snapshot()]
    first = [s.seq for s in states]
    assert seqs[: 2 * len(first)] == first + first


def test_invalid_commands_are_counted_and_dropped_never_acted_on(tmp_path: Path) -> None:
    """In process, two sessions: the replayer's typed command subscription drops what does not decode or
    validate (counted by the bus and by the replayer) and obeys the next valid command."""
    path = tmp_path / "small.mcap"
    with RecordingFile(path) as out:
        for i in range(100):
            out.write(STAMP0 + i * 20_000_000, P.state_key("ip1"), P.encode(synth_state("ip1", i)))
    port = free_port()
    with open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",))) as a, \
            open_session(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",))) as b:
        statuses: list[ReplayStatus] = []
        a.subscribe(replay_status_key("ip1"), ReplayStatus, lambda st, _k: statuses.append(st))
        with Replayer(b, path, paused=True, exit_at_end=False) as rep:
            cmd = a.session.declare_publisher(replay_cmd_key("ip1"))
            assert wait_for(lambda: cmd.matching_status.matching and statuses, 20.0)
            cmd.put(b"\x00garbage")
            cmd.put(msgspec.msgpack.encode(ReplayCommand(action="explode")))
            cmd.put(msgspec.msgpack.encode(ReplayCommand(action="seek", position_s=1e12)))  # out of range
            cmd.put(P.encode(ReplayCommand(action="seek", position_s=1.0)))
            assert wait_for(lambda: abs(statuses[-1].position_s - 1.0) < 1e-9, 20.0), statuses[-1]
            assert rep.rejected == 3 and b.counts().get("rejected:ReplayCommand") == 3
            assert not statuses[-1].playing and rep.sent == 0  # none of them started the replay
