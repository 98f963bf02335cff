"""What every panel gets: the viser server, the bus link, the fleet, the one vehicle selection.

Why: panels are separate modules (Control, Gains, Sim, View, Auto-tune, Fleet, Record, Analysis) and must
all follow the same selection; passing one context keeps their constructors uniform. Blocking bus
work (parameter queries) goes to `submit`, never to the UI loop or a zenoh callback.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

from groundstation.ground.telemetry import Fleet
from groundstation.ground.ui.gateway import VehicleLink
from groundstation.ground.ui.selection import Selection

log = logging.getLogger(__name__)
T = TypeVar("T")
# viser.ViserServer, untyped here: viser defines its GUI handles' `value` setter apart from the getter, which
# mypy reads as a read-only property, so every panel's `handle.value = ...` would be an error.
ViserServer = Any


@dataclass
class UiContext:
    server: ViserServer
    link: VehicleLink
    fleet: Fleet
    selection: Selection
    executor: ThreadPoolExecutor = field(default_factory=lambda: ThreadPoolExecutor(4, thread_name_prefix="ui-io"))

    def submit(self, fn: Callable[..., T], *args: object) -> Future[T]:
        fut = self.executor.submit(fn, *args)
        fut.add_done_callback(_log_failure)
        return fut

    @property
    def vid(self) -> str | None:
        return self.selection.vid


def _log_failure(fut: Future[T]) -> None:
    exc = fut.exception()
    if exc is not None:
        log.error("background task failed", exc_info=exc)
