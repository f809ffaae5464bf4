"""The pure core: controllers, filter, encoder maths, parameters (no ``can``, no clock).

See docs/api.md."""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "COUNTS_PER_REV": ".encoder",
    "EncoderTracker": ".encoder",
    "PIDOutput": ".pid",
    "PIDParams": ".params",
    "PIDVelocityController": ".pid",
    "ParameterError": ".params",
    "RampState": ".traction",
    "TractionController": ".traction",
    "TractionOutput": ".traction",
    "TractionParams": ".params",
    "TractionState": ".traction",
    "Variant": ".params",
    "replace_validated": ".params",
    "traction_step": ".traction",
}

__all__ = [
    "COUNTS_PER_REV",
    "EncoderTracker",
    "PIDOutput",
    "PIDParams",
    "PIDVelocityController",
    "ParameterError",
    "RampState",
    "TractionController",
    "TractionOutput",
    "TractionParams",
    "TractionState",
    "Variant",
    "replace_validated",
    "traction_step",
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
