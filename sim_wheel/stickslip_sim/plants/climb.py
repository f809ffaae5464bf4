"""When a climb ends, the same rule in lockstep and in real time (no MuJoCo import here).

``top`` at the finish line; ``stuck`` from the physics: over a window of ``stuck_time`` the
chassis made no forward progress and no wheel gained height (a wheel pressing on a riser for
a while, then climbing it, is not stuck); ``timeout`` at the longest run (the climb was still
moving: no rule decided it). :func:`stickslip_sim.stairs.scenario.run_stairs`, the screening
climbs of :mod:`stickslip_sim.stairs.design` and :mod:`stickslip_sim.stairs.linkage` and the
real-time emulator (``stickslip emulate --until-finish``) apply one :class:`ClimbWatch`.
``docs/robot.md`` shows the window long enough that doubling it changes no outcome of the
scenario suite (``python -m stickslip_sim.stairs.window``). It lives below both the harness
and the stairs (``plants/``), so neither folder imports the other back.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["STUCK_TIME", "ClimbWatch", "FinishRule"]

#: [s] the stuck rule's window (docs/robot.md: doubling it changes no outcome of the suite)
STUCK_TIME = 12.0


@dataclass(frozen=True, slots=True)
class FinishRule:
    """When a climb ends (as in the lockstep climbs): on plant time, checked once per SYNC.

    ``top`` when body x >= ``finish_x`` [m]; ``stuck`` when for ``stuck_time`` [s] neither
    the body x advanced by ``progress_step`` [m] beyond its best nor any wheel's axle rose by
    ``progress_step`` above its highest so far; ``timeout`` at ``max_time`` [s].
    """

    finish_x: float
    stuck_time: float = STUCK_TIME
    progress_step: float = 0.005
    max_time: float = 120.0

    def __post_init__(self) -> None:
        for name in ("finish_x", "stuck_time", "progress_step", "max_time"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, float | int) or v != v or (
                    name != "finish_x" and not v > 0):
                raise ValueError(f"{name}: must be a number{'' if name == 'finish_x' else ' > 0'}"
                                 f", got {v!r}")


class ClimbWatch:
    """Applies a :class:`FinishRule` to (plant time [s], body x [m], wheel axle z's [m])
    samples."""

    def __init__(self, rule: FinishRule, x0: float, t0: float = 0.0,
                 heights: Sequence[float] = ()) -> None:
        self.rule = rule
        self.best_x = x0
        self.best_z = list(heights)  # [m] each wheel's highest axle so far
        self.best_t = t0  # [s] the last progress (of the chassis or of a wheel's height)
        self.outcome: str | None = None  # "top", "stuck", "timeout" once over
        self.time: float | None = None  # [s] plant time the outcome was decided

    def update(self, t: float, x: float, heights: Sequence[float] = ()) -> str | None:
        """Feed one sample (``heights``: the wheels' axle z [m], the same wheels every
        sample; none: the chassis alone decides); the outcome once the climb is over."""
        if self.outcome is not None:
            return self.outcome
        r = self.rule
        step = r.progress_step
        moved = False
        if x > self.best_x + step:
            self.best_x, moved = x, True
        bz = self.best_z
        if heights:
            if not bz:
                bz.extend(heights)
            for i, z in enumerate(heights):
                if z > bz[i] + step:
                    bz[i], moved = z, True
        if x >= r.finish_x:
            self.outcome = "top"
        elif moved:
            self.best_t = t
        elif t - self.best_t > r.stuck_time:
            self.outcome = "stuck"
        if self.outcome is None and t >= r.max_time:
            self.outcome = "timeout"
        if self.outcome is not None:
            self.time = t
        return self.outcome
