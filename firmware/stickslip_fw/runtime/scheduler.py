"""Periodic loop scheduler with absolute deadlines (after ros2_control's controller_manager).

The loop sleeps to an absolute deadline, ``next += period``, so compute time and wake-up jitter
never accumulate into drift. Optionally the last ``spin_ns`` before a deadline are busy-waited,
because OS sleeps overshoot by tens to hundreds of microseconds.

Overrun policy (docs/daemon.md "One tick"): a tick may run late, but at most by less than one
period. Deadlines whose whole period has already elapsed are *skipped*, counted as overruns, and
the schedule moves forward to the boundary that is current, so a long stall is followed by one
tick, never by a burst of catch-up ticks.

The clock and the sleep function are injected, so the scheduler is unit-testable with a fake
clock and usable on a simulated clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["DurationStats", "PeriodicScheduler", "TickInfo", "TickTimingStats", "control_ticks"]


def control_ticks(duration: float, period_ns: int) -> int:
    """The control ticks of a run of ``duration`` [s] (docs/daemon.md, "The end of a run"):
    the deadlines ``k * period`` (k = 0, 1, ...) before its end, ``ceil(duration / period)``
    in integer nanoseconds. The daemon runs each of them (or counts it skipped) and then
    stops; lockstep runs them all. The last is the last control tick; the stop comes after."""
    if period_ns <= 0:
        raise ValueError(f"period_ns: must be > 0, got {period_ns}")
    return -(-round(duration * 1e9) // period_ns)


@dataclass(frozen=True, slots=True)
class TickInfo:
    """What happened at one tick of a :class:`PeriodicScheduler`.

    Attributes:
        index: sequence number of this tick's deadline (0 for the first); it advances by
            ``1 + skipped``, so ``deadline_ns == start_ns + index * period_ns``.
        deadline_ns: the absolute deadline of this tick, clock nanoseconds.
        woke_ns: clock reading when ``wait_next`` returned, nanoseconds.
        lateness_ns: ``woke_ns - deadline_ns`` (>= 0, < one period), nanoseconds.
        skipped: deadlines dropped immediately before this tick (0 normally).
        overrun: True if this tick's deadline had already passed when ``wait_next`` was called
            (the previous iteration ran too long), i.e. the tick started without sleeping.
    """

    index: int
    deadline_ns: int
    woke_ns: int
    lateness_ns: int
    skipped: int
    overrun: bool = False


class PeriodicScheduler:
    """Absolute-deadline periodic scheduler.

    Typical loop::

        sched = PeriodicScheduler(10_000_000)          # 10 ms
        while running:
            tick = sched.wait_next()
            ... read, compute, write ...

    Args:
        period_ns: loop period, nanoseconds (> 0).
        clock: monotonic clock returning integer nanoseconds (default ``time.monotonic_ns``).
        sleep: relative sleep taking seconds (default ``time.sleep``).
        spin_ns: busy-wait the last ``spin_ns`` nanoseconds before a deadline (0 disables);
            default 200 us.

    Counters:
        ticks: ticks returned so far.
        overruns: deadlines not met = skipped deadlines + ticks that started late because
            the previous iteration overran (excludes ordinary wake-up jitter).
        skipped: deadlines dropped entirely by skip-ahead.
    """

    def __init__(
        self,
        period_ns: int,
        *,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
        spin_ns: int = 200_000,
    ) -> None:
        if int(period_ns) <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        if int(spin_ns) < 0:
            raise ValueError(f"spin_ns must be >= 0, got {spin_ns}")
        self._period = int(period_ns)
        self._clock = clock
        self._sleep = sleep
        self._spin = int(spin_ns)
        self._start: int | None = None
        self._next: int | None = None
        self._index = 0
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0

    @property
    def period_ns(self) -> int:
        """Loop period, nanoseconds."""
        return self._period

    @property
    def start_ns(self) -> int | None:
        """Deadline of tick 0, clock nanoseconds (None before the first tick/``start``)."""
        return self._start

    @property
    def next_deadline_ns(self) -> int | None:
        """The deadline the next ``wait_next`` waits for, clock ns (None before start)."""
        return self._next

    def start(self, t0_ns: int | None = None) -> None:
        """Anchor the schedule: tick 0 is due at ``t0_ns`` (default: now). Resets counters."""
        t0 = self._clock() if t0_ns is None else int(t0_ns)
        self._start = t0
        self._next = t0
        self._index = 0
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0

    def wait_next(self) -> TickInfo:
        """Wait for the next deadline and return what happened.

        The first call without a prior :meth:`start` anchors the schedule at "now" and returns
        immediately (tick 0).
        """
        if self._next is None:
            self.start()
        assert self._next is not None
        period = self._period
        deadline = self._next
        now = self._clock()
        entered_late = now > deadline
        if not entered_late:
            now = self._sleep_until(deadline)
        late = now - deadline
        skipped = 0
        if late >= period:
            # Every deadline whose full period has elapsed is dropped; run the current one.
            skipped = late // period
            deadline += skipped * period
            late -= skipped * period
        overrun = entered_late and late > 0
        index = self._index + skipped
        self._index = index + 1
        self._next = deadline + period
        self.ticks += 1
        self.skipped += skipped
        self.overruns += skipped + (1 if overrun else 0)
        return TickInfo(index, deadline, now, late, skipped, overrun)

    def _sleep_until(self, deadline: int) -> int:
        """Sleep (then spin) until ``clock() >= deadline``; return the clock reading, ns."""
        clock = self._clock
        spin = self._spin
        now = clock()
        while now < deadline:
            remaining = deadline - now
            if remaining > spin:
                self._sleep((remaining - spin) * 1e-9)
            # else: busy-wait; the clock is re-read below
            now = clock()
        return now


_PCTS = (("median", 50.0), ("p99", 99.0), ("p99.9", 99.9))


class DurationStats:
    """One series of durations [ns] (a lateness, a compute time, a latency) in a preallocated
    ring buffer, with its all-time maximum.

    ``record`` does not allocate: it writes into a fixed numpy int64 buffer (the most recent
    ``capacity`` samples are kept). ``us`` (not meant for the hot path) computes median / p99 /
    p99.9 over the kept window and the all-time max, in microseconds.

    Args:
        capacity: samples kept (default 60 000 = 10 min at 100 Hz).
    """

    def __init__(self, capacity: int = 60_000) -> None:
        if int(capacity) <= 0:
            raise ValueError(f"capacity must be > 0, got {capacity}")
        self._cap = int(capacity)
        self._buf = np.zeros(self._cap, dtype=np.int64)
        self._pos = 0
        self.total = 0
        self.max_ns = 0

    @property
    def capacity(self) -> int:
        """Number of samples kept."""
        return self._cap

    def __len__(self) -> int:
        return min(self.total, self._cap)

    def record(self, ns: int) -> None:
        """Record one duration, nanoseconds."""
        pos = self._pos
        self._buf[pos] = ns
        pos += 1
        self._pos = 0 if pos == self._cap else pos
        self.total += 1
        if ns > self.max_ns:
            self.max_ns = ns

    def reset(self) -> None:
        """Forget all samples (the buffer is reused)."""
        self._pos = 0
        self.total = 0
        self.max_ns = 0

    def us(self) -> dict[str, float]:
        """``median``, ``p99``, ``p99.9`` (kept window) and ``max`` (all time), microseconds."""
        buf = self._buf[: len(self)]
        if buf.size == 0:
            return {name: 0.0 for name, _ in _PCTS} | {"max": 0.0}
        values = np.percentile(buf, [q for _, q in _PCTS])
        out = {name: float(v) / 1e3 for (name, _), v in zip(_PCTS, values, strict=True)}
        out["max"] = float(self.max_ns) / 1e3
        return out


class TickTimingStats:
    """Per tick of a periodic loop: how late it woke (lateness) and how long its work took
    (compute time), two :class:`DurationStats` of the same capacity.

    Args:
        capacity: ticks kept (default 60 000 = 10 min at 100 Hz).
    """

    def __init__(self, capacity: int = 60_000) -> None:
        self.lateness = DurationStats(capacity)
        self.compute = DurationStats(capacity)

    @property
    def capacity(self) -> int:
        """Number of ticks kept."""
        return self.lateness.capacity

    @property
    def total(self) -> int:
        """Ticks recorded (all time)."""
        return self.lateness.total

    @property
    def max_lateness_ns(self) -> int:
        return self.lateness.max_ns

    @property
    def max_compute_ns(self) -> int:
        return self.compute.max_ns

    def __len__(self) -> int:
        return len(self.lateness)

    def record(self, lateness_ns: int, compute_ns: int) -> None:
        """Record one tick: wake-up lateness and compute time, nanoseconds."""
        self.lateness.record(lateness_ns)
        self.compute.record(compute_ns)

    def reset(self) -> None:
        """Forget all ticks (buffers are reused)."""
        self.lateness.reset()
        self.compute.reset()

    def lateness_us(self) -> dict[str, float]:
        """Lateness percentiles (window) and all-time max, microseconds."""
        return self.lateness.us()

    def compute_us(self) -> dict[str, float]:
        """Compute-time percentiles (window) and all-time max, microseconds."""
        return self.compute.us()

    def summary(self) -> dict[str, object]:
        """``{"samples": total, "lateness_us": {...}, "compute_us": {...}}``.

        Each inner dict has keys ``median``, ``p99``, ``p99.9`` (over the kept window) and
        ``max`` (all time), in microseconds.
        """
        return {
            "samples": self.total,
            "lateness_us": self.lateness_us(),
            "compute_us": self.compute_us(),
        }
