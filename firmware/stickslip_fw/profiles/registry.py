"""The drive profiles by name: the one place that knows every profile (its table of names and
plug-in modules is :mod:`stickslip_fw.profilenames`, a leaf the config can import).

Light to import (the profiles' modules load on first use), so the CLI's ``--profile`` choices
come from :data:`PROFILES` without loading the profiles. Everything else asks a profile's
:class:`~stickslip_fw.profiles.plugin.ProfilePlugin` (:func:`plugin`, :func:`plugins`), never
its name.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from stickslip_fw.profilenames import DEFAULT_PROFILE, PLUGIN_MODULES, PROFILES

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig, RobotConfig
    from stickslip_fw.profiles.base import DriveProfile
    from stickslip_fw.profiles.plugin import ProfilePlugin
    from stickslip_fw.wire.frames import CanAdapter

__all__ = ["DEFAULT_PROFILE", "PROFILES", "make_profile", "plugin", "plugins", "profile_of"]


#: every drive profile's name -> the module whose ``PLUGIN`` is its tool end (the table lives
#: in the leaf :mod:`stickslip_fw.profilenames`, whose names the config's check takes too)
_PLUGINS = PLUGIN_MODULES


def plugin(name: str) -> ProfilePlugin:
    """The profile ``name``'s plug-in; ValueError (one line) for an unknown name."""
    module = _PLUGINS.get(name)
    if module is None:
        raise ValueError(f"profile: unknown drive profile {name!r} (known: "
                         f"{', '.join(PROFILES)})")
    found: ProfilePlugin = importlib.import_module(module).PLUGIN
    return found


def plugins() -> tuple[ProfilePlugin, ...]:
    """Every profile's plug-in, in :data:`PROFILES` order."""
    return tuple(plugin(n) for n in PROFILES)


def make_profile(cfg: RobotConfig, adapter: CanAdapter | None = None,
                 name: str | None = None) -> tuple[CanAdapter, DriveProfile]:
    """The CAN adapter and the drive profile ``name`` (default ``[drives] profile``).

    ``adapter`` overrides the shipped DBC when it carries the profile's frames (a native DBC
    cannot carry cia402: that profile then brings its own, ``cia402.dbc``).
    """
    return profile_of(name if name is not None else cfg.drives.profile, cfg.drives,
                      cfg.loop.period, adapter)


def profile_of(name: str, drives: DrivesConfig, period: float,
               adapter: CanAdapter | None = None) -> tuple[CanAdapter, DriveProfile]:
    """:func:`make_profile` from its parts: ``[drives]`` and the loop period [s]."""
    return plugin(name).make(drives, period, adapter)
