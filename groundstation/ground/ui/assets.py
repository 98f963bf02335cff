"""Load the generated boxfish mesh and the palette from web_assets/ (made by make_boxfish_mesh.py).

Why a module: the scene, the plots and the banners all take their colours from one palette file,
and the meshes are read once per process (viser sends them to each browser as bytes). The scene draws
`boxfish_light()`, a ~2k-triangle copy of the carapace and ghost hull (groundstation/ground/ui/lowpoly.py):
software WebGL pays per triangle, and the full 19k-triangle mesh cost most of every frame.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

ASSET_DIR = Path(__file__).resolve().parents[3] / "web_assets"


@dataclass(frozen=True)
class FinAsset:
    glb: bytes
    root: tuple[float, float, float]  # body frame, m


@dataclass(frozen=True)
class BoxfishAssets:
    body_glb: bytes
    caudal_glb: bytes
    fin_starboard: FinAsset
    fin_port: FinAsset
    ghost_vertices: npt.NDArray[np.float32]
    ghost_faces: npt.NDArray[np.uint32]
    length: float


@lru_cache(maxsize=1)
def palette() -> dict[str, Any]:
    return json.loads((ASSET_DIR / "colours.json").read_text())


def rgb(*path: str) -> tuple[int, int, int]:
    node: Any = palette()
    for key in path:
        node = node[key]
    return (int(node[0]), int(node[1]), int(node[2]))


def css(*path: str) -> str:
    node: Any = palette()
    for key in path:
        node = node[key]
    return str(node)


@lru_cache(maxsize=1)
def boxfish() -> BoxfishAssets:
    manifest = json.loads((ASSET_DIR / "boxfish.json").read_text())
    fins = manifest["fins"]
    ghost = np.load(ASSET_DIR / manifest["ghost"])
    return BoxfishAssets(
        body_glb=(ASSET_DIR / manifest["body"]).read_bytes(),
        caudal_glb=(ASSET_DIR / manifest["caudal"]).read_bytes(),
        fin_starboard=FinAsset((ASSET_DIR / fins["starboard"]["file"]).read_bytes(),
                               tuple(fins["starboard"]["root"])),
        fin_port=FinAsset((ASSET_DIR / fins["port"]["file"]).read_bytes(), tuple(fins["port"]["root"])),
        ghost_vertices=np.asarray(ghost["vertices"], dtype=np.float32),
        ghost_faces=np.asarray(ghost["faces"], dtype=np.uint32),
        length=float(manifest["dimensions"]["length"]),
    )


BODY_FACES = 1800  # triangles of the drawn carapace (the source has 18.7k): see lowpoly.py
GHOST_FACES = 1200  # triangles of the translucent hulls (truth ghost, other vehicles)


@lru_cache(maxsize=1)
def boxfish_light() -> BoxfishAssets:
    """The boxfish with a low-polygon carapace and ghost hull and opaque pectoral fins (fins and caudal
    fin are small already)."""
    from dataclasses import replace

    from groundstation.ground.ui import lowpoly

    a = boxfish()
    col = np.ones((len(a.ghost_vertices), 4), dtype=np.float32)
    gv, _, gf = lowpoly.decimate(a.ghost_vertices, col, a.ghost_faces.astype(np.int64), GHOST_FACES)
    return replace(a, body_glb=lowpoly.lowpoly_glb(a.body_glb, BODY_FACES), ghost_vertices=gv,
                   ghost_faces=gf.astype(np.uint32),
                   fin_port=replace(a.fin_port, glb=lowpoly.opaque_glb(a.fin_port.glb)),
                   fin_starboard=replace(a.fin_starboard, glb=lowpoly.opaque_glb(a.fin_starboard.glb)))
