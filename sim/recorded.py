"""A batched run's columns kept as the one block of numbers it recorded, made into lists only when read.

A ScenarioResult's columns are lists, one value per control step, as a snapshot per step gives them (flags as
bools, the mode by name). A batch (sim.batch) records the compiled loop's output block instead
(sim._fastloop.OUT_NAMES). Most batched runs are read only by their metrics, which want arrays: a sweep keeps
nothing but the metrics. So `RecordedColumns` holds the block and gives `array(name)` as a read-only view of it,
and a column's list, the same values the single run's list holds, only when someone asks for it. Making every
list at once was a sixth of a batch of 64 runs.
"""

from __future__ import annotations

from collections.abc import Iterator, MutableMapping

import numpy as np
import numpy.typing as npt

from sim import _fastloop as fl
from sim.control import MODES
from sim.snapshot import VehicleSnapshot

FLAGS = ("failsafe", "calibrating", "in_contact", "saturated")
# the columns ScenarioResult.add makes of a snapshot: its fields but the tuples, in order
SNAPSHOT_COLUMNS = tuple(n for n in VehicleSnapshot.__dataclass_fields__ if n in fl.OUT_NAMES)
assert fl.OUT_NAMES[:len(SNAPSHOT_COLUMNS)] == SNAPSHOT_COLUMNS
_INDEX = {name: i for i, name in enumerate(SNAPSHOT_COLUMNS)}
_MODE_OF = {float(i): m for i, m in enumerate(MODES)}  # the output block's mode index -> its name
Cell = float | str  # one value of a column: a number (a flag as a bool), or the mode's name


class RecordedColumns(MutableMapping[str, list[Cell]]):
    """SNAPSHOT_COLUMNS of recorded output blocks (steps, >= len(SNAPSHOT_COLUMNS)), in that order, then any
    column set afterwards (a metric may add one). A list, once made or set, is the column from then on."""

    def __init__(self, rows: npt.NDArray[np.float64]) -> None:
        # one contiguous row per column: a column's array is laid out as np.asarray(its list) would be, so
        # reductions over it add in the same order and give the same bits
        self._block = np.ascontiguousarray(rows[:, :len(SNAPSHOT_COLUMNS)].T)
        self._block.setflags(write=False)
        self._lists: dict[str, list[Cell]] = {}

    def array(self, name: str) -> npt.NDArray[np.float64]:
        """The column as floats (ScenarioResult.array): a read-only view while no list replaced it."""
        if name in self._lists:
            return np.asarray(self._lists[name], dtype=float)
        return self._block[_INDEX[name]]

    def __getitem__(self, name: str) -> list[Cell]:
        got = self._lists.get(name)
        if got is None:
            values = self._block[_INDEX[name]].tolist()  # KeyError for a column it does not have
            if name == "mode":
                got = [_MODE_OF[v] for v in values]
            elif name in FLAGS:
                got = [v != 0.0 for v in values]
            else:
                got = values
            self._lists[name] = got
        return got

    def __setitem__(self, name: str, values: list[Cell]) -> None:
        self._lists[name] = values

    def __delitem__(self, name: str) -> None:
        raise TypeError("the columns of a recorded run cannot be removed")

    def __iter__(self) -> Iterator[str]:
        yield from SNAPSHOT_COLUMNS
        yield from (n for n in self._lists if n not in _INDEX)

    def __len__(self) -> int:
        return len(SNAPSHOT_COLUMNS) + sum(n not in _INDEX for n in self._lists)

    def __contains__(self, name: object) -> bool:
        return name in _INDEX or name in self._lists
