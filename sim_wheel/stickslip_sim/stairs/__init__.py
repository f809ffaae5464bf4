"""The robot on the stairs: geometry, wheel-stair contact, MuJoCo model, coupled plant.

``build_plant(cfg)`` is the emulator's factory for ``plant = "stairs"`` (see
:mod:`stickslip_sim.config`): the shipped robot (``data/robot.toml``) on the shipped stairs
(``data/stairs.toml``), with ``[emulator]``'s friction law, wheel inertia and damping, and
plant step.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from stickslip_sim.config import EmulatorConfig
    from stickslip_sim.stairs.robot import RobotPlant

__all__ = ["build_plant"]


def build_plant(cfg: EmulatorConfig) -> RobotPlant:
    """The robot plant for the emulator (drive nodes 1..6 on the planar model)."""
    from stickslip_sim.stairs.geometry import default_robot, default_stairs
    from stickslip_sim.stairs.robot import RobotPlant

    g = replace(default_robot(), J=cfg.wheel.J, B=cfg.wheel.B)
    return RobotPlant(g, default_stairs(), friction=cfg.friction, dt=cfg.plant_dt, sides=2)
