"""A low-polygon copy of a vertex-coloured GLB mesh, for browsers that render WebGL in software.

Why: in software WebGL (SwiftShader, llvmpipe: any machine without a GPU, a VM, a remote desktop) the
cost of a frame grows with the number of triangles drawn, not with their size on screen. Measured
with the dashboard in headless Chromium on the 2-core build machine (docs/design.md, "Rendering
budget"): the 18.7k-triangle carapace alone took ~150-250 ms of every frame, during which the page
handles no key press. The same fish at ~2k triangles is indistinguishable at the dashboard's camera
distances. web_assets/ keeps the full-resolution source (made by make_boxfish_mesh.py); this module
derives the light copy at load time, so there is one source of shape and colour.

Method: vertex clustering on a regular grid (each cell's vertices merge into their mean position and
mean colour; faces that collapse are dropped), with the cell size searched for a target face count.
It is crude next to quadric edge collapse but has no dependency and keeps a closed, smooth hull of
this size. The GLB reader/writer covers the subset make_boxfish_mesh.py writes (one mesh, float32
POSITION / NORMAL / COLOR_0, uint32 indices, one material).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
I64 = npt.NDArray[np.int64]
_JSON, _BIN = 0x4E4F534A, 0x004E4942


def read_glb(data: bytes) -> tuple[dict[str, object], F32, F32, I64]:
    """(material, positions, RGBA colours, faces) of a single-mesh GLB."""
    magic, version, _total = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2:
        raise ValueError("not a glTF 2.0 binary")
    jlen, _ = struct.unpack_from("<II", data, 12)
    doc = json.loads(data[20:20 + jlen])
    blen, _ = struct.unpack_from("<II", data, 20 + jlen)
    binary = data[28 + jlen:28 + jlen + blen]
    views, acc = doc["bufferViews"], doc["accessors"]

    def read(i: int, dtype: type[np.generic], width: int) -> npt.NDArray[np.generic]:
        v = views[acc[i]["bufferView"]]
        arr: npt.NDArray[np.generic] = np.frombuffer(binary, dtype=dtype, count=acc[i]["count"] * width,
                                              offset=v.get("byteOffset", 0))
        return arr.reshape(-1, width)

    prim = doc["meshes"][0]["primitives"][0]
    pos = read(prim["attributes"]["POSITION"], np.float32, 3).astype(np.float32)
    col = read(prim["attributes"]["COLOR_0"], np.float32, 4).astype(np.float32)
    faces = read(prim["indices"], np.uint32, 1).reshape(-1, 3).astype(np.int64)
    return dict(doc["materials"][prim.get("material", 0)]), pos, col, faces


def vertex_normals(v: F32, f: I64) -> F32:
    n = np.zeros_like(v, dtype=np.float64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # area-weighted
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return n.astype(np.float32)


def cluster(v: F32, col: F32, f: I64, cell: float) -> tuple[F32, F32, I64]:
    """Merge the vertices of each `cell`-sized grid cube; drop collapsed and duplicate faces."""
    ijk = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    n = len(counts)
    pos = np.zeros((n, 3))
    rgba = np.zeros((n, 4))
    np.add.at(pos, inverse, v)
    np.add.at(rgba, inverse, col)
    pos /= counts[:, None]
    rgba /= counts[:, None]
    nf = inverse[f]
    keep = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[keep]
    srt = np.sort(nf, axis=1)
    _, first = np.unique((srt[:, 0] * n + srt[:, 1]) * n + srt[:, 2], return_index=True)
    nf = nf[np.sort(first)]
    used = np.unique(nf)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return pos[used].astype(np.float32), rgba[used].astype(np.float32), remap[nf]


def decimate(v: F32, col: F32, f: I64, target_faces: int) -> tuple[F32, F32, I64]:
    """A clustering with about `target_faces` faces (within 5 %, else the closest one at or below):
    bisection on the cell size, starting from the size a surface of this area needs."""
    if len(f) <= target_faces:
        return v, col, f
    area = 0.5 * float(np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())
    guess = (2.0 * area / target_faces) ** 0.5
    lo, hi = guess / 4.0, guess * 4.0
    best = (v, col, f)
    for _ in range(16):
        mid = (lo * hi) ** 0.5
        out = cluster(v, col, f, mid)
        if len(out[2]) > target_faces:
            lo = mid
        else:
            hi = mid
            best = out
        if abs(len(out[2]) - target_faces) < 0.05 * target_faces:
            return out
    return best


def write_glb(material: Mapping[str, object], v: F32, col: F32, f: I64) -> bytes:
    """One vertex-coloured mesh as GLB (the subset make_boxfish_mesh.py writes), normals recomputed."""
    pos = np.ascontiguousarray(v, dtype=np.float32)
    return pack_glb(material, pos, vertex_normals(pos, f), col, f, "boxfish groundstation.ground.ui.lowpoly")


def pack_glb(material: Mapping[str, object], pos: npt.NDArray[np.generic], nrm: npt.NDArray[np.generic],
             rgba: npt.NDArray[np.generic], f: npt.NDArray[np.generic], generator: str) -> bytes:
    """The GLB container of one mesh: float32 POSITION / NORMAL / COLOR_0 (RGBA), uint32 indices, one
    material (web_assets/make_boxfish_mesh.py writes the shipped meshes with it too)."""
    blobs = [np.ascontiguousarray(a, dtype=np.float32).tobytes() for a in (pos, nrm, rgba)]
    blobs.append(np.ascontiguousarray(np.asarray(f).reshape(-1), dtype=np.uint32).tobytes())
    views, offset = [], 0
    for k, blob in enumerate(blobs):
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(blob),
                      "target": 34963 if k == 3 else 34962})
        offset += len(blob) + (-len(blob)) % 4
    binary = b"".join(b + b"\0" * ((-len(b)) % 4) for b in blobs)
    n_vert, n_idx = len(pos), len(blobs[3]) // 4
    doc = {
        "asset": {"version": "2.0", "generator": generator},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "COLOR_0": 2}, "indices": 3,
                                    "material": 0}]}],
        "materials": [material],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": views,
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": n_vert, "type": "VEC3",
             "min": np.asarray(pos, dtype=np.float32).min(axis=0).tolist(),
             "max": np.asarray(pos, dtype=np.float32).max(axis=0).tolist()},
            {"bufferView": 1, "componentType": 5126, "count": n_vert, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": n_vert, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5125, "count": n_idx, "type": "SCALAR"},
        ],
    }
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * ((-len(js)) % 4)
    body = struct.pack("<II", len(js), _JSON) + js + struct.pack("<II", len(binary), _BIN) + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def opaque_glb(data: bytes) -> bytes:
    """`data` with an opaque material (translucent surfaces are sorted and blended in a pass of their
    own, which software WebGL pays for; the pectoral fins read as well opaque)."""
    material, v, col, f = read_glb(data)
    if material.get("alphaMode", "OPAQUE") == "OPAQUE":
        return data
    material = dict(material, alphaMode="OPAQUE")
    pbr_in = material.get("pbrMetallicRoughness", {})
    if not isinstance(pbr_in, dict):
        raise ValueError("glTF material: pbrMetallicRoughness is not an object")
    pbr = dict(pbr_in)
    factor = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
    if not isinstance(factor, list):
        raise ValueError("glTF material: baseColorFactor is not an array")
    pbr["baseColorFactor"] = [*factor[:3], 1.0]
    material["pbrMetallicRoughness"] = pbr
    return write_glb(material, v, col, f)


def lowpoly_glb(data: bytes, target_faces: int) -> bytes:
    """`data` (a single-mesh GLB) with about `target_faces` triangles; unchanged if already below."""
    material, v, col, f = read_glb(data)
    if len(f) <= target_faces:
        return data
    return write_glb(material, *decimate(v, col, f, target_faces))
