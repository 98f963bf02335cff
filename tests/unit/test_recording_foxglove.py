"""Foxglove-native recordings without a bus: States written with `RecordingFile`, read back with the plain
`mcap` reader (tests/support/foxglove_check.py), the derived channels checked against Foxglove's
documented fields and the simulator's frame conventions (sim/frames.py), and the bus channels, the export
and the replay selection checked unchanged.
"""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path

import msgspec
import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation.infra import protocol as P
from groundstation.infra.bus import Reply
from groundstation.offline.recording import RecordingFile, export_csv, is_derived, read_messages, recording_span
from groundstation.offline.recording import foxglove as fx
from groundstation.offline.recording.replay import _replayable
from groundstation.offline.recording.writer import vehicle_tank
from tests.support.foxglove_check import RecordingReport, read_recording
from tests.support.ports import ROOT

T0 = 1_700_000_000_123_456_789
N = 40
SIM_TANK = (3.0, 1.5, 0.8)


def _sim_state(i: int) -> P.State:
    """A simulated vehicle: estimate, truth and position."""
    return P.State(vid="u1", source="sim", seq=i, t=i * 0.02, stamp_ns=T0 + i * 20_000_000, mode="roll_hold",
                   roll=0.3 * math.sin(i / 5), pitch=-0.1 + i / 400, yaw=-3.0 + i * 0.15, roll_ref=0.2, yaw_ref=0.5,
                   true_roll=0.3 * math.sin(i / 5) + 0.01, true_pitch=-0.1, true_yaw=-3.0 + i * 0.15 - 0.02,
                   x=0.2 + i * 0.01, y=0.4, z=0.25)


def _robot_state(i: int) -> P.State:
    """A real vehicle: no truth, no position."""
    return P.State(vid="r1", source="mavlink", seq=i, t=i * 0.02, stamp_ns=T0 + i * 20_000_000 + 7, mode="idle",
                   roll=0.05, pitch=0.02, yaw=1.0)


def _samples() -> list[tuple[int, str, bytes]]:
    out = []
    for i in range(N):
        t = T0 + i * 20_000_000 + 3_000_000  # received 3 ms after the stamp
        out.append((t, P.state_key("u1"), P.encode(_sim_state(i))))
        out.append((t + 1, P.state_key("r1"), P.encode(_robot_state(i))))
        out.append((t + 2, P.imu_key("u1"), P.encode(P.Imu(vid="u1", seq=i, t0=i * 0.02, dt=0.005,
                                                            gyro=[(0.1, 0.2, 0.3)] * 4, accel=[(0.0, 0.0, 9.8)] * 4))))
    out.append((T0 + N * 20_000_000, P.setpoint_key("u1"), P.encode(P.Setpoint(mode="roll_hold", roll_ref=0.2))))
    return out


def _write(path: Path, *, foxglove: bool = True) -> Path:
    with RecordingFile(path, foxglove=foxglove, tank_of=lambda vid: SIM_TANK if vid == "u1" else None) as out:
        for t, topic, payload in _samples():
            out.write(t, topic, payload)
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("fox") / "fox.mcap")


@pytest.fixture(scope="module")
def report(recording: Path) -> RecordingReport:
    return read_recording(recording)


def _zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): body -> world, written out here (not sim.frames)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _matrix(q: dict[str, float]) -> np.ndarray:
    """Rotation matrix of a Foxglove quaternion {x, y, z, w}."""
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _xyz(v: dict[str, float]) -> tuple[float, float, float]:
    return (v["x"], v["y"], v["z"])


