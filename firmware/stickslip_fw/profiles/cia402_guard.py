"""Supervision of CiA 402 drives that reaches the drive (the loop side of a hostile bus).

Pure: frames and tick numbers in, frames out; no clock, no threads, no blocking SDO client.
Used by :class:`~stickslip_fw.profiles.cia402.Cia402Profile` every tick:

* an in-loop SDO client (expedited transfers only, one request in flight per drive, a budget
  of :data:`SDO_BUDGET` requests per tick on the whole bus, a timeout in ticks);
* the safe action confirmed from the drive's own answers: a wheel commanded its safe action
  (HOLD) whose drive still reports OPERATION ENABLED (TPDO statusword, or no TPDO at all)
  after :data:`ESC_SDO` ticks gets a quick stop by SDO (0x6040, works in PRE-OPERATIONAL too),
  after :data:`ESC_NMT` ticks an NMT stop (the drive applies 0x6007 and ignores RPDOs); a
  safe action not confirmed after :data:`ESC_FAIL` ticks is a counted fault;
* the configuration the boot wrote read back periodically (one read every
  :data:`VERIFY_EVERY` ticks on the bus)
  and at once for a drive that got a foreign SDO request; drift takes the drive down;
* a bounded re-boot of a lost drive (NMT state, drift) once its answers say it is healthy:
  SDO configuration, read-back, NMT start; the loop's controlword then enables it.
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import can

__all__ = [
    "ESC_FAIL",
    "ESC_NMT",
    "ESC_SDO",
    "SDO_BUDGET",
    "VERIFY_EVERY",
    "SdoLane",
    "SdoOp",
    "nmt_message",
    "sdo_download",
    "sdo_upload",
]

SDO_BUDGET = 2  # SDO requests per tick, all drives together
#: ticks between two reads of the periodic read-back (a request and its answer: 2 frames, so
#: about 0.5 % of a 1 Mbit/s bus at 20 reads/s; a round over 6 drives x 20 objects in 6 s)
VERIFY_EVERY = 5
SDO_TIMEOUT_TICKS = 5  # [ticks] an SDO request without an answer fails
ESC_SDO = 3  # [ticks] of an unconfirmed safe action before the quick stop by SDO
ESC_NMT = 8  # [ticks] ... before the NMT stop
ESC_FAIL = 40  # [ticks] ... before the safe action counts as failed
REBOOTS_MAX = 3  # re-boots per drive per run
REBOOT_TICKS = 300  # [ticks] a re-boot that takes longer fails
EMCY_CONFIRM_TPDOS = 3  # TPDOs without fault or warning after an EMCY: it was not the drive's
FOREIGN_HOLD_TICKS = 100  # [ticks] after a foreign command to a drive: no re-boot of it


def sdo_download(node: int, index: int, sub: int, value: int, size: int) -> can.Message:
    """An expedited SDO download (write) request of ``size`` bytes (1..4) to ``node``."""
    cmd = 0x23 | ((4 - size) << 2)
    data = struct.pack("<BHB", cmd, index, sub) + (value & 0xFFFFFFFF).to_bytes(4, "little")
    return can.Message(arbitration_id=0x600 + node, data=data, is_extended_id=False,
                       check=False)


def sdo_upload(node: int, index: int, sub: int) -> can.Message:
    """An SDO upload (read) request to ``node``."""
    return can.Message(arbitration_id=0x600 + node, data=struct.pack("<BHB4x", 0x40, index, sub),
                       is_extended_id=False, check=False)


def nmt_message(cmd: int, node: int) -> can.Message:
    """The NMT command ``cmd`` to ``node`` (0: all)."""
    return can.Message(arbitration_id=0x000, data=bytes([cmd, node]), is_extended_id=False,
                       check=False)


@dataclass
class SdoOp:
    """One expedited SDO transfer; ``done(ok, value, abort_code)`` is called with its answer."""

    write: bool
    index: int
    sub: int
    value: int = 0
    size: int = 4
    done: Callable[[bool, int | None, int | None], None] | None = None


@dataclass
class SdoLane:
    """The SDO requests of one drive: a queue, one in flight, answers matched by index."""

    node: int
    queue: deque[SdoOp] = field(default_factory=deque)
    current: SdoOp | None = None
    sent_tick: int = 0
    timeouts: int = 0
    aborts: int = 0

    def push(self, op: SdoOp, first: bool = False) -> None:
        if first:
            self.queue.appendleft(op)
        else:
            self.queue.append(op)

    @property
    def idle(self) -> bool:
        return self.current is None and not self.queue

    def clear(self) -> None:
        self.queue.clear()
        self.current = None

    def pump(self, tick: int) -> can.Message | None:
        """The next request to send now (None if one is in flight or none is queued)."""
        if self.current is not None:
            if tick - self.sent_tick < SDO_TIMEOUT_TICKS:
                return None
            op, self.current = self.current, None
            self.timeouts += 1
            if op.done is not None:
                op.done(False, None, None)
        if not self.queue:
            return None
        op = self.queue.popleft()
        self.current, self.sent_tick = op, tick
        if op.write:
            return sdo_download(self.node, op.index, op.sub, op.value, op.size)
        return sdo_upload(self.node, op.index, op.sub)

    def answer(self, data: bytes) -> bool:
        """An SDO response frame (0x580 + node); True if it answered the request in flight."""
        op = self.current
        if op is None or len(data) != 8:
            return False
        cmd = data[0]
        index, sub = struct.unpack_from("<HB", data, 1)
        if (index, sub) != (op.index, op.sub):
            return False
        self.current = None
        if cmd == 0x80:
            self.aborts += 1
            if op.done is not None:
                op.done(False, None, struct.unpack_from("<L", data, 4)[0])
            return True
        if op.write:
            ok = cmd == 0x60
            if op.done is not None:
                op.done(ok, op.value if ok else None, None)
            return True
        if cmd & 0xE2 != 0x42:  # expedited upload response only
            if op.done is not None:
                op.done(False, None, None)
            return True
        size = 4 - ((cmd >> 2) & 3) if cmd & 1 else 4
        value = int.from_bytes(data[4:4 + size], "little")
        if op.done is not None:
            op.done(True, value, None)
        return True
