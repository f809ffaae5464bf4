"""What a robot climbs: the tallest riser at a friction, the lowest friction on a stairs.

Full lockstep climbs (:func:`.scenario.run_stairs`: firmware node, emulated drives, MuJoCo
robot) with the robot's shipped controllers (or given PID gains). ``tallest_riser`` climbs a
flight of ``base``'s shape at every rise of ``rises`` and reports the tallest that reached
the top (and every outcome); ``lowest_friction`` climbs one stairs at each friction pair
(lowest first) and reports the lowest pair that reached the top; ``family_grid`` climbs every
stairs of a family (:func:`.catalog.family`) and reports the (rise, run) pairs that reached
the top.

Over jitter seeds (``seeds``, ``jitter`` [s]: each tick the drives sample up to ``jitter``
late, drawn from the seed, as ``sim stairs --jitter --seed``) every value is climbed once
per seed and counts as climbed when it reaches the top on at least ``min_tops`` of them
(default: 4 of 5, ``ceil(0.8 n)``). An ``executor`` runs the climbs in parallel: the same
climbs, results and order as in one process (each climb is deterministic in its inputs).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field, replace
from typing import Any

from stickslip_fw.core.params import PIDParams, TractionParams

from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.geometry import RobotGeometry, Stairs

__all__ = ["FRICTION_PAIRS", "RISES", "Reach", "default_min_tops", "family_grid",
           "lowest_friction", "tallest_riser"]

#: (mu_s, mu_k) pairs, lowest first: mu_k = mu_s - 0.2 (the paper's 0.7/0.5, the real
#: stairs' 1.0/0.8).
FRICTION_PAIRS: tuple[tuple[float, float], ...] = (
    (0.5, 0.3), (0.6, 0.4), (0.7, 0.5), (0.8, 0.6), (0.9, 0.7), (1.0, 0.8))
#: Risers tried by :func:`tallest_riser` [m].
RISES: tuple[float, ...] = tuple(round(0.04 + 0.01 * i, 3) for i in range(17))  # 40-200 mm


def default_min_tops(n_seeds: int) -> int:
    """Seeds that must reach the top for a value to count as climbed: ``ceil(0.8 n)`` (1 of
    1, 3 of 3, 4 of 5)."""
    if n_seeds < 1:
        raise ValueError(f"seeds: must be at least 1, got {n_seeds}")
    return math.ceil(0.8 * n_seeds - 1e-9)


@dataclass
class Reach:
    """The outcome of a scan: the best value (None if nothing climbed), every climb (in the
    order value x seed) and per value the seed summary (``values``: ``tops``, ``seeds``,
    ``fraction``, ``climbed``, the time's and slip's median and range over the seeds that
    reached the top)."""

    best: Any
    climbs: list[dict[str, Any]]
    values: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class _Job:
    """One climb (picklable)."""

    controller: str
    geometry: RobotGeometry
    stairs: Stairs
    friction: FrictionParams
    max_time: float
    jitter: float = 0.0
    seed: int = 0
    pid: PIDParams | None = None
    wheel_pids: tuple[PIDParams, ...] = ()
    traction: TractionParams | None = None


def _climb(job: _Job) -> dict[str, Any]:
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    scn = StairsScenario(geometry=job.geometry, stairs=job.stairs, friction=job.friction,
                         max_time=job.max_time, jitter=job.jitter, seed=job.seed)
    g = job.geometry

    def own(p: Any) -> Any:  # as run_stairs' defaults: this robot's radius
        return replace(p, period=scn.period, radius=g.r)

    pid = own(job.pid) if job.pid is not None else None
    tp = own(job.traction) if job.traction is not None else None
    wheel_pids = [own(p) for p in job.wheel_pids] or None
    r = run_stairs(job.controller, scn, tp, pid, wheel_pids=wheel_pids,  # type: ignore[arg-type]
                   path="core")  # a scan: batch
    t = r.totals()
    return {"controller": job.controller, "rise": job.stairs.rise, "run": job.stairs.run,
            "steps": job.stairs.steps, "mu_s": job.friction.mu_s, "mu_k": job.friction.mu_k,
            "jitter": job.jitter, "seed": job.seed, "outcome": r.outcome, "time": r.time,
            "slip_distance": t["slip_distance"], "contact_work": t["contact_work"],
            "motor_energy": t["motor_energy"]}


def _run(jobs: Sequence[_Job], executor: Executor | None,
         on_climb: Callable[[dict[str, Any]], None] | None) -> list[dict[str, Any]]:
    """Every job's climb, in the order of ``jobs`` (``on_climb`` in completion order)."""
    if executor is None:
        out = []
        for j in jobs:
            c = _climb(j)
            out.append(c)
            if on_climb is not None:
                on_climb(c)
        return out
    from concurrent.futures import as_completed

    futures: dict[Future[dict[str, Any]], int] = {executor.submit(_climb, j): i
                                                  for i, j in enumerate(jobs)}
    got: list[dict[str, Any] | None] = [None] * len(jobs)
    for f in as_completed(futures):
        c = f.result()
        got[futures[f]] = c
        if on_climb is not None:
            on_climb(c)
    return [c for c in got if c is not None]


def _span(v: list[float]) -> dict[str, Any]:
    return ({"median": statistics.median(v), "min": min(v), "max": max(v)} if v
            else {"median": None, "min": None, "max": None})