# -- read by an independent reader ------------------------------------------------------------------------
def test_every_message_parses_and_the_foxglove_ones_have_the_documented_fields(
        report: RecordingReport, recording: Path) -> None:
    rep = report
    assert rep.errors == []
    assert all(c.message_encoding == "json" and c.schema_encoding == "jsonschema" for c in rep.channels.values())
    derived = {t: (c.schema_name, len(c.messages)) for t, c in rep.channels.items() if is_derived(t)}
    assert derived == {
        "/foxglove/tf/tank": ("foxglove.FrameTransform", 1),
        "/foxglove/boxfish/u1/tf/body": ("foxglove.FrameTransform", N),
        "/foxglove/boxfish/u1/tf/body_truth": ("foxglove.FrameTransform", N),
        "/foxglove/boxfish/u1/pose": ("foxglove.PoseInFrame", N),
        "/foxglove/boxfish/u1/pose_truth": ("foxglove.PoseInFrame", N),
        "/foxglove/boxfish/u1/tank": ("foxglove.SceneUpdate", 1),
        "/foxglove/boxfish/u1/model": ("foxglove.SceneUpdate", 1),
        "/foxglove/boxfish/r1/tf/body": ("foxglove.FrameTransform", N),  # a real vehicle: no truth channels
        "/foxglove/boxfish/r1/pose": ("foxglove.PoseInFrame", N),
        "/foxglove/boxfish/r1/tank": ("foxglove.SceneUpdate", 1),
        "/foxglove/boxfish/r1/model": ("foxglove.SceneUpdate", 1),
    }
    assert rep.count("boxfish.State") == 2 * N
    with open(recording, "rb") as f:  # a Foxglove schema is titled with its name, as Foxglove's own are
        schemas = {s.name: json.loads(s.data) for s in make_reader(f).get_summary().schemas.values()}
    assert {n for n in schemas if n.startswith("foxglove.")} == {
        "foxglove.FrameTransform", "foxglove.PoseInFrame", "foxglove.SceneUpdate"}
    assert all(schemas[n]["title"] == n for n in schemas if n.startswith("foxglove."))


