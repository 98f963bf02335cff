"""The generated boxfish mesh: valid GLB, closed outward hull of the simulator's size, reproducible,
and the fin kinematics the scene applies (Eq. 8 angles about the tilted hinge)."""

from __future__ import annotations

import importlib.util
import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from groundstation.ground.ui import assets
from groundstation.ground.ui.scene import axis_quat, fin_quats, quat_mul
from sim.frames import rotation_from_wxyz
from sim.params import neutral

ROOT = Path(__file__).resolve().parents[2]


def _load_script():
    spec = importlib.util.spec_from_file_location("make_boxfish_mesh", ROOT / "web_assets" / "make_boxfish_mesh.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def gen():
    return _load_script()


def parse_glb(data: bytes) -> tuple[dict, bytes]:
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and total == len(data)
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    assert jtype == b"JSON"
    doc = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
    assert btype == b"BIN\0"
    return doc, data[28 + jlen:28 + jlen + blen]


def glb_arrays(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    doc, binary = parse_glb(data)
    views, acc = doc["bufferViews"], doc["accessors"]

    def read(i: int, dtype: type, width: int) -> np.ndarray:
        v = views[acc[i]["bufferView"]]
        arr = np.frombuffer(binary, dtype=dtype, count=acc[i]["count"] * width, offset=v["byteOffset"])
        return arr.reshape(-1, width) if width > 1 else arr

    prim = doc["meshes"][0]["primitives"][0]
    pos = read(prim["attributes"]["POSITION"], np.float32, 3)
    col = read(prim["attributes"]["COLOR_0"], np.float32, 4)
    idx = read(prim["indices"], np.uint32, 1).reshape(-1, 3)
    return pos, col, idx


def test_checked_in_assets_are_what_the_script_generates(gen):
    """Reproducible: regenerating in memory gives the committed bytes (the script is the source)."""
    assert (ROOT / "web_assets" / "boxfish_body.glb").read_bytes() == gen.glb_bytes(*gen.body_part(), roughness=0.45)
    fin = gen.glb_bytes(*gen.fin_part(port=False), alpha=0.85, double_sided=True)
    assert (ROOT / "web_assets" / "boxfish_fin.glb").read_bytes() == fin
    palette = json.loads((ROOT / "web_assets" / "colours.json").read_text())
    assert palette == json.loads(json.dumps(gen.PALETTE))


def test_body_glb_is_valid_and_sized_like_the_simulated_hull(gen):
    pos, col, idx = glb_arrays(assets.boxfish().body_glb)
    p = neutral()
    ext = pos.max(axis=0) - pos.min(axis=0)
    assert ext[0] == pytest.approx(p.length, rel=0.05)
    assert ext[1] == pytest.approx(p.width, rel=0.08)
    assert ext[2] == pytest.approx(p.height, rel=0.15)
    assert idx.max() < len(pos) and len(col) == len(pos)
    assert np.all((col >= 0) & (col <= 1))
    # Spots: the carapace is not one flat colour (white/golden spots over the dark/blue base).
    assert len(np.unique(np.round(col[:, :3], 2), axis=0)) > 50


def test_hull_is_closed_and_faces_point_outwards(gen):
    v, f, _ = gen.carapace()
    vol = gen.signed_volume(v, f)
    box = gen.LENGTH * gen.WIDTH * gen.HEIGHT
    # Boxy: a good part of the bounding box (the real carapace fill is ~0.7 of it).
    assert 0.4 * box < vol < 0.9 * box
    # Closed: every edge is shared by exactly two faces.
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)


def test_fin_parts_have_the_fin_geometry(gen):
    fin, _, _ = gen.fin_part(port=False)
    port, _, _ = gen.fin_part(port=True)
    assert fin[:, 1].max() == pytest.approx(neutral().fins.area / 0.030, rel=0.02)  # span 0.045 m along +y
    assert port[:, 1].min() == pytest.approx(-fin[:, 1].max())
    assert np.ptp(fin[:, 0]) == pytest.approx(0.030, rel=0.05)  # chord along the hinge axis
    manifest = json.loads((ROOT / "web_assets" / "boxfish.json").read_text())
    root = manifest["fins"]["starboard"]["root"]
    assert root[1] == pytest.approx(neutral().width / 2, abs=0.003)  # on the body side


def _tip_world(q) -> np.ndarray:
    return rotation_from_wxyz(np.asarray(q)).apply([0.0, 1.0, 0.0])


def test_fin_quaternions_follow_eq8_angles():
    # At rest and aoa = pi/2 both fins are level (identity hinge frames).
    port, stbd = fin_quats(math.pi / 2, 0.0, 0.0)
    assert np.allclose(port, (1, 0, 0, 0)) and np.allclose(stbd, (1, 0, 0, 0))
    # Equal angles: a symmetric stroke, both tips move the same way vertically (body z).
    beta = 0.5
    port, stbd = fin_quats(math.pi / 2, beta, beta)
    tip_s = _tip_world(stbd)
    tip_p = rotation_from_wxyz(np.asarray(port)).apply([0.0, -1.0, 0.0])
    assert tip_s[2] == pytest.approx(math.sin(beta)) and tip_p[2] == pytest.approx(math.sin(beta))
    # The angle of attack tilts the hinge about body y: at aoa = pi/3 the hinge is 30 deg off body x.
    port, stbd = fin_quats(math.pi / 3, 0.0, 0.0)
    hinge = rotation_from_wxyz(np.asarray(stbd)).apply([1.0, 0.0, 0.0])
    assert math.degrees(math.acos(hinge[0])) == pytest.approx(30.0)


def test_quat_mul_matches_scipy():
    a, b = axis_quat(0, 0.3), axis_quat(2, -1.1)
    got = rotation_from_wxyz(np.asarray(quat_mul(a, b))).as_matrix()
    want = (rotation_from_wxyz(np.asarray(a)) * rotation_from_wxyz(np.asarray(b))).as_matrix()
    assert np.allclose(got, want)
