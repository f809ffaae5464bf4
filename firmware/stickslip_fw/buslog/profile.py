"""Which drive profile a bus log (or a live bus) carries, and the tools' adapter for it.

Native and cia402 share the SYNC id (0x080, DLC 1) and the feedback / command ids (0x180+n,
0x200+n), so the ids alone do not tell. What does: the feedback's length (DRIVE_FEEDBACK 8
bytes, TPDO1 6), a CiA 301 service only CANopen drives use (NMT 0x000, EMCY 0x081..0x0FF, SDO
0x581..0x67F), a heartbeat 0x701..0x77F carrying a CiA NMT state (0, 4, 5, 127) beside those,
and a SYNC counter of 0 (the CiA counter runs 1..240; the native one 0..255).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import can

from stickslip_fw.config import DrivesConfig
from stickslip_fw.profiles.cia402 import default_torque_scale
from stickslip_fw.profiles.registry import PROFILES
from stickslip_fw.wire.ds402 import TorqueScale
from stickslip_fw.wire.frames import CanAdapter

__all__ = ["DETECT_FRAMES", "LogProfile", "ProfileDetector", "check_log_profile",
           "choose_log_profile", "detect_log_profile", "detect_profile", "log_profile",
           "told_log_profile", "told_profile"]

ProfileName = Literal["native", "cia402"]

#: frames read from the start of a log to tell its profile
DETECT_FRAMES = 5000


class ProfileDetector:
    """Feed frames one by one; :attr:`profile` is set once they tell (None until then)."""

    def __init__(self) -> None:
        self.profile: ProfileName | None = None
        self.frames = 0
        self._native_hints = 0

    def feed(self, msg: can.Message) -> ProfileName | None:
        """Take one frame; returns the profile once known."""
        if self.profile is not None:
            return self.profile
        self.frames += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return None
        fid, n = msg.arbitration_id, len(msg.data)
        if 0x181 <= fid <= 0x1FF:  # DRIVE_FEEDBACK (8) or TPDO1 (6)
            if n == 6:
                self.profile = "cia402"
            elif n == 8:
                self._native_hints += 1
                if self._native_hints >= 3:
                    self.profile = "native"
        elif (fid == 0x000 and n == 2) or 0x081 <= fid <= 0x0FF or 0x581 <= fid <= 0x67F:
            self.profile = "cia402"
        elif fid == 0x080 and n == 1 and msg.data[0] == 0 and self._native_hints:
            self.profile = "native"  # SYNC counter 0: never a CiA 301 counter
        return self.profile


def told_profile(messages: Iterable[can.Message], limit: int = DETECT_FRAMES
                 ) -> ProfileName | None:
    """The profile ``messages`` tell (the first ``limit`` are looked at), None if they do not
    (a log of controller frames only)."""
    det = ProfileDetector()
    for k, msg in enumerate(messages):
        if det.feed(msg) is not None or k + 1 >= limit:
            break
    return det.profile


def detect_profile(messages: Iterable[can.Message], limit: int = DETECT_FRAMES
                   ) -> ProfileName:
    """:func:`told_profile`, native if the frames do not tell."""
    return told_profile(messages, limit) or "native"


def told_log_profile(path: str | Path, limit: int = DETECT_FRAMES) -> ProfileName | None:
    """:func:`told_profile` of a log file; a truncated log is judged on what it holds."""
    from stickslip_fw.buslog.logio import LogTruncatedError, iter_log

    seen: list[can.Message] = []
    try:
        for msg in iter_log(path):
            seen.append(msg)
            if len(seen) >= limit:
                break
    except LogTruncatedError:
        pass
    return told_profile(seen, limit)


def detect_log_profile(path: str | Path, limit: int = DETECT_FRAMES) -> ProfileName:
    """:func:`detect_profile` of a log file; a truncated log is judged on what it holds."""
    return told_log_profile(path, limit) or "native"


#: what tells each profile in a log (for the one-line error of a wrong --profile)
_EVIDENCE = {"cia402": "CANopen frames", "native": "8-byte DRIVE_FEEDBACK frames"}


def check_log_profile(asked: str, told: str | None, where: str) -> None:
    """ValueError (one line naming ``where`` and both profiles) if the frames tell a profile
    other than ``asked``: its DBC would misread them (native reads RPDOs as DRIVE_COMMAND;
    cia402 finds no TPDO1 in 8-byte feedback)."""
    if told is not None and asked != told:
        raise ValueError(f"{where}: a {told} log ({_EVIDENCE[told]}); --profile {asked} "
                         f"would misread it (use --profile {told} or leave it out)")


@dataclass(frozen=True)
class LogProfile:
    """A log's profile, the adapter to read it with, and (cia402) the per-mille torque
    scale: per mille of the motor rated torque -> Nm at the wheel."""

    name: ProfileName
    adapter: CanAdapter
    scale: TorqueScale | None

    def torque_nm(self, per_mille: float) -> float:
        """Target torque [per mille] -> [Nm] at the wheel (cia402 only)."""
        if self.scale is None:
            raise ValueError("torque_nm: the native profile carries Nm")
        return float(per_mille) * self.scale.wheel_per_mille


def log_profile(name: str, drives: DrivesConfig | None = None,
                adapter: CanAdapter | None = None) -> LogProfile:
    """The tools' view of profile ``name``: its DBC (``adapter`` when it carries the profile,
    e.g. the root's ``--dbc``; else the shipped one) and the torque scale of ``drives``
    (default ``[drives]``), as the daemon uses until a boot reads the drives."""
    if name not in PROFILES:
        raise ValueError(f"profile: unknown drive profile {name!r} (known: "
                         f"{', '.join(PROFILES)})")
    from stickslip_fw.profiles.cia402 import cia402_adapter

    if name == "native":
        ok = adapter is not None and "DRIVE_FEEDBACK_1" in adapter.codec.names()
        return LogProfile("native", adapter if ok and adapter is not None else CanAdapter(),
                          None)
    ok = adapter is not None and "TPDO1_1" in adapter.codec.names()
    cfg = drives if drives is not None else DrivesConfig(profile="cia402")
    return LogProfile("cia402", adapter if ok and adapter is not None else cia402_adapter(),
                      default_torque_scale(cfg))


def choose_log_profile(path: str | Path | None, asked: str | None,
                       drives: DrivesConfig | None = None,
                       adapter: CanAdapter | None = None) -> LogProfile:
    """The tools' profile for the log ``path``: ``asked`` (``--profile``) or, if None, the one
    :func:`detect_log_profile` tells (native for no file). ``native`` asked of a log that is
    told to be cia402 (its frames say so: 6-byte TPDOs, SDO, EMCY) is a one-line ValueError:
    the native DBC would misread its RPDOs as DRIVE_COMMAND. (cia402 asked of a log that tells
    nothing is allowed: the detector's fallback is native.) Likewise ``cia402`` asked of a log
    told to be native."""
    detected = told_log_profile(path) if path is not None and Path(path).is_file() else None
    name = asked if asked is not None else (detected or "native")
    check_log_profile(name, detected, Path(str(path)).name)
    return log_profile(name, drives, adapter)
