"""A stop request shared by the long-running loops (daemon, emulator)."""

from __future__ import annotations

import signal
import threading
from types import FrameType
from typing import Any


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

    def _install_signals(self) -> dict[int, Any]:
        """SIGTERM/SIGINT request a stop; returns the old handlers ({} off the main thread)."""
        if threading.current_thread() is not threading.main_thread():
            return {}
        return {s: signal.signal(s, self._on_signal) for s in (signal.SIGTERM, signal.SIGINT)}

    @staticmethod
    def _restore_signals(old: dict[int, Any]) -> None:
        for s, h in old.items():
            signal.signal(s, h)
