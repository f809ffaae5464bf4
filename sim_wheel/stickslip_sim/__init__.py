"""stickslip simulation: plants (``plants``, the robot on the stairs in ``stairs``), the drive
side of each protocol (``drives``) and the harnesses (``harness``: lockstep, real time, faults,
soak).

See docs/api.md."""

from __future__ import annotations

from stickslip_fw._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "Cia402DriveEmulatorNode": ".drives.cia402",
    "BlockedWheel": ".plants.wheel",
    "DriveEmulatorNode": ".drives.native",
    "DriveModel": ".drives.model",
    "DriveParams": ".drives.model",
    "FrictionParams": ".plants.friction",
    "IndependentWheels": ".plants.base",
    "LockstepResult": ".harness.lockstep",
    "LockstepRunner": ".harness.lockstep",
    "NormalForce": ".plants.wheel",
    "PLANT_DT": ".plants.base",
    "Plant": ".plants.base",
    "QuarterVehicle": ".plants.wheel",
    "SimClock": ".harness.lockstep",
    "WheelMetrics": ".harness.lockstep",
    "WheelParams": ".plants.wheel",
    "WheelPlant": ".plants.wheel",
    "WheelScenario": ".harness.lockstep",
    "WheelTruth": ".plants.base",
    "run_wheel": ".harness.lockstep",
}

__all__ = [
    "PLANT_DT",
    "BlockedWheel",
    "Cia402DriveEmulatorNode",
    "DriveEmulatorNode",
    "DriveModel",
    "DriveParams",
    "FrictionParams",
    "IndependentWheels",
    "LockstepResult",
    "LockstepRunner",
    "NormalForce",
    "Plant",
    "QuarterVehicle",
    "SimClock",
    "WheelMetrics",
    "WheelParams",
    "WheelPlant",
    "WheelScenario",
    "WheelTruth",
    "run_wheel",
]


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
