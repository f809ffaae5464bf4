"""Lockstep climbs of the stairs: the firmware node, six emulated drives and the robot plant.

Table 3's layout: ``velocity`` runs every wheel under PID at ``v_ref`` (the baseline);
``traction`` runs the front wheels (nodes 1, 4) under PID and the middle and rear wheels
(2, 3, 5, 6) under the traction controller; ``traction-all`` runs the traction controller on
every wheel, the front ones too (the paper's front-wheel PID is itself a limit on tall
risers: issue 15). A run ends at the finish line (the rear axle past
the last riser by one wheel radius: the rear wheel on the landing), or when the body made no
forward progress for ``stuck_time`` (``stuck``), or at ``max_time`` (``timeout``); never at a
fixed time, so two controllers are compared over the same task.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from stickslip_fw.config import default_config
from stickslip_fw.core.params import PIDParams, TractionParams
from stickslip_fw.node import WheelSetup

from stickslip_sim.drives.model import DriveParams
from stickslip_sim.harness.lockstep import LockstepResult, LockstepRunner
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.climb import ClimbWatch, FinishRule
from stickslip_sim.stairs.contact import ContactLaw, law_check
from stickslip_sim.stairs.geometry import RobotGeometry, Stairs, default_robot, default_stairs
from stickslip_sim.stairs.robot import RobotPlant

__all__ = ["ROBOT_TRACE_EXTRA", "STAIRS_CONTROLLERS", "StairsResult", "StairsScenario",
           "run_stairs", "setups_for"]

Controller = Literal["traction", "velocity", "traction-all"]
STAIRS_CONTROLLERS = ("traction", "velocity", "traction-all")
#: slip_min [m/s]: the wheel's smallest |slip speed| over its contacts (the contact-law
#: check's "sliding": every contact of the wheel slides); linkage [rad]: rocker a from its
#: start angle (with body x, z, pitch it fixes the robot's pose: snapshots, animation)
ROBOT_TRACE_EXTRA = ("slip_min", "linkage")
FRONT = (1, 4)


@dataclass(frozen=True)
class StairsScenario:
    """The robot, the stairs, the contact and how a run ends."""

    geometry: RobotGeometry = field(default_factory=default_robot)
    stairs: Stairs = field(default_factory=default_stairs)
    friction: FrictionParams = field(default_factory=FrictionParams)
    law: ContactLaw = field(default_factory=ContactLaw)
    plant_dt: float = 1e-3  # [s]
    period: float = 0.01  # [s] controller tick
    sides: int = 1  # 1: drive nodes 1..3 (one side; the other is alike); 2: nodes 1..6
    stuck_time: float = 6.0  # [s] no forward progress this long -> stuck
    progress_step: float = 0.005  # [m] what counts as forward progress
    max_time: float = 120.0  # [s]
    #: [s] SYNC sample jitter: at each tick the drives sample the plant up to this late
    #: (uniform on the plant's step grid, drawn from ``seed``; 0: on time)
    jitter: float = 0.0
    seed: int = 0  # the jitter's random sequence

    def __post_init__(self) -> None:
        j = self.jitter
        if isinstance(j, bool) or not isinstance(j, float | int) or not 0.0 <= j < self.period:
            raise ValueError(f"jitter: must be in [0, period = {self.period:g}) s, got {j!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")

    def sample_offsets(self) -> Callable[[int], float] | None:
        """The jitter as ``offset(tick)`` [s] (deterministic in ``seed``), None without."""
        steps = round(self.jitter / self.plant_dt)
        if steps <= 0:
            return None
        import numpy as np

        n = math.ceil(self.max_time / self.period) + 2
        draws = np.random.default_rng(self.seed).integers(0, steps + 1, size=n)
        offs = [float(k) * self.plant_dt for k in draws]
        offs[0] = 0.0
        return lambda k: offs[k] if k < n else 0.0

    @property
    def finish_x(self) -> float:
        """[m] rear-axle x of the finish line."""
        return self.stairs.last_riser + self.geometry.r

    def finish_rule(self) -> FinishRule:
        """How a run of this scenario ends (the same rule in lockstep and in real time)."""
        return FinishRule(self.finish_x, self.stuck_time, self.progress_step, self.max_time)

    def plant(self) -> RobotPlant:
        return RobotPlant(self.geometry, self.stairs, self.friction, self.law, self.plant_dt,
                          self.sides)


@dataclass
class StairsResult:
    """A climb: the lockstep result plus robot-level figures (plant truth)."""

    controller: str
    outcome: str  # "top", "stuck" or "timeout"
    time: float  # [s] at the end of the run (arrival time when outcome is "top")
    wheels: dict[int, dict[str, float]]  # per planar wheel 1, 2, 3 (front, middle, rear)
    energy: dict[str, float]
    lockstep: LockstepResult
    columns: tuple[str, ...]
    rows: list[tuple[object, ...]]
    #: the contact's step iteration: ``redone`` steps, ``off_law`` steps left off the law
    contact: dict[str, int] = field(default_factory=dict)
    friction: FrictionParams = field(default_factory=FrictionParams)

    @property
    def top(self) -> bool:
        return self.outcome == "top"

    def totals(self) -> dict[str, float]:
        """Sums over the planar wheels (one side: multiply by 2 for the whole robot)."""
        keys = ("slip_distance", "slip_sliding", "contact_work", "motor_energy")
        return {k: sum(w[k] for w in self.wheels.values()) for k in keys}

    def law_check(self) -> dict[str, Any]:
        """:func:`.contact.law_check` of the trace (the N the friction law used)."""
        return law_check(self.columns, self.rows, self.friction)

    def summary(self) -> dict[str, Any]:
        return {"controller": self.controller, "outcome": self.outcome, "top": self.top,
                "time": self.time, "wheels": self.wheels, "totals": self.totals(),
                "energy": self.energy, "ticks": self.lockstep.ticks,
                "frames": self.lockstep.frames,
                "contact": {**self.contact, "law_check": self.law_check()}}


def setups_for(controller: Controller, nodes: tuple[int, ...], traction: TractionParams,
               pid: PIDParams, front_pid: PIDParams | None = None,
               wheel_pids: Sequence[PIDParams] | None = None) -> list[WheelSetup]:
    """Table 3's controller layout over the drive ``nodes`` (``traction-all``: every wheel
    the traction controller). ``wheel_pids``: per-wheel PIDs of the front, middle and rear
    wheel (nodes 1-3, and 4-6 alike), in place of ``pid`` / ``front_pid``."""
    if controller not in STAIRS_CONTROLLERS:
        raise ValueError(f"controller: must be one of {', '.join(STAIRS_CONTROLLERS)}, "
                         f"got {controller!r}")
    fp = front_pid if front_pid is not None else pid
    if wheel_pids is not None and len(wheel_pids) != 3:
        raise ValueError(f"wheel_pids: must be 3 (front, middle, rear), got {len(wheel_pids)}")
    out = []
    for n in nodes:
        if wheel_pids is not None:
            pid = fp = wheel_pids[(n - 1) % 3]
        if controller == "velocity":
            out.append(WheelSetup(n, "velocity", traction, pid))
        elif controller == "traction-all":
            out.append(WheelSetup(n, "traction", traction, pid))
        elif n in FRONT:
            out.append(WheelSetup(n, "velocity", traction, fp))
        else:
            out.append(WheelSetup(n, "traction", traction, pid))
    return out


def run_stairs(
    controller: Controller = "traction",
    scenario: StairsScenario | None = None,
    traction: TractionParams | None = None,
    pid: PIDParams | None = None,
    front_pid: PIDParams | None = None,
    progress: Callable[[float, float], None] | None = None,
    profile: Literal["native", "cia402"] = "native",
    wheel_pids: Sequence[PIDParams] | None = None,
) -> StairsResult:
    """One lockstep climb; ``progress(rear_x, finish_x)`` [m] every 100 ticks.

    ``profile``: the drive protocol between controller and drives (``cia402``: CANopen
    CiA 402 PDOs after a boot by SDO; torque quantised to per mille of the rated torque).

    ``traction`` / ``pid`` default to the robot's shipped controllers (the config defaults:
    the governed variant and the front-wheel PID); ``front_pid`` defaults to ``pid``;
    ``wheel_pids`` (front, middle, rear) replace both per wheel.
    """
    scn = scenario if scenario is not None else StairsScenario()
    robot = default_config()  # the robot's shipped controllers unless given
    tp = traction if traction is not None else replace(robot.traction, period=scn.period)
    pp = pid if pid is not None else replace(robot.velocity, period=scn.period,
                                             radius=scn.geometry.r)
    plant = scn.plant()
    runner = LockstepRunner(setups_for(controller, plant.nodes, tp, pp, front_pid, wheel_pids),
                            plant, DriveParams(), scn.period, profile=profile,
                            sample_offset=scn.sample_offsets())
    fin = scn.finish_x
    watch = ClimbWatch(scn.finish_rule(), plant.body()[0], plant.t)
    linkage: list[float] = []
    plant.sampled = []  # (node, slip_min) of every truth sample, in the rows' order
    ticks = 0

    def until(r: LockstepRunner) -> bool:
        nonlocal ticks
        linkage.append(plant.linkage_angle())
        x = plant.body()[0]
        ticks += 1
        if progress is not None and ticks % 100 == 0:
            progress(x, fin)
        return watch.update(plant.t, x) is not None

    res = runner.run(scn.max_time, until=until)
    nper = len(plant.nodes)
    sampled, plant.sampled = plant.sampled, None
    if [n for n, _ in sampled[:len(res.rows)]] != [row[1] for row in res.rows]:
        raise RuntimeError("trace rows and the plant's truth samples are out of step")
    rows = [(*row, sampled[i][1], linkage[i // nper]) for i, row in enumerate(res.rows)]
    wheels = {}
    for n in (1, 2, 3):
        tr = plant.truth(n)
        wheels[n] = {"slip_distance": tr.slip_distance, "slip_sliding": tr.slip_distance_sliding,
                     "contact_work": tr.contact_work, "motor_energy": tr.motor_energy,
                     "work_in": tr.work_in}
    e = plant.energy()
    energy = {"motor_work": e.motor_work, "kinetic": e.kinetic, "potential": e.potential,
              "damping": e.damping, "contact_tangential": e.contact_tangential,
              "contact_normal": e.contact_normal, "constraint": e.constraint,
              "elastic": e.elastic, "residual": e.residual}
    if progress is not None:
        progress(min(plant.body()[0], fin), fin)
    redone, off_law = plant.redone
    return StairsResult(controller, watch.outcome or "timeout", plant.t, wheels, energy, res,
                        res.columns + ROBOT_TRACE_EXTRA, rows,
                        {"redone": redone, "off_law": off_law}, scn.friction)
