"""stickslip simulation: plants, the drive emulator, the lockstep runner.

See docs/api.md."""

from __future__ import annotations

from stickslip_fw._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "Cia402DriveEmulatorNode": ".cia402",
    "BlockedWheel": ".wheel",
    "DriveEmulatorNode": ".emulator",
    "DriveModel": ".drive",
    "DriveParams": ".drive",
    "FrictionParams": ".friction",
    "IndependentWheels": ".plant",
    "LockstepResult": ".lockstep",
    "LockstepRunner": ".lockstep",
    "NormalForce": ".wheel",
    "PLANT_DT": ".plant",
    "Plant": ".plant",
    "QuarterVehicle": ".wheel",
    "SimClock": ".lockstep",
    "WheelMetrics": ".lockstep",
    "WheelParams": ".wheel",
    "WheelPlant": ".wheel",
    "WheelScenario": ".lockstep",
    "WheelTruth": ".plant",
    "run_wheel": ".lockstep",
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
