"""The bring-up tools' two guards: "are we the only master?" and "the drive stops us if we die".

* :func:`check_only_master` listens, sending nothing, for the frames only a master sends: SYNC
  (0x080), NMT commands (0x000), SDO requests (0x600 + node), RPDOs (0x200/0x300/0x400/0x500 +
  node), the daemon's heartbeat (0x700 + ``[drives] controller_id``) and another tool's
  guard heartbeat (0x700 + :data:`GUARD_ID`). It listens for at least two heartbeat periods
  of the daemon's producer (:func:`listen_floor`) and ends at the first such frame; it raises
  :class:`MasterError` (one line) naming what it heard. A daemon that is booting (no SYNC
  and no heartbeat yet) is heard by its NMT commands and SDO requests.
* :class:`DriveGuard` makes the drive itself watch the tool: the tool beats as node
  :data:`GUARD_ID` every :data:`GUARD_BEAT_S`, the drive's heartbeat consumer 0x1016:1 watches
  it with :data:`GUARD_CONSUMER_MS` and its abort connection option 0x6007 is 2 (disable
  voltage). A tool killed with SIGKILL stops beating; the drive disables itself within the
  consumer time (and raises EMCY 0x8130). Both objects are read before, written, read back,
  and restored (read back) when the guard is released.

Our own frames do not come back to us (python-can's buses do not deliver them; the project's
udp_multicast bus drops its own echo), so everything heard is someone else's.
"""

from __future__ import annotations

import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import can

from stickslip_fw.bringup.drives import DriveError, DriveLink
from stickslip_fw.config import DrivesConfig

__all__ = ["GUARD_ABORT_OPTION", "GUARD_BEAT_S", "GUARD_CONSUMER_MS", "GUARD_ID",
           "DriveGuard", "MasterError", "check_only_master", "listen_floor", "master_frame"]

#: node id the bring-up tools beat as (not a drive's, not the daemon's default 127)
GUARD_ID = 126
#: [s] the tool's guard heartbeat period
GUARD_BEAT_S = 0.025
#: [ms] the drive's consumer time for the tool's heartbeat: the drive disables itself this long
#: after the tool's last heartbeat
GUARD_CONSUMER_MS = 150
#: 0x6007 while guarded: 2 = disable voltage (the power stage off, SWITCH ON DISABLED)
GUARD_ABORT_OPTION = 2
_NMT_OPERATIONAL = 0x05


class MasterError(ValueError):
    """Another master is on the bus (one line; nothing was sent)."""


def listen_floor(drives: DrivesConfig) -> float:
    """[s] the shortest only-master listen: two heartbeat periods of the daemon's producer."""
    return 2.0 * drives.heartbeat_ms / 1000.0


def master_frame(can_id: int, controller_id: int, guard_id: int = GUARD_ID) -> str | None:
    """What a frame with ``can_id`` says about its sender if only a master sends it (None:
    a drive's frame, or not CANopen's)."""
    node = can_id & 0x7F
    fn = can_id & 0x780
    if can_id == 0x000:
        return "an NMT command (0x000)"
    if can_id == 0x080:
        return "a SYNC (0x080)"
    if fn == 0x600 and node:
        return f"an SDO request to node {node} (0x{can_id:03X})"
    if fn in (0x200, 0x300, 0x400, 0x500) and node:
        return f"an RPDO to node {node} (0x{can_id:03X})"
    if can_id == 0x700 + controller_id:
        return f"the daemon's heartbeat (0x{can_id:03X}, node {controller_id})"
    if can_id == 0x700 + guard_id:
        return f"another bring-up tool's guard heartbeat (0x{can_id:03X}, node {guard_id})"
    return None


class _Watch(can.Listener):
    """Records the first master frame heard (and when)."""

    def __init__(self, controller_id: int, guard_id: int) -> None:
        self.controller_id = controller_id
        self.guard_id = guard_id
        self.heard = threading.Event()
        self.what: str | None = None
        self.t: float | None = None

    def on_message_received(self, msg: can.Message) -> None:
        if self.heard.is_set() or msg.is_error_frame or msg.is_extended_id:
            return
        what = master_frame(msg.arbitration_id, self.controller_id, self.guard_id)
        if what is not None:
            self.what, self.t = what, time.monotonic()
            self.heard.set()


def _listener(link: DriveLink, watch: can.Listener) -> Any:
    notifier = link.network.notifier
    if notifier is None:
        raise DriveError(0, "the CANopen network is not connected")
    notifier.add_listener(watch)
    return notifier


