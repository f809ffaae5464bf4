"""Supervision of the drives and the bus: the drives' reported state against what we command,
loop gaps (resync), a second controller on the bus, and the latched safe stop."""

from __future__ import annotations

import logging
from collections.abc import Sequence

from stickslip_fw.node.channel import Resync, WheelChannel
from stickslip_fw.node.rejects import Rejects
from stickslip_fw.node.setup import IntegrityPolicy
from stickslip_fw.wire.drive_status import STATUS_ENABLED, STATUS_FAULT, STATUS_TIMEOUT

__all__ = ["Supervisor", "status_problems"]

log = logging.getLogger("stickslip_fw.node")


#: the status bits status_problems judges
_JUDGED = STATUS_ENABLED | STATUS_FAULT | STATUS_TIMEOUT


def status_problems(status: int) -> list[str]:
    """What a drive's status bits say is not as commanded (empty: enabled, no fault, no hold)."""
    bad = []
    if not status & STATUS_ENABLED:
        bad.append("disabled")
    if status & STATUS_FAULT:
        bad.append("fault")
    if status & STATUS_TIMEOUT:
        bad.append("watchdog hold")
    return bad


class Supervisor:
    """Judges drive status, loop gaps and foreign controller frames; owns the safe-stop latch."""

    def __init__(self, policy: IntegrityPolicy, period: float, rejects: Rejects) -> None:
        self.policy = policy
        self.period = period  # [s]
        self._reject = rejects
        self._log = rejects.log
        self.foreign_seen = 0  # foreign SYNC/DRIVE_COMMAND frames
        #: frames of another controller (SYNC, drive commands, ids a drive obeys): by reason
        self.foreign_control: dict[str, int] = {}
        self.safe_stop_reason: str | None = None

    @property
    def stopped(self) -> bool:
        return self.safe_stop_reason is not None

    def safe_stop(self, reason: str) -> None:
        """Latch the safe stop: every wheel in its safe action (torque 0, HOLD) from now on."""
        if self.safe_stop_reason is None:
            self.safe_stop_reason = reason
            log.error("safe stop: %s; every wheel commanded its safe action", reason)

    def foreign(self, reason: str, tick: int, msg: str) -> None:
        """A frame only our controller sends (SYNC, DRIVE_COMMAND, an id a drive obeys) came
        from another sender: counted (a problem of the run); under ``safe_stop`` (the
        default) the safe stop is latched."""
        self.foreign_seen += 1
        self.foreign_control[reason] = self.foreign_control.get(reason, 0) + 1
        self._reject(reason, tick, msg + " (a second controller on the bus?)")
        if self.policy.foreign_controller == "safe_stop":
            self.safe_stop(f"{reason}: {msg}")

    def foreign_drive(self, reason: str, tick: int, msg: str) -> None:
        """A frame on a drive's NMT / SDO / RPDO ids from another node: counted as foreign
        (the profile checks the drive itself; no safe stop of every wheel)."""
        self.foreign_seen += 1
        self._reject(reason, tick, msg)

    def note_gap(self, seconds: float, wheels: Sequence[WheelChannel], tick: int) -> None:
        """The loop did not run for ``seconds`` (a stall, skipped deadlines).

        Across a gap the drive clock may have wrapped (20 bits: 1.05 s) and the drive has
        probably engaged its watchdog hold: every wheel re-primes its encoder (holding its
        last command for that tick), then resumes its controller bumplessly from that command
        (no torque jump).
        """
        if seconds > 1.5 * self.period:
            for w in wheels:
                w.resync = Resync.PRIME
            self._log.warn("gap", tick, f"loop gap of {seconds * 1e3:.1f} ms: "
                           "encoders re-primed, controllers resume bumplessly")

    def check_status(self, w: WheelChannel, status: int, tick: int) -> bool:
        """Is the drive in the state we command (enabled, no fault, no watchdog hold)?

        True if the drive reports its watchdog hold (after our commands should have reached
        it): the controller then holds still.
        """
        # A command acts at the next SYNC and the status describes the period before the
        # SYNC it answers: only after two ticks of commands must the status show them.
        if w.cmd_ticks < 2 or (status & _JUDGED) == STATUS_ENABLED:
            # too early to judge, or the common case (enabled, no fault, no watchdog hold:
            # status_problems(status) is empty) without building its list
            w.mismatch = False
            return False
        bad = status_problems(status)
        w.mismatch = bool(bad)
        if not bad:
            return False
        w.mismatch_ticks += 1
        what = f"drive {w.setup.node} not in the commanded state: {', '.join(bad)}"
        self._log.warn(f"mismatch{w.setup.node}", tick, what)
        if self.policy.drive_state == "safe_stop":
            self.safe_stop(what)
        return bool(status & STATUS_TIMEOUT)
