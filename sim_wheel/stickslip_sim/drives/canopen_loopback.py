"""A synchronous loopback between a canopen master ``Network`` and a drive emulator node.

For lockstep runs and tests: ``send()`` hands the master's frame to the emulator at the
simulated time, and the emulator's replies are delivered to the attached network at once, so
canopen's blocking SDO client finds its answer queued before it waits. No thread, no clock.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import can


class _Emulator(Protocol):
    def handle(self, msg: can.Message, t: float) -> list[can.Message]: ...


class SyncLoopbackBus(can.BusABC):
    """The master network's bus in lockstep (see the module docstring)."""

    #: read by the cia402 boot: no notifier thread, replies arrive inside send()
    delivers_synchronously = True

    def __init__(self, emulator: _Emulator, now: Callable[[], float],
                 seen: list[can.Message] | None = None) -> None:
        self.emu = emulator
        self.now = now
        self.network: Any = None
        self.channel_info = "lockstep canopen loopback"
        #: every frame on this bus, both ways (for tests and bus logs)
        self.seen: list[can.Message] = seen if seen is not None else []
        super().__init__(channel="loopback")

    def attach_network(self, network: Any) -> None:
        """The canopen ``Network`` the replies go to."""
        self.network = network

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        t = self.now()
        self.seen.append(msg)
        for r in self.emu.handle(msg, t):
            self.seen.append(r)
            if self.network is not None:
                self.network.notify(r.arbitration_id, bytearray(r.data), t)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False

    def shutdown(self) -> None:
        super().shutdown()