def check_only_master(link: DriveLink, seconds: float, drives: DrivesConfig) -> None:
    """Listen ``seconds`` [s] (at least :func:`listen_floor`), sending nothing; MasterError at
    the first master frame of someone else."""
    seconds = max(seconds, listen_floor(drives))
    watch = _Watch(drives.controller_id, GUARD_ID)
    t0 = time.monotonic()
    notifier = _listener(link, watch)
    try:
        heard = watch.heard.wait(seconds)
    finally:
        notifier.remove_listener(watch)
    if heard:
        dt = (watch.t or t0) - t0
        raise MasterError(
            f"another master is on the bus ({watch.what}, heard {dt:.2f} s into the "
            f"{seconds:g} s listen; is `stickslip run` or another bring-up tool running?): "
            "stop it first; nothing was sent")


@dataclass
class DriveGuard:
    """The drive's own guard of a bring-up tool (module doc). Use :meth:`arm` before the
    drive is enabled and :meth:`release` after it is disabled again (always: try/finally).

    ``before``: what 0x1016:1 and 0x6007 read before arming; ``errors``: restore steps that
    were not confirmed (one line each).
    """

    link: DriveLink
    node: int
    controller_id: int = 127
    before: dict[str, int] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    armed: bool = False
    _task: Any = None
    watch: _Watch | None = None

    def _u(self, index: int, sub: int, fmt: str, what: str) -> int:
        raw = self.link.upload(self.node, index, sub, what)
        assert raw is not None
        if len(raw) < struct.calcsize(fmt):
            raise DriveError(self.node, f"0x{index:04X}:{sub:02X} {what}: {len(raw)} bytes")
        return int(struct.unpack_from(fmt, raw)[0])

    def _set(self, index: int, sub: int, fmt: str, value: int, what: str) -> None:
        """Write, read back, confirm (DriveError otherwise)."""
        self.link.download(self.node, index, sub, struct.pack(fmt, value), what)
        back = self._u(index, sub, fmt, what)
        if back != value:
            raise DriveError(self.node, f"0x{index:04X}:{sub:02X} {what}: wrote {value:#x}, "
                                        f"reads back {back:#x}")

    def arm(self) -> None:
        """Start our heartbeat, then 0x6007 = 2 and 0x1016:1 = our id and consumer time, both
        read back; wait until the drive has heard two of our heartbeats. DriveError if a step
        is not confirmed (the caller must then :meth:`release`)."""
        self.before["consumer"] = self._u(0x1016, 1, "<I", "consumer heartbeat time")
        self.before["abort_option"] = self._u(0x6007, 0, "<h", "abort connection option code")
        # a foreign master appearing while we hold the drive (checked by the caller)
        self.watch = _Watch(self.controller_id, GUARD_ID)
        _listener(self.link, self.watch)
        self._task = self.link.network.send_periodic(0x700 + GUARD_ID,
                                                     bytes([_NMT_OPERATIONAL]), GUARD_BEAT_S)
        self._set(0x6007, 0, "<h", GUARD_ABORT_OPTION, "abort connection option code")
        self._set(0x1016, 1, "<I", GUARD_ID << 16 | GUARD_CONSUMER_MS,
                  "consumer heartbeat time")
        time.sleep(2 * GUARD_BEAT_S)  # the consumer arms at the first heartbeat it hears
        self.armed = True

    def foreign(self) -> str | None:
        """A master frame of someone else heard since :meth:`arm` (None: none)."""
        return self.watch.what if self.watch is not None and self.watch.heard.is_set() else None

    def release(self) -> None:
        """Restore 0x1016:1 and 0x6007 as found (read back), then stop our heartbeat (in
        that order: a consumer still watching us would latch EMCY 0x8130). A 0x1016:1 that
        was a stale guard of a killed tool (our id) is switched off instead (time 0).
        Failures go to :attr:`errors`."""
        try:
            if "consumer" in self.before:
                was = self.before["consumer"]
                if (was >> 16) & 0x7F == GUARD_ID and was & 0xFFFF:
                    was = self.controller_id << 16  # a stale tool guard: off
                try:
                    self._set(0x1016, 1, "<I", was, "consumer heartbeat time (restore)")
                except DriveError as exc:
                    self.errors.append(str(exc))
            if "abort_option" in self.before:
                try:
                    self._set(0x6007, 0, "<h", self.before["abort_option"],
                              "abort connection option code (restore)")
                except DriveError as exc:
                    self.errors.append(str(exc))
        finally:
            if self._task is not None:
                self._task.stop()
                self._task = None
            if self.watch is not None and self.link.network.notifier is not None:
                self.link.network.notifier.remove_listener(self.watch)
                self.watch = None
            self.armed = False
