"""A stop request shared by the long-running loops (daemon, emulator)."""

from __future__ import annotations

import signal
from types import FrameType


class Stoppable:
    """Mixin: ``request_stop`` from a signal handler or another thread; the loop polls ``_stop``.

    The first reason given is kept in ``stop_reason`` (e.g. "SIGTERM", "duration").
    """

    _stop: bool = False
    stop_reason: str | None = None

    def request_stop(self, reason: str = "request") -> None:
        """Ask the loop to stop at its next boundary (signal-safe)."""
        if self.stop_reason is None:
            self.stop_reason = reason
        self._stop = True

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.request_stop(signal.Signals(signum).name)
