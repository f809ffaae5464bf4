"""The shell around the core: DBC codec, frame adapter, controller node, config, bus, daemon.

See docs/api.md."""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "BusUnavailable": ".bus",
    "CanAdapter": ".frames",
    "Codec": ".codec",
    "CodecError": ".codec",
    "Command": ".frames",
    "ConfigError": ".config",
    "ControllerNode": ".node",
    "Daemon": ".daemon",
    "Feedback": ".frames",
    "FrameCodec": ".codec",
    "FrameError": ".frames",
    "RobotConfig": ".config",
    "Sync": ".frames",
    "Telemetry": ".frames",
    "WheelRecord": ".node",
    "WheelSetup": ".node",
    "default_config": ".config",
    "load_config": ".config",
    "open_bus": ".bus",
    "read_trace": ".trace",
    "wheel_setups": ".config",
    "write_trace": ".trace",
}

__all__ = [
    "BusUnavailable",
    "CanAdapter",
    "Codec",
    "CodecError",
    "Command",
    "ConfigError",
    "ControllerNode",
    "Daemon",
    "Feedback",
    "FrameCodec",
    "FrameError",
    "RobotConfig",
    "Sync",
    "Telemetry",
    "WheelRecord",
    "WheelSetup",
    "default_config",
    "load_config",
    "open_bus",
    "read_trace",
    "wheel_setups",
    "write_trace",
]


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(mod, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
