"""An in-process, single-threaded python-can bus for lockstep simulation.

Like python-can's ``virtual`` interface, but deterministic and cheap: frames
are stamped with the *simulated* clock passed in (not ``time.time()``), there
are no locks or deep copies, and ``recv`` never waits (in lockstep nothing is
ever in flight). Every bus on a channel sees every other bus's frames, in send
order, marked ``is_rx``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import can


class LockstepChannel:
    """A named shared medium; create buses with ``bus()``."""

    def __init__(self, clock: Callable[[], float], name: str = "lockstep") -> None:
        self.clock = clock  # simulated time [s]
        self.name = name
        self.buses: list[LockstepBus] = []
        self.frames = 0  # frames put on the medium

    def bus(self, **kwargs: Any) -> LockstepBus:
        """A new bus attached to this channel."""
        return LockstepBus(self, **kwargs)


class LockstepBus(can.BusABC):
    """A python-can bus on a LockstepChannel."""

    def __init__(
        self, channel: LockstepChannel, receive_own_messages: bool = False, **kwargs: Any
    ) -> None:
        super().__init__(channel=channel.name, **kwargs)
        self._medium = channel
        self._queue: deque[can.Message] = deque()
        self.receive_own_messages = receive_own_messages
        self.channel_info = f"lockstep channel {channel.name!r}"
        channel.buses.append(self)
        self._open = True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` to every other bus on the channel, stamped with sim time.

        The message object itself goes to the last receiver (copies to the others):
        as on any bus, a message is a value and must not be changed after sending.
        """
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        t = self._medium.clock()
        self._medium.frames += 1
        buses = self._medium.buses
        receivers = buses if self.receive_own_messages else [b for b in buses if b is not self]
        name = self._medium.name
        for i, b in enumerate(receivers):
            m = msg if i == len(receivers) - 1 else can.Message(
                arbitration_id=msg.arbitration_id, data=msg.data,
                is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame, dlc=msg.dlc, check=False,
            )
            m.timestamp = t
            m.is_rx = b is not self
            m.channel = name
            b._queue.append(m)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        q = self._queue
        if q:
            return q.popleft(), False
        return None, False

    def pending(self) -> int:
        """Frames waiting to be received."""
        return len(self._queue)

    def drain(self) -> list[can.Message]:
        """Receive everything queued (filters applied as ``recv`` would)."""
        q = self._queue
        if not self.filters:  # fast path: no filters, take the whole queue at once
            out = list(q)
            q.clear()
            return out
        out = []
        while q:
            m = self.recv(0.0)
            if m is not None:
                out.append(m)
        return out

    def shutdown(self) -> None:
        """Detach from the channel; idempotent."""
        if self._open:
            self._open = False
            if self in self._medium.buses:
                self._medium.buses.remove(self)
        super().shutdown()
