"""The pure core: controllers, filter, encoder maths, parameters (no ``can``, no clock).

See docs/api.md."""

from __future__ import annotations

from stickslip_fw._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "COUNTS_PER_REV": ".encoder",
    "EncoderTracker": ".encoder",
    "PIDOutput": ".pid",
    "PIDParams": ".params",
    "PIDVelocityController": ".pid",
    "ParameterError": ".params",
    "RampState": ".traction",
    "SelfcalState": ".selfcal",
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
    "SelfcalState",
    "TractionController",
    "TractionOutput",
    "TractionParams",
    "TractionState",
    "Variant",
    "replace_validated",
    "traction_step",
]


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
