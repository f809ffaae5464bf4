"""Drive profiles, the master's end of a drive protocol: native (the DBC's DRIVE_* frames) and
cia402 (CiA 301 + CiA 402 cyclic synchronous torque). The drive's end lives with the drive
emulators, outside the firmware.

See docs/daemon.md."""

from __future__ import annotations

from stickslip_fw._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "BootError": ".base",
    "DriveProfile": ".base",
    "NativeProfile": ".base",
    "make_profile": ".registry",
    "profile_of": ".registry",
    "PROFILES": ".registry",
    "DEFAULT_PROFILE": ".registry",
    "plugin": ".registry",
    "plugins": ".registry",
    "ProfilePlugin": ".plugin",
    "Cia402Profile": ".cia402",
}

__all__ = [
    "DEFAULT_PROFILE",
    "PROFILES",
    "BootError",
    "Cia402Profile",
    "DriveProfile",
    "NativeProfile",
    "ProfilePlugin",
    "make_profile",
    "plugin",
    "plugins",
    "profile_of",
]


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
