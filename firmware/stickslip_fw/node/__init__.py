"""The controller node (:class:`ControllerNode`: the tick) and its parts: the wheels' setups
and channels, frame intake, supervision, tuning, rejects and telemetry. No clock, no bus.

Names are imported on first use (PEP 562), so the config can take the plain setup types
(``stickslip_fw.node.setup``) without importing the node."""

from __future__ import annotations

from stickslip_fw._exports import lazy_exports

#: public name -> the module that defines it
_EXPORTS: dict[str, str] = {
    "ControllerKind": ".setup",
    "ControllerNode": ".node",
    "IntegrityPolicy": ".setup",
    "PID_TUNABLE": ".tuning",
    "REJECTS_EVERY": ".rejects",
    "REJECT_GROUPS": ".rejects",
    "REJECT_REASONS": ".rejects",
    "RateLimitedLog": ".rejects",
    "Reaction": ".setup",
    "Rejects": ".rejects",
    "Resync": ".channel",
    "SafeAction": ".setup",
    "TRACTION_TUNABLE": ".tuning",
    "TUNE_FIELDS": ".tuning",
    "TickTiming": ".telemetry",
    "TuningPolicy": ".setup",
    "TuningService": ".tuning",
    "WheelChannel": ".channel",
    "WheelRecord": ".setup",
    "WheelSetup": ".setup",
    "tune_field": ".tuning",
}

__all__ = [
    "PID_TUNABLE",
    "REJECTS_EVERY",
    "REJECT_GROUPS",
    "REJECT_REASONS",
    "TRACTION_TUNABLE",
    "TUNE_FIELDS",
    "ControllerKind",
    "ControllerNode",
    "IntegrityPolicy",
    "RateLimitedLog",
    "Reaction",
    "Rejects",
    "Resync",
    "SafeAction",
    "TickTiming",
    "TuningPolicy",
    "TuningService",
    "WheelChannel",
    "WheelRecord",
    "WheelSetup",
    "tune_field",
]


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
