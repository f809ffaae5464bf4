"""What a robot climbs: the tallest riser at a friction, the lowest friction on a stairs.

Full lockstep climbs (:func:`.scenario.run_stairs`: firmware node, emulated drives, MuJoCo
robot) with the robot's shipped controllers, one at a time. ``tallest_riser`` climbs a
flight of ``base``'s shape at every rise of ``rises`` and reports the tallest that reached
the top (and every outcome); ``lowest_friction`` climbs one stairs at each friction pair
(lowest first) and reports the lowest pair that reached the top; ``family_grid`` climbs every
stairs of a family (:func:`.catalog.family`) and reports the (rise, run) pairs that reached
the top.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.geometry import RobotGeometry, Stairs

__all__ = ["FRICTION_PAIRS", "RISES", "Reach", "family_grid", "lowest_friction",
           "tallest_riser"]

#: (mu_s, mu_k) pairs, lowest first: mu_k = mu_s - 0.2 (the paper's 0.7/0.5, the real
#: stairs' 1.0/0.8).
FRICTION_PAIRS: tuple[tuple[float, float], ...] = (
    (0.5, 0.3), (0.6, 0.4), (0.7, 0.5), (0.8, 0.6), (0.9, 0.7), (1.0, 0.8))
#: Risers tried by :func:`tallest_riser` [m].
RISES: tuple[float, ...] = tuple(round(0.04 + 0.01 * i, 3) for i in range(17))  # 40-200 mm


@dataclass
class Reach:
    """The outcome of a scan: the best value (None if nothing climbed) and every climb."""

    best: Any
    climbs: list[dict[str, Any]]


def _climb(controller: str, g: RobotGeometry, s: Stairs, fr: FrictionParams,
           max_time: float) -> dict[str, Any]:
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    scn = StairsScenario(geometry=g, stairs=s, friction=fr, max_time=max_time)
    r = run_stairs(controller, scn, path="core")  # type: ignore[arg-type]  # a scan: batch
    return {"controller": controller, "rise": s.rise, "run": s.run, "steps": s.steps,
            "mu_s": fr.mu_s, "mu_k": fr.mu_k, "outcome": r.outcome, "time": r.time,
            "slip_distance": r.totals()["slip_distance"]}


def tallest_riser(g: RobotGeometry, base: Stairs, friction: FrictionParams, controller: str,
                  rises: Sequence[float] = RISES, max_time: float = 120.0,
                  on_climb: Callable[[dict[str, Any]], None] | None = None) -> Reach:
    """The tallest rise [m] of ``rises`` whose flight (``base`` with that rise) ``controller``
    climbs at ``friction``; every rise is tried (a taller one may climb where a lower one
    did not)."""
    climbs = []
    for h in rises:
        c = _climb(controller, g, replace(base, rise=float(h)), friction, max_time)
        climbs.append(c)
        if on_climb is not None:
            on_climb(c)
    tops = [c["rise"] for c in climbs if c["outcome"] == "top"]
    return Reach(max(tops) if tops else None, climbs)


def lowest_friction(g: RobotGeometry, s: Stairs, controller: str,
                    pairs: Sequence[tuple[float, float]] = FRICTION_PAIRS,
                    max_time: float = 120.0,
                    on_climb: Callable[[dict[str, Any]], None] | None = None) -> Reach:
    """The lowest (mu_s, mu_k) of ``pairs`` (in the given order, lowest first) at which
    ``controller`` climbs ``s``; every pair is tried."""
    climbs = []
    for ms, mk in pairs:
        c = _climb(controller, g, s, replace(FrictionParams(), mu_s=ms, mu_k=mk), max_time)
        climbs.append(c)
        if on_climb is not None:
            on_climb(c)
    tops = [(c["mu_s"], c["mu_k"]) for c in climbs if c["outcome"] == "top"]
    return Reach(tops[0] if tops else None, climbs)


def family_grid(g: RobotGeometry, stairs: Sequence[Stairs], friction: FrictionParams,
                controller: str, max_time: float = 120.0,
                on_climb: Callable[[dict[str, Any]], None] | None = None) -> Reach:
    """Every stairs of ``stairs`` (a family) at ``friction``; ``best``: the (rise, run) [m]
    pairs that reached the top."""
    climbs = []
    for s in stairs:
        c = _climb(controller, g, s, friction, max_time)
        climbs.append(c)
        if on_climb is not None:
            on_climb(c)
    return Reach([(c["rise"], c["run"]) for c in climbs if c["outcome"] == "top"], climbs)