def test_frames_follow_the_simulator_conventions(report: RecordingReport) -> None:
    rep = report
    (tank,) = rep.channels["/foxglove/tf/tank"].messages
    assert (tank["parent_frame_id"], tank["child_frame_id"]) == ("world", "tank")
    down = _matrix(tank["rotation"]) @ np.array([0.0, 0.0, 1.0])  # the tank's z is depth: world -z
    across = _matrix(tank["rotation"]) @ np.array([0.0, 1.0, 0.0])
    assert np.allclose(down, [0, 0, -1]) and np.allclose(across, [0, -1, 0]) and _xyz(tank["translation"]) == (0, 0, 0)
    for kind, frame in (("", "body"), ("_truth", "body_truth")):
        tfs = rep.channels[f"/foxglove/boxfish/u1/tf/body{kind}"].messages
        poses = rep.channels[f"/foxglove/boxfish/u1/pose{kind}"].messages
        for i, (tf, pose) in enumerate(zip(tfs, poses, strict=True)):
            s = _sim_state(i)
            rpy = (s.roll, s.pitch, s.yaw) if not kind else (s.true_roll, s.true_pitch, s.true_yaw)
            assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("tank", f"boxfish/u1/{frame}")
            assert np.allclose(_matrix(tf["rotation"]), _zyx(*rpy), atol=1e-12)  # body -> tank, Z-Y-X, x y z w
            assert _xyz(tf["translation"]) == (s.x, s.y, s.z)  # the simulator's position, world frame
            assert tf["timestamp"] == {"sec": s.stamp_ns // 10**9, "nsec": s.stamp_ns % 10**9}
            assert pose == {"timestamp": tf["timestamp"], "frame_id": "tank",
                            "pose": {"position": tf["translation"], "orientation": tf["rotation"]}}
    nose = _matrix(rep.channels["/foxglove/boxfish/r1/tf/body"].messages[0]["rotation"]) @ np.array([1.0, 0, 0])
    assert np.allclose(nose, _zyx(0.05, 0.02, 1.0) @ np.array([1.0, 0, 0]))
    for tf in rep.channels["/foxglove/boxfish/r1/tf/body"].messages:  # no position: the default tank's centre
        assert _xyz(tf["translation"]) == (1.0, 0.5, 0.5)


def test_the_scenes_draw_the_vehicle_tank_and_the_fish(report: RecordingReport) -> None:
    rep = report
    for vid, size in (("u1", SIM_TANK), ("r1", (2.0, 1.0, 1.0))):
        ((tank,),) = [m["entities"] for m in rep.channels[f"/foxglove/boxfish/{vid}/tank"].messages]
        assert tank["frame_id"] == "tank" and not tank["frame_locked"]
        (cube,) = tank["cubes"]
        assert _xyz(cube["size"]) == size and _xyz(cube["pose"]["position"]) == tuple(v / 2 for v in size)
        (edges,) = tank["lines"]
        assert edges["type"] == 2 and len(edges["points"]) == 24  # LINE_LIST: 12 edges
        assert {_xyz(p) for p in edges["points"]} == {(x, y, z) for x in (0, size[0]) for y in (0, size[1])
                                                      for z in (0, size[2])}
    (model,) = rep.channels["/foxglove/boxfish/u1/model"].messages
    fish, ghost = model["entities"]
    assert (fish["frame_id"], fish["frame_locked"]) == ("boxfish/u1/body", True)
    assert (ghost["frame_id"], ghost["frame_locked"]) == ("boxfish/u1/body_truth", True)
    assert _xyz(ghost["cubes"][0]["size"]) == (0.12, 0.06, 0.055)  # the hull (sim/params.py)
    assert len(fish["models"]) == 4  # hull, caudal fin, two pectoral fins
    hull = fish["models"][0]
    assert hull["media_type"] == "model/gltf-binary" and base64.b64decode(hull["data"])[:4] == b"glTF"
    assert base64.b64decode(hull["data"]) == (ROOT / "web_assets" / "boxfish_body.glb").read_bytes()
    # Foxglove turns glTF y-up into z-up (+90 deg about x): the pose undoes it, the mesh stays in the body frame
    plus_90_x = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    assert np.allclose(_matrix(hull["pose"]["orientation"]) @ plus_90_x, np.eye(3), atol=1e-12)
    for fin in fish["models"][2:]:  # at rest: the hinge frame tilted about body y by aoa - pi/2 (pi/3 nominal)
        assert np.allclose(_matrix(fin["pose"]["orientation"]) @ plus_90_x, _zyx(0.0, math.pi / 3 - math.pi / 2, 0.0))
    assert {_xyz(f["pose"]["position"])[1] for f in fish["models"][2:]} == {-0.027999999999999997, 0.027999999999999997}
    (r1_model,) = rep.channels["/foxglove/boxfish/r1/model"].messages
    assert [e["id"] for e in r1_model["entities"]] == ["r1/fish"]  # no truth: no ghost


# -- the bus channels, export and replay ignore the derived channels -----------------------------------------
def test_bus_traffic_export_and_replay_selection_are_unchanged(recording: Path, tmp_path: Path) -> None:
    plain = _write(tmp_path / "plain.mcap", foxglove=False)
    fields = lambda m: (m.topic, m.encoding, m.log_time, m.publish_time, m.sequence, m.data)  # noqa: E731
    got = [fields(m) for m in read_messages(recording)]
    assert got == [fields(m) for m in read_messages(plain)]
    assert [(m.log_time, m.topic, m.payload()) for m in read_messages(recording)] == _samples()
    assert recording_span(recording) == recording_span(plain)
    assert not any(is_derived(m.topic) for m in read_messages(plain, derived=True))
    with_derived = list(read_messages(recording, derived=True))
    assert len(with_derived) == len(got) + 4 * N + 2 * N + 5
    assert all(m.message() is None and m.cls is None for m in with_derived if is_derived(m.topic))
    a, b = export_csv(recording, tmp_path / "a"), export_csv(plain, tmp_path / "b")
    assert list(a) == list(b) and all(a[t].read_bytes() == b[t].read_bytes() for t in a)
    assert not any(_replayable(m.topic) for m in with_derived if is_derived(m.topic))
    assert _replayable(P.state_key("u1"))


def test_a_failing_derivation_costs_only_the_derived_messages(tmp_path: Path, monkeypatch) -> None:
    def broken(self, state, t_ns):  # noqa: ANN001
        raise RuntimeError("boom")

    monkeypatch.setattr(fx.FoxgloveDeriver, "derive", broken)
    path = tmp_path / "broken.mcap"
    with RecordingFile(path) as out:
        for t, topic, payload in _samples():
            out.write(t, topic, payload)
    assert (out.derived, out.derive_errors, out.derived_channels) == (0, 2 * N, 0)
    assert [(m.log_time, m.topic, m.payload()) for m in read_messages(path, derived=True)] == _samples()


# -- the tank size from the vehicle ---------------------------------------------------------------------------
class _FakeBus:
    def __init__(self, replies: list[Reply] | Exception) -> None:
        self.replies = replies
        self.asked: list[str] = []

    def get(self, selector: str, timeout: float) -> list[Reply]:
        self.asked.append(selector)
        if isinstance(self.replies, Exception):
            raise self.replies
        return self.replies


def test_the_tank_comes_from_the_vehicle_info_else_the_default() -> None:
    info = P.encode(P.VehicleInfo(vid="u1", source="sim", tank=(4.0, 2.0, 1.5)))
    bus = _FakeBus([Reply(key="boxfish/u1/info", error="busy"), Reply(key="boxfish/u1/info", payload=info)])
    assert vehicle_tank(bus, "u1") == (4.0, 2.0, 1.5) and bus.asked == [P.info_key("u1")]
    assert vehicle_tank(_FakeBus([Reply(key="k", payload=P.encode(P.VehicleInfo(vid="u1", source="sim")))]),
                        "u1") is None  # no tank in the info
    assert vehicle_tank(_FakeBus([Reply(key="k", payload=b"\xc1junk")]), "u1") is None
    assert vehicle_tank(_FakeBus(RuntimeError("session closed")), "u1") is None
    assert vehicle_tank(_FakeBus([]), "u1") is None


# -- the layout in docs/ ---------------------------------------------------------------------------------------
def test_the_foxglove_layout_shows_channels_a_recording_has(tmp_path: Path) -> None:
    """docs/foxglove-layout.json names the default vehicle's topics: each must be one a recording of it
    holds, and each plotted field one its messages have."""
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    path = tmp_path / "boxfish1.mcap"
    with RecordingFile(path) as out:
        state = msgspec.structs.replace(_sim_state(0), vid=P.DEFAULT_VID)
        out.write(T0, P.state_key(P.DEFAULT_VID), P.encode(state))
        out.write(T0 + 1, P.setpoint_key(P.DEFAULT_VID), P.encode(P.Setpoint(mode="roll_hold")))
    rep = read_recording(path)
    three_d = layout["configById"]["3D!boxfish"]
    assert three_d["followTf"] == "world" and set(three_d["topics"]) <= set(rep.channels)
    panels = {k: v for k, v in layout["configById"].items() if k.startswith("Plot!")}
    assert panels
    for panel in panels.values():
        for series in panel["paths"]:
            topic, _, rest = series["value"].partition(".")
            field = rest.split(".")[0]
            assert topic in rep.channels and field in rep.channels[topic].messages[0], series["value"]
    ids = json.dumps(layout["layout"])
    assert all(k in ids for k in layout["configById"])


def test_an_unfinished_recording_still_reads_its_bus_traffic(recording: Path, tmp_path: Path) -> None:
    """A recorder killed before its summary: the bus messages come back alone, the derived ones on request."""
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(recording.read_bytes()[:-64])
    assert [(m.log_time, m.topic, m.payload()) for m in read_messages(cut, partial=True)] == _samples()
    assert recording_span(cut)[2] == recording_span(recording)[2]
    derived = [m for m in read_messages(cut, partial=True, derived=True) if is_derived(m.topic)]
    assert len(derived) == 6 * N + 5
