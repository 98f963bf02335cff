"""The one vehicle every dashboard panel follows, so commands and parameters only ever go to the chosen
vehicle. What the dashboard knows of the vehicles themselves is groundstation.ground.telemetry."""

from __future__ import annotations

import threading
from collections.abc import Callable


class Selection:
    """The one vehicle every panel follows; listeners run on the thread that changed it."""

    def __init__(self, vid: str | None = None) -> None:
        self._vid = vid
        self._lock = threading.Lock()
        self._listeners: list[Callable[[str | None], None]] = []

    @property
    def vid(self) -> str | None:
        with self._lock:
            return self._vid

    def set(self, vid: str | None) -> bool:
        with self._lock:
            if vid == self._vid:
                return False
            self._vid = vid
            listeners = list(self._listeners)
        for fn in listeners:
            fn(vid)
        return True

    def on_change(self, fn: Callable[[str | None], None]) -> None:
        with self._lock:
            self._listeners.append(fn)
