"""The drive profiles by name: the one place that knows every profile (native, cia402).

Light to import (the profiles' modules load on first use), so the CLI's ``--profile`` choices
come from :data:`PROFILES` without loading the profiles.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig, RobotConfig
    from stickslip_fw.profiles.base import DriveProfile
    from stickslip_fw.wire.frames import CanAdapter

__all__ = ["PROFILES", "make_profile", "profile_of"]


#: every drive profile's name: the registry's entry points
PROFILES = ("native", "cia402")


def make_profile(cfg: RobotConfig, adapter: CanAdapter | None = None,
                 name: str | None = None) -> tuple[CanAdapter, DriveProfile]:
    """The CAN adapter and the drive profile ``name`` (default ``[drives] profile``).

    ``adapter`` (native only) overrides the shipped DBC; the cia402 profile brings its own
    DBC (``cia402.dbc``: the CiA 402 PDOs plus the controller's own frames).
    """
    return profile_of(name if name is not None else cfg.drives.profile, cfg.drives,
                      cfg.loop.period, adapter)


def profile_of(name: str, drives: DrivesConfig, period: float,
               adapter: CanAdapter | None = None) -> tuple[CanAdapter, DriveProfile]:
    """:func:`make_profile` from its parts: ``[drives]`` and the loop period [s]."""
    if name == PROFILES[0]:
        from stickslip_fw.profiles.base import NativeProfile
        from stickslip_fw.wire.frames import CanAdapter

        ad = adapter if adapter is not None else CanAdapter()
        return ad, NativeProfile(ad)
    if name == PROFILES[1]:
        from stickslip_fw.profiles.cia402 import Cia402Profile, cia402_adapter

        # a DBC without the CiA 402 PDOs (the native default) cannot carry this profile
        ok = adapter is not None and "TPDO1_1" in adapter.codec.names()
        ad = adapter if ok and adapter is not None else cia402_adapter()
        return ad, Cia402Profile(ad.codec, drives, period)
    raise ValueError(f"profile: unknown drive profile {name!r} (known: {', '.join(PROFILES)})")
