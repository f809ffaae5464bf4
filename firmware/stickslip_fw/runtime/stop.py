"""Stop requests: the one SIGTERM/SIGINT/SIGHUP handling of every long-running command.

:func:`install_stop_handlers` / :func:`restore_handlers` (and :func:`stop_signals`, the same as
a context manager) are used by the daemon and the emulator (through :class:`Stoppable`), by
``stickslip run`` / ``emulate`` while they start up, by ``stickslip log`` / ``monitor`` and by
the soak's reference loop. Handlers can only be installed from the main thread; elsewhere
nothing is installed and the caller stops the loop itself.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

__all__ = ["STOP_SIGNALS", "EarlySignals", "Stoppable", "install_stop_handlers",
           "restore_handlers", "stop_on_signals", "stop_signals"]

#: The signals that ask a loop to stop (zero torque, disable, flush, exit 0). SIGHUP (the
#: terminal or the ssh session went away) is a stop too: its default action would kill the
#: process at once, with no disable frames, no summary and the trace lost.
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)


def install_stop_handlers(on_stop: Callable[[str], None]) -> dict[int, Any]:
    """SIGTERM, SIGINT and SIGHUP call ``on_stop(name)`` ("SIGTERM", ...); the old handlers.

    Off the main thread nothing is installed and ``{}`` is returned. ``on_stop`` runs in the
    signal handler: keep it signal-safe (set a flag or an Event).
    """
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum: int, frame: FrameType | None) -> None:
        on_stop(signal.Signals(signum).name)

    return {s: signal.signal(s, handler) for s in STOP_SIGNALS}


def restore_handlers(old: dict[int, Any]) -> None:
    """Put back the handlers :func:`install_stop_handlers` returned."""
    for s, h in old.items():
        signal.signal(s, h)


@contextlib.contextmanager
def stop_signals(on_stop: Callable[[str], None]) -> Iterator[None]:
    """:func:`install_stop_handlers` while inside, the old handlers restored on exit."""
    old = install_stop_handlers(on_stop)
    try:
        yield
    finally:
        restore_handlers(old)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An Event set by SIGINT/SIGTERM/SIGHUP while inside (handlers restored on exit;
    :func:`stop_signals`). Off the main thread the event is only set by the caller.
    """
    ev = threading.Event()
    with stop_signals(lambda _name: ev.set()):
        yield ev


class EarlySignals:
    """Record SIGTERM/SIGINT/SIGHUP that arrive while starting up (before the loop's own
    handlers): ``run`` / ``emulate`` and their library entry points.

    Through :func:`install_stop_handlers` (nothing is installed off the main thread).
    """

    def __init__(self) -> None:
        self.received: str | None = None
        self._target: Any = None
        self._old = install_stop_handlers(self._on)

    def _on(self, name: str) -> None:
        self.received = name
        if self._target is not None:
            self._target.request_stop(name)

    def forward_to(self, target: Any) -> None:
        """From now on a signal stops ``target`` (anything with ``request_stop(reason)``)."""
        self._target = target
        if self.received:
            target.request_stop(self.received)

    def restore(self) -> None:
        restore_handlers(self._old)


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

    def _install_signals(self) -> dict[int, Any]:
        """SIGTERM/SIGINT request a stop; returns the old handlers ({} off the main thread)."""
        return install_stop_handlers(self.request_stop)

    @staticmethod
    def _restore_signals(old: dict[int, Any]) -> None:
        restore_handlers(old)
