"""A single wheel under a cart, on a floor, with the robot's contact engine: the test rig.

The same contact code as the robot (:class:`.multibody.MultibodyWheels`), so the simple cases
check the robot's contact: a wheel on a flat floor sticks below mu_s N and slides at mu_k N
above it; a torque ramp against a blocked wheel breaks away at mu_s N r.
"""

from __future__ import annotations

from dataclasses import replace

from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.contact import ContactLaw, StairFeatures
from stickslip_sim.stairs.geometry import RobotGeometry, Stairs
from stickslip_sim.stairs.mjcf import build_rig_mjcf
from stickslip_sim.stairs.multibody import MultibodyWheels, _Wheel

__all__ = ["WheelRig"]


class WheelRig(MultibodyWheels):
    """One wheel (geometry's r, J, B, wheel_mass) under a cart of ``load_mass`` [kg]."""

    def __init__(self, load_mass: float = 8.0, blocked: bool = False,
                 friction: FrictionParams | None = None, law: ContactLaw | None = None,
                 geometry: RobotGeometry | None = None, dt: float = 1e-3,
                 settle: float = 0.3, compiled: bool | None = None) -> None:
        g = geometry if geometry is not None else RobotGeometry()
        floor = Stairs(first_riser=1e3, rise=0.05, run=1.0, steps=1, landing=1.0, approach=1e3)
        super().__init__(build_rig_mjcf(g, load_mass, blocked, dt), ("w",), "cart",
                         StairFeatures(floor), g.r, g.B,
                         friction if friction is not None else FrictionParams(),
                         law if law is not None else ContactLaw())
        self.weight = (load_mass + g.wheel_mass) * 9.81  # [N] what the floor carries at rest
        self._setup_fast(compiled)
        for _ in range(round(settle / self.dt)):
            self._step_planar([0.0])
        self.reset_accounts()

    def step(self, tau: float) -> None:
        """One ``dt`` with wheel torque ``tau`` [Nm]."""
        self._step_planar([tau])

    @property
    def omega(self) -> float:
        """[rad/s] wheel rate."""
        return float(self.data.qvel[self._wheels[0].dof])

    @property
    def wheel(self) -> _Wheel:
        return self._wheels[0]


__all__ += ["replace"]