def _summary(key: Any, climbs: Sequence[dict[str, Any]], min_tops: int) -> dict[str, Any]:
    tops = [c for c in climbs if c["outcome"] == "top"]
    return {"value": key, "tops": len(tops), "seeds": len(climbs),
            "fraction": len(tops) / len(climbs), "climbed": len(tops) >= min_tops,
            "outcomes": [c["outcome"] for c in climbs],
            "time": _span([c["time"] for c in tops]),
            "slip_distance": _span([c["slip_distance"] for c in tops])}


def _scan(keys: Sequence[Any], make: Callable[[Any, int], _Job], seeds: Sequence[int],
          min_tops: int | None, executor: Executor | None,
          on_climb: Callable[[dict[str, Any]], None] | None
          ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    seeds = tuple(seeds)
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds: must be distinct and at least one, got {list(seeds)}")
    need = default_min_tops(len(seeds)) if min_tops is None else min_tops
    if not 1 <= need <= len(seeds):
        raise ValueError(f"min_tops: must be in [1, {len(seeds)}], got {need}")
    climbs = _run([make(k, s) for k in keys for s in seeds], executor, on_climb)
    n = len(seeds)
    values = [_summary(k, climbs[i * n:(i + 1) * n], need) for i, k in enumerate(keys)]
    return climbs, values


def tallest_riser(g: RobotGeometry, base: Stairs, friction: FrictionParams, controller: str,
                  rises: Sequence[float] = RISES, max_time: float = 120.0,
                  on_climb: Callable[[dict[str, Any]], None] | None = None, *,
                  seeds: Sequence[int] = (0,), jitter: float = 0.0,
                  min_tops: int | None = None, executor: Executor | None = None,
                  pid: PIDParams | None = None,
                  wheel_pids: Sequence[PIDParams] = (),
                  traction: TractionParams | None = None) -> Reach:
    """The tallest rise [m] of ``rises`` whose flight (``base`` with that rise) ``controller``
    climbs at ``friction`` (on ``min_tops`` of ``seeds``); every rise is tried (a taller one
    may climb where a lower one did not). ``pid`` / ``wheel_pids`` / ``traction``: the
    velocity PID(s) and the traction parameters in place of the shipped ones (the robot's
    radius and the scenario's period set: every set point 60 mm/s on this robot's wheel)."""
    def make(h: float, s: int) -> _Job:
        return _Job(controller, g, replace(base, rise=float(h)), friction, max_time, jitter, s,
                    pid, tuple(wheel_pids), traction)

    climbs, values = _scan([float(h) for h in rises], make, seeds, min_tops, executor,
                           on_climb)
    tops = [v["value"] for v in values if v["climbed"]]
    for v in values:
        v["rise"] = v.pop("value")
    return Reach(max(tops) if tops else None, climbs, values)


def lowest_friction(g: RobotGeometry, s: Stairs, controller: str,
                    pairs: Sequence[tuple[float, float]] = FRICTION_PAIRS,
                    max_time: float = 120.0,
                    on_climb: Callable[[dict[str, Any]], None] | None = None, *,
                    seeds: Sequence[int] = (0,), jitter: float = 0.0,
                    min_tops: int | None = None, executor: Executor | None = None,
                    pid: PIDParams | None = None,
                    wheel_pids: Sequence[PIDParams] = (),
                    traction: TractionParams | None = None) -> Reach:
    """The lowest (mu_s, mu_k) of ``pairs`` (in the given order, lowest first) at which
    ``controller`` climbs ``s`` (on ``min_tops`` of ``seeds``); every pair is tried."""
    def make(p: tuple[float, float], seed: int) -> _Job:
        fr = replace(FrictionParams(), mu_s=p[0], mu_k=p[1])
        return _Job(controller, g, s, fr, max_time, jitter, seed, pid, tuple(wheel_pids), traction)

    keys = [(float(a), float(b)) for a, b in pairs]
    climbs, values = _scan(keys, make, seeds, min_tops, executor, on_climb)
    tops = [v["value"] for v in values if v["climbed"]]
    for v in values:
        v["mu_s"], v["mu_k"] = v.pop("value")
    return Reach(tops[0] if tops else None, climbs, values)


def family_grid(g: RobotGeometry, stairs: Sequence[Stairs], friction: FrictionParams,
                controller: str, max_time: float = 120.0,
                on_climb: Callable[[dict[str, Any]], None] | None = None, *,
                seeds: Sequence[int] = (0,), jitter: float = 0.0,
                min_tops: int | None = None, executor: Executor | None = None,
                pid: PIDParams | None = None,
                wheel_pids: Sequence[PIDParams] = (),
                traction: TractionParams | None = None) -> Reach:
    """Every stairs of ``stairs`` (a family) at ``friction``; ``best``: the (rise, run) [m]
    pairs that reached the top (on ``min_tops`` of ``seeds``)."""
    def make(st: Stairs, seed: int) -> _Job:
        return _Job(controller, g, st, friction, max_time, jitter, seed, pid,
                    tuple(wheel_pids), traction)

    climbs, values = _scan(list(stairs), make, seeds, min_tops, executor, on_climb)
    for v in values:
        st = v.pop("value")
        v["rise"], v["run"] = st.rise, st.run
    return Reach([(v["rise"], v["run"]) for v in values if v["climbed"]], climbs, values)
