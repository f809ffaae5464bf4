"""Which drive profile a bus log (or a live bus) carries, and the tools' adapter for it.

The profiles share the SYNC id (0x080, DLC 1) and the feedback / command ids (0x180+n,
0x200+n), so the ids alone do not tell. Each profile's plug-in says what does
(:meth:`~stickslip_fw.profiles.plugin.ProfilePlugin.signs`: native, 8-byte DRIVE_FEEDBACK or
a SYNC counter of 0; cia402, a 6-byte TPDO1 or a CiA 301 service only CANopen drives use,
NMT, EMCY, SDO); the first profile its frames tell is the log's. Nothing here asks a
profile's name.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import can

from stickslip_fw.config import DrivesConfig
from stickslip_fw.profiles.plugin import LogSigns, ProfilePlugin
from stickslip_fw.profiles.registry import DEFAULT_PROFILE, plugin, plugins
from stickslip_fw.wire.ds402 import TorqueScale
from stickslip_fw.wire.frames import CanAdapter, Command

__all__ = ["DETECT_FRAMES", "LogProfile", "ProfileCheck", "ProfileDetector",
           "check_log_profile", "choose_log_profile", "detect_log_profile", "detect_profile",
           "log_profile", "profile_of_adapter", "told_log_profile", "told_profile"]

#: frames read from the start of a log to tell its profile
DETECT_FRAMES = 5000


class ProfileDetector:
    """Feed frames one by one; :attr:`profile` is set once they tell (None until then)."""

    def __init__(self) -> None:
        self.profile: str | None = None
        self.frames = 0
        self._signs: list[tuple[str, LogSigns]] = [(p.name, p.signs()) for p in plugins()]

    def feed(self, msg: can.Message) -> str | None:
        """Take one frame; returns the profile once known."""
        if self.profile is not None:
            return self.profile
        self.frames += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return None
        for name, signs in self._signs:
            if signs.feed(msg):
                self.profile = name
                break
        return self.profile


def told_profile(messages: Iterable[can.Message], limit: int = DETECT_FRAMES) -> str | None:
    """The profile ``messages`` tell (the first ``limit`` are looked at), None if they do not
    (a log of controller frames only)."""
    det = ProfileDetector()
    for k, msg in enumerate(messages):
        if det.feed(msg) is not None or k + 1 >= limit:
            break
    return det.profile


def detect_profile(messages: Iterable[can.Message], limit: int = DETECT_FRAMES) -> str:
    """:func:`told_profile`, the default profile if the frames do not tell."""
    return told_profile(messages, limit) or DEFAULT_PROFILE


def told_log_profile(path: str | Path, limit: int = DETECT_FRAMES) -> str | None:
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


def detect_log_profile(path: str | Path, limit: int = DETECT_FRAMES) -> str:
    """:func:`detect_profile` of a log file; a truncated log is judged on what it holds."""
    return told_log_profile(path, limit) or DEFAULT_PROFILE


def check_log_profile(asked: str, told: str | None, where: str, what: str = "log") -> None:
    """ValueError (one line naming ``where`` and both profiles) if the frames tell a profile
    other than ``asked``: its DBC would misread them (native reads RPDOs as DRIVE_COMMAND;
    cia402 finds no TPDO1 in 8-byte feedback). ``what``: "log", or "bus" for live frames."""
    if told is not None and asked != told:
        fix = "or leave it out" if what == "log" else "for these drives"
        raise ValueError(f"{where}: a {told} {what} ({plugin(told).evidence}); --profile "
                         f"{asked} would misread it (use --profile {told} {fix})")


class ProfileCheck:
    """Live frames against the profile ``asked``: :meth:`feed` them one by one; once they tell
    another profile, :attr:`problem` is the one line saying so (:func:`check_log_profile`)."""

    def __init__(self, asked: str, where: str = "the bus") -> None:
        self.asked = asked
        self.where = where
        self.problem: str | None = None
        self._det = ProfileDetector()

    def feed(self, msg: can.Message) -> bool:
        """Take one frame; True once the frames told another profile than the one asked."""
        if self.problem is None and self._det.profile is None:
            try:
                check_log_profile(self.asked, self._det.feed(msg), self.where, "bus")
            except ValueError as exc:
                self.problem = str(exc)
        return self.problem is not None


def profile_of_adapter(adapter: CanAdapter) -> str:
    """The profile whose frames ``adapter``'s DBC carries (the first; the default if none)."""
    return next((p.name for p in plugins() if p.adapter(adapter) is adapter), DEFAULT_PROFILE)


@dataclass(frozen=True)
class LogProfile:
    """A log's profile, the adapter to read it with, and the per-mille torque scale of its
    commands (per mille of the motor rated torque -> Nm at the wheel; None: they carry Nm)."""

    name: str
    adapter: CanAdapter
    scale: TorqueScale | None

    @property
    def plugin(self) -> ProfilePlugin:
        """The profile's plug-in."""
        return plugin(self.name)

    def torque_nm(self, per_mille: float) -> float:
        """Target torque [per mille] -> [Nm] at the wheel (a per-mille profile only)."""
        if self.scale is None:
            raise ValueError(f"torque_nm: the {self.name} profile carries Nm")
        return float(per_mille) * self.scale.wheel_per_mille

    def command_reader(self) -> Callable[[can.Message], Command]:
        """Command frame of this profile -> Command [Nm at the wheel]."""
        return self.plugin.command_reader(self.adapter, self.scale)


def log_profile(name: str, drives: DrivesConfig | None = None,
                adapter: CanAdapter | None = None) -> LogProfile:
    """The tools' view of profile ``name``: its DBC (``adapter`` when it carries the profile,
    e.g. the root's ``--dbc``; else the shipped one) and the torque scale of ``drives``
    (default ``[drives]``), as the daemon uses until a boot reads the drives."""
    pl = plugin(name)
    return LogProfile(pl.name, pl.adapter(adapter),
                      pl.torque_scale(drives if drives is not None else DrivesConfig()))


def choose_log_profile(path: str | Path | None, asked: str | None,
                       drives: DrivesConfig | None = None,
                       adapter: CanAdapter | None = None) -> LogProfile:
    """The tools' profile for the log ``path``: ``asked`` (``--profile``) or, if None, the one
    :func:`detect_log_profile` tells (the default for no file). A profile asked of a log whose
    frames tell another (:func:`check_log_profile`) is a one-line ValueError: its DBC would
    misread them. (Any profile asked of a log that tells nothing is allowed.)"""
    detected = told_log_profile(path) if path is not None and Path(path).is_file() else None
    name = asked if asked is not None else (detected or DEFAULT_PROFILE)
    check_log_profile(name, detected, Path(str(path)).name)
    return log_profile(name, drives, adapter)
