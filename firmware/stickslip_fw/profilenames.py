"""The drive profiles' names and the modules of their plug-ins: the table of
:mod:`stickslip_fw.profiles.registry`, kept in a leaf so that the config's ``[drives] profile``
takes its choices from it without importing the profiles (which see the config's types: the
config never imports ``stickslip_fw.profiles``). Everything but the registry and the config
asks the registry."""

from __future__ import annotations

__all__ = ["DEFAULT_PROFILE", "PLUGIN_MODULES", "PROFILES"]

#: every drive profile's name -> the module whose ``PLUGIN`` is its tool end: the registry's
#: entry points
PLUGIN_MODULES: dict[str, str] = {"native": "stickslip_fw.profiles.native",
                                  "cia402": "stickslip_fw.profiles.cia402.plugin"}
#: every drive profile's name, the default first
PROFILES: tuple[str, ...] = tuple(PLUGIN_MODULES)
#: the profile of a config without ``[drives] profile``, and of a log that tells none
DEFAULT_PROFILE: str = PROFILES[0]
