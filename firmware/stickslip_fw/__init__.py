"""stickslip firmware: the pure core (``core``), the wire format (``wire``), the controller node
(``node``), drive profiles (``profiles``), the runtime (``runtime``), bus logs (``buslog``) and
the config (``config``).

The most used names are re-exported here; see docs/api.md."""

from __future__ import annotations

from stickslip_fw._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "CanAdapter": ".wire.frames",
    "Codec": ".wire.codec",
    "ControllerNode": ".node",
    "PIDParams": ".core.params",
    "PIDVelocityController": ".core.pid",
    "RampState": ".core.traction",
    "TractionController": ".core.traction",
    "TractionParams": ".core.params",
    "WheelSetup": ".node",
    "load_config": ".config",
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
