"""Supervision of CiA 402 drives that reaches the drive (the loop side of a hostile bus).

Pure: frames and tick numbers in, frames out; no clock, no threads, no blocking SDO client.
Used by :class:`~stickslip_fw.profiles.cia402.Cia402Profile` every tick:

* an in-loop SDO client (expedited transfers only, one request in flight per drive, a budget
  of :data:`SDO_BUDGET` requests per tick on the whole bus, a timeout in ticks);
* the safe action confirmed from the drive's own answers: a wheel commanded its safe action
  (HOLD) whose drive still shows OPERATION ENABLED (a TPDO answering a SYNC after the action
  took effect: counted, so late answers of a starved host are not taken for it) or an NMT
  state that ignores PDOs, for :data:`ESC_SDO` such ticks gets a quick stop by SDO (0x6040,
  works in PRE-OPERATIONAL too), for :data:`ESC_NMT` an NMT stop (the drive applies 0x6007
  and ignores RPDOs): problems, a non-zero exit; :data:`ESC_FAIL` such ticks is a failed safe
  action; :data:`ESC_SILENT` ticks with no answer at all get the quick stop by SDO as a
  precaution (a warning: the drive may be lost, or the host starved);
* the configuration the boot wrote read back periodically (one read every
  :data:`VERIFY_EVERY` ticks on the bus)
  and at once for a drive that got a foreign SDO request; drift takes the drive down;
* a bounded re-boot of a lost drive (NMT state, drift) once its answers say it is healthy:
  SDO configuration, read-back, NMT start; the loop's controlword then enables it. A budget
  of :data:`REBOOTS_MAX` per drive, one given back per :data:`REBOOT_REFILL_TICKS` ticks up;
  a spent budget is a problem and the drive stays down;
* for the boot's blocking SDO client (canopen's): :class:`SdoAnswerFilter`, which lets
  through only the answer to the request in flight (a foreign node's SDO traffic on the
  drive's ids is counted, not taken for ours).
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

__all__ = [
    "ESC_FAIL",
    "ESC_NMT",
    "ESC_SDO",
    "ESC_SILENT",
    "OWED_MAX",
    "REBOOTS_MAX",
    "REBOOT_REFILL_TICKS",
    "SDO_BUDGET",
    "VERIFY_EVERY",
    "SdoAnswerFilter",
    "SdoLane",
    "SdoOp",
    "nmt_message",
    "sdo_download",
    "sdo_upload",
]

SDO_BUDGET = 4  # SDO requests per tick, all drives together (a re-boot of all six: ~1.5 s)
#: ticks between two reads of the periodic read-back (a request and its answer: 2 frames, so
#: about 1.1 % of a 1 Mbit/s bus at 50 reads/s; a round over 6 drives x 44 objects in 5.3 s)
VERIFY_EVERY = 2
SDO_TIMEOUT_TICKS = 5  # [ticks] an SDO request without an answer fails
ESC_SDO = 3  # [ticks] of an unconfirmed safe action before the quick stop by SDO
ESC_NMT = 8  # [ticks] ... before the NMT stop
ESC_FAIL = 40  # [ticks] ... before the safe action counts as failed
#: [ticks] of a safe action with no answer that shows the drive's state (no fresh TPDO: a
#: lost drive or a starved host) before a quick stop by SDO as a precaution (a warning)
ESC_SILENT = 20
#: [TPDOs] at most this many are taken as still owed for SYNCs before a safe action (a TPDO
#: lost for good would otherwise make every later answer look old)
OWED_MAX = 25
REBOOTS_MAX = 3  # re-boots per drive in a row (the budget)
#: [ticks] a drive up (not down) this long in a row gets one re-boot of its budget back
REBOOT_REFILL_TICKS = 3000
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


def sdo_answers(request: bytes, mux: bytes, answer: bytes) -> bool:
    """Whether ``answer`` (from the drive's SDO tx id) answers ``request`` of the transfer
    of ``mux`` (index lo, hi, sub): the command specifier, the multiplexer of an initiate
    answer or an abort, the toggle bit of a segment."""
    if len(answer) != 8:
        return False
    if answer[0] == 0x80:  # abort: of our transfer only
        return answer[1:4] == mux
    ccs, scs = request[0] & 0xE0, answer[0] & 0xE0
    if ccs == 0x40:  # initiate upload
        return scs == 0x40 and answer[1:4] == mux
    if ccs == 0x20:  # initiate download
        return answer[0] == 0x60 and answer[1:4] == mux
    if ccs == 0x60:  # upload segment
        return scs == 0x00 and answer[0] & 0x10 == request[0] & 0x10
    if ccs == 0x00:  # download segment
        return scs == 0x20 and answer[0] & 0x10 == request[0] & 0x10
    return True  # (block transfers: not used by the boot; passed through)


class SdoAnswerFilter:
    """Installed on a canopen ``SdoClient`` before its node joins the network: only the
    answer to the request in flight reaches the client; every other frame on the drive's
    SDO tx id (a second master's traffic, a late duplicate) is counted in :attr:`foreign`."""

    def __init__(self, client: Any) -> None:
        self._send: Callable[[Any], None] = client.send_request
        self._deliver: Callable[[int, Any, float], None] = client.on_response
        self._request: bytes | None = None  # in flight, not answered yet
        self._mux = b""
        self.foreign = 0
        client.send_request = self.send_request
        client.on_response = self.on_response

    def send_request(self, request: Any) -> None:
        r = bytes(request)
        if r and r[0] & 0xE0 in (0x20, 0x40):  # an initiate: a new transfer
            self._mux = r[1:4]
        self._request = None if not r or r[0] == 0x80 else r  # (our abort: no answer)
        self._send(request)

    def on_response(self, can_id: int, data: Any, timestamp: float) -> None:
        req = self._request
        if req is not None and sdo_answers(req, self._mux, bytes(data)):
            if req[0] & 0xE0 not in (0xA0, 0xC0):
                self._request = None  # one answer per request
            self._deliver(can_id, data, timestamp)
        else:
            self.foreign += 1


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
