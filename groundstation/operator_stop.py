"""Ctrl-C as a request, not an exception, while cars are moving.

A KeyboardInterrupt raised in the middle of a lockstep exchange (half a tick written to a firmware
process, half a MAVLink frame read) leaves the harness out of step, so the emergency stop that
should follow cannot be delivered. Inside `OperatorStop` the first Ctrl-C only sets a flag that the
run loop checks between cycles; a second Ctrl-C raises KeyboardInterrupt at once (the operator
insists), as MAVProxy and most lab tools do.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType


class OperatorStop:
    """Context manager: `requested` turns true on the first SIGINT; the second raises KeyboardInterrupt."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: object = None
        self._installed = False

    def _on_sigint(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> OperatorStop:
        if threading.current_thread() is threading.main_thread():   # signals only reach the main thread
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)
            self._installed = True
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)  # type: ignore[arg-type]
            self._installed = False
