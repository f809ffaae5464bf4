"""PeriodicScheduler and TickTimingStats against a fake clock (no real sleeping)."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest
from stickslip_fw.runtime.scheduler import (
    DurationStats,
    PeriodicScheduler,
    TickInfo,
    TickTimingStats,
)

MS = 1_000_000
US = 1_000


class FakeClock:
    """Monotonic ns clock; ``sleep`` advances it by the request plus a fixed overshoot.

    Every clock read advances time by ``read_cost_ns`` so busy-waiting terminates.
    """

    def __init__(self, t0: int = 1_000 * MS, overshoot_ns: int = 0, read_cost_ns: int = 0) -> None:
        self.t = t0
        self.overshoot_ns = overshoot_ns
        self.read_cost_ns = read_cost_ns
        self.sleeps: list[float] = []
        self.reads = 0

    def clock(self) -> int:
        self.reads += 1
        self.t += self.read_cost_ns
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += round(seconds * 1e9) + self.overshoot_ns

    def advance(self, ns: int) -> None:
        self.t += ns


def make(fc: FakeClock, period: int = 10 * MS, spin: int = 0) -> PeriodicScheduler:
    return PeriodicScheduler(period, clock=fc.clock, sleep=fc.sleep, spin_ns=spin)


def test_exact_absolute_deadlines_do_not_drift() -> None:
    fc = FakeClock()
    s = make(fc)
    t0 = fc.t
    ticks = []
    for _ in range(100):
        ticks.append(s.wait_next())
        fc.advance(3 * MS + 17)  # compute time, not a multiple of anything
    assert [t.index for t in ticks] == list(range(100))
    assert [t.deadline_ns for t in ticks] == [t0 + k * 10 * MS for k in range(100)]
    assert all(t.lateness_ns == 0 and t.skipped == 0 and not t.overrun for t in ticks)
    assert s.overruns == 0 and s.skipped == 0 and s.ticks == 100
    # each sleep is the remainder of the period, so compute time does not accumulate
    assert fc.sleeps[0] == pytest.approx((10 * MS - 3 * MS - 17) / 1e9)
    assert s.next_deadline_ns == t0 + 100 * 10 * MS


def test_first_tick_immediate_then_explicit_start_anchor() -> None:
    fc = FakeClock()
    s = make(fc)
    s.start(fc.t + 5 * MS)
    tick = s.wait_next()
    assert tick == TickInfo(0, s.start_ns, s.start_ns, 0, 0, False)
    assert fc.sleeps == [pytest.approx(5e-3)]


def test_lateness_is_wakeup_overshoot() -> None:
    fc = FakeClock(overshoot_ns=80 * US)
    s = make(fc)
    s.wait_next()
    fc.advance(1 * MS)
    tick = s.wait_next()
    assert tick.index == 1
    assert tick.lateness_ns == 80 * US
    assert tick.woke_ns - tick.deadline_ns == 80 * US
    assert not tick.overrun and s.overruns == 0  # jitter is lateness, not an overrun


def test_spin_wakes_exactly_on_deadline() -> None:
    # Sleep overshoots by 150 us, but only up to deadline - 200 us is slept; the rest is spun.
    fc = FakeClock(overshoot_ns=150 * US, read_cost_ns=1 * US)
    s = make(fc, spin=200 * US)
    s.wait_next()
    tick = s.wait_next()
    assert 0 <= tick.lateness_ns <= 2 * US
    assert len(fc.sleeps) == 1
    assert fc.sleeps[0] * 1e9 <= 10 * MS - 200 * US + 1
    # without spin, the overshoot shows up as lateness
    fc2 = FakeClock(overshoot_ns=150 * US, read_cost_ns=1 * US)
    s2 = make(fc2, spin=0)
    s2.wait_next()
    assert s2.wait_next().lateness_ns >= 150 * US


def test_late_by_less_than_a_period_runs_immediately() -> None:
    fc = FakeClock()
    s = make(fc)
    t0 = s.wait_next().deadline_ns
    fc.advance(13 * MS)  # 3 ms past the deadline of tick 1
    n_sleeps = len(fc.sleeps)
    tick = s.wait_next()
    assert len(fc.sleeps) == n_sleeps  # did not sleep
    assert (tick.index, tick.deadline_ns, tick.lateness_ns, tick.skipped) == (
        1,
        t0 + 10 * MS,
        3 * MS,
        0,
    )
    assert tick.overrun and s.overruns == 1 and s.skipped == 0
    # and the following deadline is still on the original grid
    fc.advance(1 * MS)
    nxt = s.wait_next()
    assert nxt.deadline_ns == t0 + 20 * MS and nxt.lateness_ns == 0 and not nxt.overrun


def test_skip_ahead_counts_missed_ticks_and_does_not_burst() -> None:
    fc = FakeClock()
    s = make(fc)
    t0 = s.wait_next().deadline_ns
    fc.advance(47 * MS)  # stall: deadlines at 10, 20, 30, 40 ms passed; now = 47 ms
    tick = s.wait_next()
    assert tick.skipped == 3  # 10, 20, 30 whose whole period elapsed
    assert tick.index == 4 and tick.deadline_ns == t0 + 40 * MS
    assert tick.lateness_ns == 7 * MS and tick.overrun
    assert s.overruns == 4 and s.skipped == 3
    # no burst: the next tick waits for the 50 ms boundary
    woke = []
    for _ in range(3):
        woke.append(s.wait_next().woke_ns - t0)
    assert woke == [50 * MS, 60 * MS, 70 * MS]
    assert s.overruns == 4


def test_stall_during_sleep_skips_ahead_too() -> None:
    fc = FakeClock()
    s = make(fc)
    t0 = s.wait_next().deadline_ns
    fc.overshoot_ns = 25 * MS  # the process was descheduled for 25 ms during its sleep
    tick = s.wait_next()
    fc.overshoot_ns = 0
    # woke at 35 ms: deadlines 10 and 20 dropped, tick at 30 runs 5 ms late
    assert (tick.index, tick.skipped, tick.deadline_ns - t0, tick.lateness_ns) == (
        3,
        2,
        30 * MS,
        5 * MS,
    )
    assert not tick.overrun and s.overruns == 2
    assert s.wait_next().deadline_ns - t0 == 40 * MS


def test_exact_boundary_after_long_stall() -> None:
    fc = FakeClock()
    s = make(fc)
    t0 = s.wait_next().deadline_ns
    fc.advance(30 * MS)
    tick = s.wait_next()
    assert (tick.skipped, tick.deadline_ns - t0, tick.lateness_ns) == (2, 30 * MS, 0)
    assert s.overruns == 2


def test_invalid_arguments() -> None:
    with pytest.raises(ValueError):
        PeriodicScheduler(0)
    with pytest.raises(ValueError):
        PeriodicScheduler(10 * MS, spin_ns=-1)
    with pytest.raises(ValueError):
        TickTimingStats(0)


def test_real_clock_short_run() -> None:
    s = PeriodicScheduler(2 * MS, spin_ns=200 * US)
    ticks = [s.wait_next() for _ in range(6)]
    assert [t.index for t in ticks][-1] == 5 + sum(t.skipped for t in ticks)
    assert all(t.woke_ns >= t.deadline_ns for t in ticks)
    assert all(0 <= t.lateness_ns < 2 * MS for t in ticks)
    assert time.monotonic_ns() >= ticks[-1].deadline_ns


def test_stats_percentiles_in_microseconds() -> None:
    st = TickTimingStats(capacity=2000)
    for k in range(1, 1001):
        st.record(k * US, 2 * k * US)
    lat = st.lateness_us()
    assert lat["median"] == pytest.approx(500.5)
    assert lat["p99"] == pytest.approx(990.01)
    assert lat["p99.9"] == pytest.approx(999.001)
    assert lat["max"] == pytest.approx(1000.0)
    comp = st.compute_us()
    assert comp["median"] == pytest.approx(1001.0) and comp["max"] == pytest.approx(2000.0)
    summ = st.summary()
    assert summ["samples"] == 1000 and summ["lateness_us"] == lat


def test_stats_ring_buffer_keeps_recent_window_and_all_time_max() -> None:
    st = TickTimingStats(capacity=100)
    st.record(10_000 * US, 5 * US)  # an early spike
    for _ in range(150):
        st.record(1 * US, 5 * US)
    assert len(st) == 100 and st.total == 151
    lat = st.lateness_us()
    assert lat["p99.9"] == pytest.approx(1.0)  # spike left the window
    assert lat["max"] == pytest.approx(10_000.0)  # but the all-time max remembers it
    st.reset()
    assert len(st) == 0 and st.lateness_us()["max"] == 0.0


def test_stats_record_does_not_allocate() -> None:
    st = TickTimingStats(capacity=1000)
    for k in range(1000):  # warm up: fill once
        st.record(k, k)
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        for _ in range(5000):
            st.record(123_456, 789)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    growth = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert growth < 4096
    assert np.all(st.lateness._buf == 123_456)


def test_duration_stats_one_series() -> None:
    """One named series (the daemon's SYNC->command and collect times, the emulator's answer
    time and sample lag are each one of these, no longer the 'lateness' and 'compute' slots
    of a tick-timing pair)."""
    with pytest.raises(ValueError):
        DurationStats(0)
    d = DurationStats(capacity=10)
    assert d.us() == {"median": 0.0, "p99": 0.0, "p99.9": 0.0, "max": 0.0}
    for k in range(1, 21):
        d.record(k * US)
    assert len(d) == 10 and d.total == 20 and d.capacity == 10
    us = d.us()
    assert us["median"] == pytest.approx(15.5) and us["max"] == pytest.approx(20.0)
    d.reset()
    assert len(d) == 0 and d.max_ns == 0
