"""Numba's on-disk cache, kept honest for kernels built from several source files.

numba (`cache=True`) checks only the source file of the function it caches: a kernel that calls compiled
code from other files (the compiled vehicle loop calls the plant, the estimator, the controller and the
helpers of sim.control, sim.depth, sim.imu ...) would load stale machine code after one of those files
changed. `drop_stale_caches` keeps a fingerprint of every file a module's kernels are built from beside its
cache and deletes that module's cache files when the fingerprint differs, so numba compiles them afresh.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path


def _fingerprint(folder: Path, sources: Iterable[str]) -> str:
    h = hashlib.sha256()
    for name in sorted(sources):
        try:
            h.update(name.encode() + b"\0" + (folder / name).read_bytes())
        except OSError:
            h.update(name.encode() + b"\0missing")
    return h.hexdigest()


def drop_stale_caches(module_file: str, sources: Iterable[str]) -> bool:
    """Delete the numba cache of `module_file` (sim/__pycache__/<stem>.*.nbi/.nbc) when the files in
    `sources` (names in the same folder) changed since it was written; True when it did."""
    src = Path(module_file).resolve()
    cache = src.parent / "__pycache__"
    stamp = cache / f"{src.stem}.sources"
    digest = _fingerprint(src.parent, sources)
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for f in cache.glob(f"{src.stem}.*.nb[ic]"):
            f.unlink(missing_ok=True)
        tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}")
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except OSError:  # a read-only tree: numba will not cache there either
        return False
    return True

