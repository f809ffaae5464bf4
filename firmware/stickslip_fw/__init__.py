"""stickslip firmware: the pure core (``stickslip_fw.core``) and its shell (``stickslip_fw.shell``).

The most used names are re-exported here; see docs/api.md."""

from __future__ import annotations

from ._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "CanAdapter": ".shell.frames",
    "Codec": ".shell.codec",
    "ControllerNode": ".node",
    "PIDParams": ".core.params",
    "PIDVelocityController": ".core.pid",
    "RampState": ".core.traction",
    "TractionController": ".core.traction",
    "TractionParams": ".core.params",
    "WheelSetup": ".node",
    "load_config": ".shell.config",
}

__all__ = [
    "CanAdapter",
    "Codec",
    "ControllerNode",
    "PIDParams",
    "PIDVelocityController",
    "RampState",
    "TractionController",
    "TractionParams",
    "WheelSetup",
    "load_config",
]


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
