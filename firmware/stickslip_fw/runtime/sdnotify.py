"""systemd's notification protocol (sd_notify), without a daemon framework.

systemd passes ``$NOTIFY_SOCKET`` (a path, or ``@name`` for an abstract socket) to a
``Type=notify`` service and ``$WATCHDOG_USEC`` when ``WatchdogSec=`` is set. The daemon sends
``READY=1`` once its loop runs, ``WATCHDOG=1`` from the loop itself (so a hung loop, not just a
live process, is what systemd watches), ``STATUS=...`` and ``STOPPING=1`` at shutdown.

Datagrams are sent non-blocking; a failure is counted, never raised (the loop must not die
because systemd went away). Without ``$NOTIFY_SOCKET`` everything is a no-op.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

__all__ = ["SdNotifier"]


class SdNotifier:
    """Notifications to systemd; the watchdog is due every ``WATCHDOG_USEC / 2``.

    Args:
        env: the environment to read ``NOTIFY_SOCKET`` / ``WATCHDOG_USEC`` / ``WATCHDOG_PID``
            from (default: ``os.environ``).
    """

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        e = os.environ if env is None else env
        addr = e.get("NOTIFY_SOCKET", "")
        self.address: str | None = None
        if addr.startswith("@"):
            self.address = "\0" + addr[1:]
        elif addr.startswith("/"):
            self.address = addr
        self.errors = 0
        self.sent = 0
        self.watchdog_ns: int | None = None  # interval at which WATCHDOG=1 is sent [ns]
        usec = e.get("WATCHDOG_USEC", "")
        pid = e.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            self.watchdog_ns = int(usec) * 1000 // 2
        self._next_wd: int | None = None
        self._sock: socket.socket | None = None
        if self.address is not None:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            except OSError:
                self.errors += 1
                self._sock = None

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, *fields: str) -> bool:
        """Send ``fields`` ("READY=1", "STATUS=...") as one datagram; False if not sent."""
        if self._sock is None or self.address is None:
            return False
        try:
            self._sock.sendto("\n".join(fields).encode(), self.address)
        except OSError:
            self.errors += 1
            return False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def stopping(self, status: str = "") -> bool:
        return self.notify("STOPPING=1", *([f"STATUS={status}"] if status else []))

    def tick(self, now_ns: int) -> bool:
        """Call once per loop tick with the loop's clock; sends WATCHDOG=1 when due."""
        wd = self.watchdog_ns
        if wd is None or self._sock is None:
            return False
        nxt = self._next_wd
        if nxt is not None and now_ns < nxt:
            return False
        self._next_wd = now_ns + wd
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
