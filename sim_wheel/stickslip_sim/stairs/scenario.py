"""Lockstep climbs of the stairs: the firmware node, six emulated drives and the robot plant.

Table 3's layout: ``velocity`` runs every wheel under PID at ``v_ref`` (the baseline);
``traction`` runs the front wheels (nodes 1, 4) under PID and the middle and rear wheels
(2, 3, 5, 6) under the traction controller; ``traction-all`` runs the traction controller on
every wheel, the front ones too (the paper's front-wheel PID is itself a limit on tall
risers: issue 15). A run ends at the finish line (the rear axle past
the last riser by one wheel radius: the rear wheel on the landing), or when for ``stuck_time``
the body made no forward progress and no wheel gained height (``stuck``: :mod:`.climb`), or at
``max_time`` (``timeout``); never at a fixed time, so two controllers are compared over the
same task.

``model``: ``planar`` (the reference: one side, :class:`.robot.RobotPlant`) or ``3d`` (both
sides, :class:`.robot3d.Robot3DPlant`: each side on its own stairs and friction, drive nodes 1..6
each on its own wheel; ``stairs``/``friction`` are the left side's, ``right_stairs``/
``right_friction`` the right side's, None: as the left).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from stickslip_fw.config import default_config
from stickslip_fw.core.params import PIDParams, TractionParams
from stickslip_fw.node import WheelSetup
from stickslip_fw.profiles.registry import DEFAULT_PROFILE

from stickslip_sim.drives.model import DriveParams
from stickslip_sim.harness.lockstep import (
    LOCKSTEP_PATHS,
    LockstepPath,
    LockstepResult,
    LockstepRunner,
)
from stickslip_sim.plants.climb import STUCK_TIME, ClimbWatch, FinishRule
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.contact import PLANT_DT, ContactLaw, law_check
from stickslip_sim.stairs.geometry import RobotGeometry, Stairs, default_robot, default_stairs
from stickslip_sim.stairs.robot import RobotPlant
from stickslip_sim.stairs.robot3d import Robot3DPlant

__all__ = ["ROBOT3D_TRACE_EXTRA", "ROBOT_TRACE_EXTRA", "STAIRS_CONTROLLERS", "STAIRS_MODELS",
           "StairsResult", "StairsScenario", "run_stairs", "setups_for"]

Controller = Literal["traction", "velocity", "traction-all"]
STAIRS_CONTROLLERS = ("traction", "velocity", "traction-all")
Model = Literal["planar", "3d"]
STAIRS_MODELS = ("planar", "3d")
#: slip_min [m/s]: the wheel's smallest |slip speed| over its contacts (the contact-law
#: check's "sliding": every contact of the wheel slides); linkage [rad]: rocker a from its
#: start angle (with body x, z, pitch it fixes the robot's pose: snapshots, animation)
ROBOT_TRACE_EXTRA = ("slip_min", "linkage")
#: 3d only, after those: roll [rad] of the chassis (left side up +); linkage is the left side's
ROBOT3D_TRACE_EXTRA = ("roll",)
FRONT = (1, 4)


@dataclass(frozen=True)
class StairsScenario:
    """The robot, the stairs, the contact and how a run ends."""

    geometry: RobotGeometry = field(default_factory=default_robot)
    stairs: Stairs = field(default_factory=default_stairs)
    friction: FrictionParams = field(default_factory=FrictionParams)
    law: ContactLaw = field(default_factory=ContactLaw)
    plant_dt: float = PLANT_DT  # [s] the converged default (docs/robot.md)
    period: float = 0.01  # [s] controller tick
    sides: int = 1  # 1: drive nodes 1..3 (one side; the other is alike); 2: nodes 1..6
    #: [s] no progress of the chassis and no wheel gaining height this long -> stuck
    stuck_time: float = STUCK_TIME
    progress_step: float = 0.005  # [m] what counts as progress (forward, or up)
    max_time: float = 120.0  # [s]
    #: [s] SYNC sample jitter: at each tick the drives sample the plant up to this late
    #: (uniform on the plant's step grid, drawn from ``seed``; 0: on time)
    jitter: float = 0.0
    seed: int = 0  # the jitter's random sequence
    #: planar: one side (the reference); 3d: both sides, each on its own stairs and friction
    #: (``sides`` is then ignored: nodes 1..6 each drive their own wheel)
    model: Model = "planar"
    right_stairs: Stairs | None = None  # 3d: the right side's stairs (None: ``stairs``)
    right_friction: FrictionParams | None = None  # 3d: the right side's (None: ``friction``)

    def __post_init__(self) -> None:
        j = self.jitter
        if isinstance(j, bool) or not isinstance(j, float | int) or not 0.0 <= j < self.period:
            raise ValueError(f"jitter: must be in [0, period = {self.period:g}) s, got {j!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if self.model not in STAIRS_MODELS:
            raise ValueError(f"model: must be one of {', '.join(STAIRS_MODELS)}, "
                             f"got {self.model!r}")
        if self.model == "planar" and (self.right_stairs is not None
                                       or self.right_friction is not None):
            raise ValueError("right_stairs, right_friction: need model = '3d'")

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
    def right(self) -> tuple[Stairs, FrictionParams]:
        """The right side's stairs and friction (3d; the left's unless given)."""
        return (self.right_stairs if self.right_stairs is not None else self.stairs,
                self.right_friction if self.right_friction is not None else self.friction)

    @property
    def finish_x(self) -> float:
        """[m] rear-axle x of the finish line (3d: past both sides' last risers)."""
        if self.model == "3d":
            return max(self.stairs.last_riser, self.right[0].last_riser) + self.geometry.r
        return self.stairs.last_riser + self.geometry.r

    def finish_rule(self) -> FinishRule:
        """How a run of this scenario ends (the same rule in lockstep and in real time)."""
        return FinishRule(self.finish_x, self.stuck_time, self.progress_step, self.max_time)

    def plant(self) -> RobotPlant:
        if self.model == "3d":
            rs, rf = self.right
            return Robot3DPlant(self.geometry, self.stairs, rs, self.friction, rf, self.law,
                                self.plant_dt)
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
    #: 3d only: the right side's friction (the trace's rows of nodes 4..6 are checked with it)
    right_friction: FrictionParams | None = None
    #: 3d only: per side totals, roll and the held yaw moment (see :func:`run_stairs`)
    three_d: dict[str, Any] | None = None
    #: with ``run_stairs(record=True)``: the MJCF the plant ran (its text, as compiled) and
    #: the trajectory, one ``qpos`` row per controller tick, in the model's qpos order
    #: (ticks x nq; row k: the state at the end of tick k, t = (k + 1) period after the start)
    mjcf: str | None = None
    qpos: Any = None

    @property
    def top(self) -> bool:
        return self.outcome == "top"

    def totals(self) -> dict[str, float]:
        """Sums over the wheels: planar, one side (multiply by 2 for the whole robot); 3d, all
        six (the whole robot)."""
        keys = ("slip_distance", "slip_sliding", "contact_work", "motor_energy")
        return {k: sum(w[k] for w in self.wheels.values()) for k in keys}

    def law_check(self) -> dict[str, Any]:
        """:func:`.contact.law_check` of the trace (the N the friction law used); 3d: each
        side's rows with its friction, the counts summed, the worst cases the larger."""
        if self.right_friction is None:
            return law_check(self.columns, self.rows, self.friction)
        iw = self.columns.index("wheel")
        parts = [law_check(self.columns, [r for r in self.rows if (int(str(r[iw])) > 3) == right],
                           fp)
                 for right, fp in ((False, self.friction), (True, self.right_friction))]
        out: dict[str, Any] = dict(parts[0])
        for k in ("contact_rows", "sliding_rows", "sliding_off", "over_mu_s"):
            out[k] = parts[0][k] + parts[1][k]
        for k in ("worst_sliding", "max_mu_s_ratio"):
            out[k] = max(parts[0][k], parts[1][k])
        out["passed"] = parts[0]["passed"] and parts[1]["passed"]
        return out

    def summary(self) -> dict[str, Any]:
        out = {"controller": self.controller, "outcome": self.outcome, "top": self.top,
               "time": self.time, "wheels": self.wheels, "totals": self.totals(),
               "energy": self.energy, "ticks": self.lockstep.ticks,
               "frames": self.lockstep.frames,
               "contact": {**self.contact, "law_check": self.law_check()}}
        if self.three_d is not None:
            out["model"] = "3d"
            out["three_d"] = self.three_d
        return out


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
    profile: str = DEFAULT_PROFILE,
    wheel_pids: Sequence[PIDParams] | None = None,
    path: LockstepPath = "frames",
    record: bool = False,
) -> StairsResult:
    """One lockstep climb; ``progress(rear_x, finish_x)`` [m] every 100 ticks; ``record``:
    keep the model (MJCF text) and the trajectory (one qpos row per tick) in the result.

    ``profile``: the drive protocol between controller and drives (``cia402``: CANopen
    CiA 402 PDOs after a boot by SDO; torque quantised to per mille of the rated torque).
    ``path``: ``"frames"`` (every frame through the DBC on the in-process bus; the default)
    or ``"core"`` (the same node and drives without frames, native profile only: the same
    result to the last bit, faster; what batch climbs use).

    ``traction`` / ``pid`` default to the robot's shipped controllers (the config defaults:
    the governed variant and the front-wheel PID) on this robot's wheel radius (both set
    points 60 mm/s at the wheel's surface); ``front_pid`` defaults to ``pid``;
    ``wheel_pids`` (front, middle, rear) replace both per wheel.
    """
    scn = scenario if scenario is not None else StairsScenario()
    robot = default_config()  # the robot's shipped controllers unless given
    tp = traction if traction is not None else replace(robot.traction, period=scn.period,
                                                       radius=scn.geometry.r)
    pp = pid if pid is not None else replace(robot.velocity, period=scn.period,
                                             radius=scn.geometry.r)
    if path not in LOCKSTEP_PATHS:
        raise ValueError(f"path: must be one of {', '.join(LOCKSTEP_PATHS)}, got {path!r}")
    plant = scn.plant()
    runner = LockstepRunner(setups_for(controller, plant.nodes, tp, pp, front_pid, wheel_pids),
                            plant, DriveParams(), scn.period, profile=profile,
                            sample_offset=scn.sample_offsets(), frames=path == "frames")
    fin = scn.finish_x
    watch = ClimbWatch(scn.finish_rule(), plant.body()[0], plant.t, plant.wheel_heights())
    linkage: list[float] = []
    p3 = plant if isinstance(plant, Robot3DPlant) else None
    roll: list[float] = []
    roll_peak = 0.0
    plant.sampled = []  # (node, slip_min) of every truth sample, in the rows' order
    ticks = 0
    qs: list[Any] = []
    qpos = plant.data.qpos

    def until(r: LockstepRunner) -> bool:
        nonlocal ticks, roll_peak
        linkage.append(plant.linkage_angle())
        if record:
            qs.append(qpos.copy())
        if p3 is not None:
            roll.append(p3.roll())
            roll_peak = max(roll_peak, abs(roll[-1]))
        x = plant.body()[0]
        ticks += 1
        if progress is not None and ticks % 100 == 0:
            progress(x, fin)
        return watch.update(plant.t, x, plant.wheel_heights()) is not None

    res = runner.run(scn.max_time, until=until)
    nper = len(plant.nodes)
    sampled, plant.sampled = plant.sampled, None
    if len(sampled) < len(res.rows) or any(
            s[0] != row[1] for s, row in zip(sampled, res.rows, strict=False)):
        raise RuntimeError("trace rows and the plant's truth samples are out of step")
    if p3 is None:  # linkage[i // nper] (and roll) row by row
        per_row: Any = ((lk,) for lk in linkage for _ in range(nper))
    else:
        per_row = ((lk, rl) for lk, rl in zip(linkage, roll, strict=True) for _ in range(nper))
    rows = [(*row, s[1], *tick) for row, s, tick in zip(res.rows, sampled, per_row, strict=False)]
    if len(rows) != len(res.rows):
        raise RuntimeError("trace rows and the linkage samples are out of step")
    wheels = {}
    for n in (1, 2, 3) if p3 is None else plant.nodes:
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
    extra: tuple[str, ...] = ROBOT_TRACE_EXTRA
    three_d = None
    if p3 is not None:
        extra += ROBOT3D_TRACE_EXTRA
        keys = ("slip_distance", "slip_sliding", "contact_work", "motor_energy", "work_in")
        rs, rf = scn.right
        three_d = {
            "track": scn.geometry.track,
            "left": {"rise": scn.stairs.rise, "run": scn.stairs.run, "steps": scn.stairs.steps,
                     "mu_s": scn.friction.mu_s, "mu_k": scn.friction.mu_k,
                     **{k: sum(wheels[n][k] for n in (1, 2, 3)) for k in keys}},
            "right": {"rise": rs.rise, "run": rs.run, "steps": rs.steps,
                      "mu_s": rf.mu_s, "mu_k": rf.mu_k,
                      **{k: sum(wheels[n][k] for n in (4, 5, 6)) for k in keys}},
            "roll_final": p3.roll(), "roll_peak": roll_peak,
            "linkage_final": list(p3.linkage_angles()),
            "yaw_moment": p3.yaw_moment,
        }
    traj = None
    if record:
        import numpy as np

        traj = np.array(qs, dtype=float).reshape(len(qs), plant.model.nq)
    return StairsResult(controller, watch.outcome or "timeout", plant.t, wheels, energy, res,
                        res.columns + extra, rows,
                        {"redone": redone, "off_law": off_law}, scn.friction,
                        scn.right[1] if p3 is not None else None, three_d,
                        plant.xml if record else None, traj)
