"""The shell around the core: DBC codec, frame adapter, drive profiles, config, bus, daemon
(the controller node is :mod:`stickslip_fw.node`).

See docs/api.md."""

from __future__ import annotations

from .._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "BootError": ".profile",
    "Cia402Profile": ".cia402",
    "DriveProfile": ".profile",
    "NativeProfile": ".profile",
    "make_profile": ".profile",
    "BusUnavailable": ".bus",
    "CanAdapter": ".frames",
    "Codec": ".codec",
    "CodecError": ".codec",
    "Command": ".frames",
    "ConfigError": ".config",
    "Daemon": ".daemon",
    "Feedback": ".frames",
    "FrameCodec": ".codec",
    "FrameError": ".frames",
    "RobotConfig": ".config",
    "Sync": ".frames",
    "Telemetry": ".frames",
    "default_config": ".config",
    "load_config": ".config",
    "open_bus": ".bus",
    "read_trace": ".trace",
    "wheel_setups": ".config",
    "write_trace": ".trace",
}

__all__ = [
    "BootError",
    "BusUnavailable",
    "CanAdapter",
    "Cia402Profile",
    "Codec",
    "CodecError",
    "Command",
    "ConfigError",
    "Daemon",
    "DriveProfile",
    "Feedback",
    "FrameCodec",
    "FrameError",
    "NativeProfile",
    "RobotConfig",
    "Sync",
    "Telemetry",
    "default_config",
    "load_config",
    "make_profile",
    "open_bus",
    "read_trace",
    "wheel_setups",
    "write_trace",
]


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
