"""Offsets of named fields in the flat float64 vectors the compiled kernels work on.

Why: numba compiles the kernels against module-level integers (compile-time constants), and the vectors
(the plant's constants P, the estimator's S and C, the controller's CG/CS, the depth keeper's DG/DS, the
loop's W) are filled from the readable classes. Each vector is described once, as an ordered record of
(name, size) fields; the offsets the kernels use and the sizes of the vectors are computed from that record
at import time, so an index is never typed by hand and a field added in the middle moves the others with it.
"""

from __future__ import annotations

from collections.abc import Sequence

Field = tuple[str, int]  # (name, number of float64 entries)


def scalars(*names: str) -> tuple[Field, ...]:
    """Fields of one entry each, in the order given."""
    return tuple((name, 1) for name in names)


def offsets(fields: Sequence[Field]) -> tuple[int, ...]:
    """The offset of each field, in the record's order (the first at 0, each after the one before)."""
    out: list[int] = []
    at = 0
    for name, size in fields:
        if size < 1:
            raise ValueError(f"field {name!r} has size {size}")
        out.append(at)
        at += size
    return tuple(out)


def size(fields: Sequence[Field]) -> int:
    """Entries the whole record takes."""
    return sum(n for _, n in fields)

