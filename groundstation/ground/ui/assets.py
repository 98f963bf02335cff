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


Json = dict[str, "Json"] | list["Json"] | str | int | float | bool | None


@lru_cache(maxsize=1)
def palette() -> dict[str, Json]:
    """web_assets/colours.json: the one palette of the page, the plots and the Foxglove channels."""
    loaded: dict[str, Json] = json.loads((ASSET_DIR / "colours.json").read_text())
    return loaded


def _node(path: tuple[str, ...]) -> Json:
    node: Json = palette()
    for key in path:
        if not isinstance(node, dict):
            raise KeyError(f"colours.json: {'/'.join(path)} is not a colour")
        node = node[key]
    return node


def rgb(*path: str) -> tuple[int, int, int]:
    node = _node(path)
    channels = [int(x) for x in node if isinstance(x, (int, float))] if isinstance(node, list) else []
    if len(channels) != 3 or not isinstance(node, list) or len(node) != 3:
        raise KeyError(f"colours.json: {'/'.join(path)} is not an RGB triple")
    return channels[0], channels[1], channels[2]


def css(*path: str) -> str:
    return str(_node(path))


def plot_colours() -> dict[str, str]:
    """The chart colours by series name (roll, pitch, yaw, setpoint, u, ...), CSS strings."""
    plot = _node(("plot",))
    if not isinstance(plot, dict):
        raise KeyError("colours.json: plot is not a table of colours")
    return {name: str(colour) for name, colour in plot.items()}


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
