"""The robot on the stairs: geometry, wheel-stair contact, MuJoCo model, coupled plant.

``build_plant(cfg)`` is the emulator's factory for ``plant = "stairs"`` (see
:mod:`stickslip_sim.config`): the shipped robot (``data/robot.toml``) on the shipped stairs
(``data/stairs.toml``), with ``[emulator]``'s friction law, wheel inertia and damping. Its
step is its own, the contact's converged one (:data:`~.contact.PLANT_DT`, 0.5 ms at eq. 17's
damping; docs/robot.md), unless ``[emulator] plant_dt`` sets one (:func:`plant_step`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from stickslip_sim.config import EmulatorConfig
    from stickslip_sim.stairs.robot import RobotPlant

__all__ = ["build_plant", "plant_step"]


def plant_step(cfg: EmulatorConfig) -> float:
    """[s] the stairs plant's step for ``cfg``: ``[emulator] plant_dt`` if set, else the
    contact's converged step (:data:`~.contact.PLANT_DT`)."""
    from stickslip_sim.stairs.contact import PLANT_DT

    return cfg.step(PLANT_DT)


def build_plant(cfg: EmulatorConfig) -> RobotPlant:
    """The robot plant for the emulator (drive nodes 1..6 on the planar model)."""
    from stickslip_sim.stairs.geometry import default_robot, default_stairs
    from stickslip_sim.stairs.robot import RobotPlant

    g = replace(default_robot(), J=cfg.wheel.J, B=cfg.wheel.B)
    return RobotPlant(g, default_stairs(), friction=cfg.friction, dt=plant_step(cfg),
                      sides=2)
