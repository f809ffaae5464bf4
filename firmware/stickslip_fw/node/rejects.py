"""Rejected frames: the reasons, their counters, the rate-limited log, the CTRL_REJECTS groups."""

from __future__ import annotations

import logging
from collections.abc import Callable

__all__ = ["REJECTS_EVERY", "REJECT_GROUPS", "REJECT_REASONS", "RateLimitedLog", "Rejects"]

#: Every reason a received frame (or a tuning request) is rejected, as counted in
#: ``ControllerNode.rejected``, the exit summary and (grouped) CTRL_REJECTS.
REJECT_REASONS = (
    "malformed",  # our id, payload does not decode (DLC, non-finite float, bad fields)
    "unknown",  # id the DBC does not define, extended or remote frame
    "error_frame",  # CAN error frame
    "late_feedback",  # answer to an older SYNC, or after the collect phase
    "early_feedback",  # answer to a SYNC not sent yet, or received before this SYNC
    "duplicate_feedback",  # a second answer from one drive in one tick (a foreign sender)
    "foreign_sync",  # SYNC from another sender (a second controller)
    "foreign_command",  # DRIVE_COMMAND from another sender
    "foreign_other",  # telemetry, status or tuning response from another sender
    "foreign_nmt",  # NMT command from another node (the drives' NMT master is us)
    "foreign_sdo",  # SDO request to a drive from another node
    "foreign_rpdo",  # a frame on a drive's other RPDO ids (2..4) from another node
    "bad_statusword",  # a drive's statusword that matches no CiA 402 state
    "tune_disabled",  # tuning request while tuning is disabled
    "tune_rate_limited",  # tuning request above the rate limit (no answer)
    "internal",  # an exception caught while handling a frame or computing a tick
)
#: REJECT_REASONS -> the CTRL_REJECTS signal that counts it
REJECT_GROUPS = {
    "malformed": "malformed", "unknown": "unknown", "error_frame": "error_frames",
    "late_feedback": "feedback", "early_feedback": "feedback", "duplicate_feedback": "feedback",
    "foreign_sync": "foreign", "foreign_command": "foreign", "foreign_other": "foreign",
    "foreign_nmt": "foreign", "foreign_sdo": "foreign", "foreign_rpdo": "foreign",
    "bad_statusword": "malformed",
    "tune_disabled": "tuning", "tune_rate_limited": "tuning", "internal": "bus_errors",
}
REJECTS_EVERY = 10  # ticks between CTRL_REJECTS frames


class RateLimitedLog:
    """Log a repeated condition at most once per ``interval`` ticks, with a count."""

    def __init__(self, logger: logging.Logger, interval_ticks: int = 100) -> None:
        self.logger = logger
        self.interval = interval_ticks
        self._last: dict[str, int] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, key: str, tick: int, msg: str) -> None:
        last = self._last.get(key)
        if last is None or tick - last >= self.interval:
            n = self._suppressed.pop(key, 0)
            self.logger.warning("%s%s", msg, f" (+{n} suppressed)" if n else "")
            self._last[key] = tick
        else:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1


class Rejects:
    """Counts rejections by reason (``counts``) and logs each, rate-limited per reason;
    ``listeners`` (e.g. the fault matrix) are told ``(tick, reason)`` of each."""

    def __init__(self, log: RateLimitedLog) -> None:
        self.counts = dict.fromkeys(REJECT_REASONS, 0)
        self.log = log
        self.listeners: list[Callable[[int, str], None]] = []

    def __call__(self, reason: str, tick: int, msg: str) -> None:
        self.counts[reason] += 1
        for fn in self.listeners:
            fn(tick, reason)
        self.log.warn(reason, tick, f"rejected ({reason}): {msg}")

    @property
    def dropped(self) -> int:
        """Malformed + unknown + error frames dropped so far."""
        c = self.counts
        return c["malformed"] + c["unknown"] + c["error_frame"]

    def grouped(self, bus_errors: int) -> dict[str, int]:
        """The counters summed per CTRL_REJECTS signal, with the bus errors in theirs."""
        g = dict.fromkeys(("malformed", "unknown", "error_frames", "feedback", "foreign",
                           "tuning", "bus_errors"), 0)
        for k, v in self.counts.items():
            g[REJECT_GROUPS[k]] += v
        g["bus_errors"] += bus_errors
        return g
