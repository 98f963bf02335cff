"""SIGINT/SIGTERM for the long-running commands: a clean stop, then a guaranteed exit.

The first signal sets the command's stop event, so it finishes its files and leaves the bus in order
(exit 0); a watchdog then ends the process after `grace_s` whatever state it is in (a start-up that hangs
in a library, a thread that does not join: exit 128 + the signal's number, as a shell reports a process
ended by it), and a second signal ends it at once. So every server exits on SIGINT and SIGTERM within
about two seconds, in every state.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from types import FrameType, TracebackType

DEFAULT_GRACE_S = 1.8


class StopOnSignals:
    """Context manager: install the handlers, hand out the stop event, restore the old handlers."""

    def __init__(self, grace_s: float = DEFAULT_GRACE_S) -> None:
        self.event = threading.Event()
        self.grace_s = grace_s
        self.signum: int | None = None
        self._old: dict[int, object] = {}

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        if self.event.is_set():
            os._exit(128 + signum)  # second signal: the operator means it
        self.signum = signum
        self.event.set()
        timer = threading.Timer(self.grace_s, self._expire)
        timer.daemon = True
        timer.start()

    def _expire(self) -> None:
        sys.stderr.flush()
        sys.stdout.flush()
        os._exit(128 + (self.signum or signal.SIGTERM))

    def __enter__(self) -> threading.Event:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._on_signal)
        return self.event

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)  # type: ignore[arg-type]
