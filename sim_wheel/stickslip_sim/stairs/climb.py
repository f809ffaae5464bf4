"""When a climb ends, the same rule in lockstep and in real time (no MuJoCo import here).

``top`` at the finish line, ``stuck`` after no forward progress for a while, ``timeout`` at
the longest run: :func:`stickslip_sim.stairs.scenario.run_stairs` and the real-time emulator
(``stickslip emulate --until-finish``) apply one :class:`ClimbWatch`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ClimbWatch", "FinishRule"]


@dataclass(frozen=True, slots=True)
class FinishRule:
    """When a climb ends (as in the lockstep climbs): on plant time, checked once per SYNC.

    ``top`` when body x >= ``finish_x`` [m]; ``stuck`` when body x made no forward progress
    of ``progress_step`` [m] for ``stuck_time`` [s]; ``timeout`` at ``max_time`` [s].
    """

    finish_x: float
    stuck_time: float = 6.0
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
    """Applies a :class:`FinishRule` to (plant time [s], body x [m]) samples."""

    def __init__(self, rule: FinishRule, x0: float, t0: float = 0.0) -> None:
        self.rule = rule
        self.best_x = x0
        self.best_t = t0
        self.outcome: str | None = None  # "top", "stuck", "timeout" once over
        self.time: float | None = None  # [s] plant time the outcome was decided

    def update(self, t: float, x: float) -> str | None:
        """Feed one sample; the outcome once the climb is over, else None."""
        if self.outcome is not None:
            return self.outcome
        r = self.rule
        if x >= r.finish_x:
            self.outcome = "top"
        elif x > self.best_x + r.progress_step:
            self.best_x, self.best_t = x, t
        elif t - self.best_t > r.stuck_time:
            self.outcome = "stuck"
        if self.outcome is None and t >= r.max_time:
            self.outcome = "timeout"
        if self.outcome is not None:
            self.time = t
        return self.outcome
