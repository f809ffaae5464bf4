"""Encoder maths: 160,000 counts/rev, int32 and 20-bit timestamp wraps, drive-time velocity."""

from __future__ import annotations

import pytest
from stickslip_fw.core.encoder import (
    COUNTS_PER_REV,
    INT32_MAX,
    INT32_MIN,
    TIME_BITS,
    EncoderTracker,
    count_delta,
    counts_to_rad,
    time_delta_us,
    wrap_int32,
)

TWO_PI = 6.283185307179586
PI = 3.141592653589793


def test_constants() -> None:
    assert COUNTS_PER_REV == 160_000  # 500 pulses * 4 (quadrature) * 80 (harmonic drive)
    assert (INT32_MIN, INT32_MAX) == (-2147483648, 2147483647)
    assert TIME_BITS == 20


def test_counts_to_rad() -> None:
    assert counts_to_rad(160_000) == pytest.approx(TWO_PI, abs=1e-12)
    assert counts_to_rad(40_000) == pytest.approx(PI / 2, abs=1e-12)
    assert counts_to_rad(-80_000) == pytest.approx(-PI, abs=1e-12)
    assert counts_to_rad(1) == pytest.approx(3.9269908169872414e-05, rel=1e-12)  # 2pi/160000
    assert counts_to_rad(1024, counts_per_rev=4096) == pytest.approx(PI / 2, abs=1e-12)


def test_wrap_int32() -> None:
    assert wrap_int32(0) == 0
    assert wrap_int32(2147483647) == 2147483647
    assert wrap_int32(2147483648) == -2147483648
    assert wrap_int32(-2147483649) == 2147483647
    assert wrap_int32(4294967296 + 7) == 7
    assert wrap_int32(-1) == -1


def test_count_delta_across_wrap() -> None:
    assert count_delta(-2147483643, 2147483643) == 10  # 2**31-5 -> -2**31+5
    assert count_delta(2**31 - 5, -(2**31) + 5) == -10
    assert count_delta(-2**31 + 5, 2**31 - 5) == 10
    assert count_delta(100, 40) == 60
    assert count_delta(-40, 100) == -140


def test_time_delta_wraps_at_2_pow_20() -> None:
    assert time_delta_us(5, 1048576 - 5) == 10
    assert time_delta_us(0, 1048575) == 1
    assert time_delta_us(20_000, 10_000) == 10_000
    assert time_delta_us(3, 1, bits=2) == 2
    assert time_delta_us(0, 3, bits=2) == 1


def test_first_sample_gives_zero() -> None:
    enc = EncoderTracker()
    s = enc.update(123_456, 500_000)
    assert (s.theta, s.omega, s.dt) == (0.0, 0.0, 0.0)


def test_velocity_from_drive_timestamps() -> None:
    """1600 counts = 1/100 rev = 0.0628 rad in 10 ms -> 2*pi rad/s."""
    enc = EncoderTracker()
    enc.update(0, 0)
    s = enc.update(1600, 10_000)
    assert s.omega == pytest.approx(TWO_PI, rel=1e-12)
    assert s.dt == pytest.approx(0.01)
    assert s.theta == pytest.approx(0.06283185307179587, rel=1e-12)


def test_irregular_intervals() -> None:
    """Same 2*pi rad/s (16 counts per 100 us) over 9, 12 and 9.5 ms intervals; then 5*pi/4."""
    enc = EncoderTracker()
    enc.update(0, 0)
    for count, t in [(1440, 9_000), (3360, 21_000), (4880, 30_500)]:
        s = enc.update(count, t)
        assert s.omega == pytest.approx(TWO_PI, rel=1e-12)
    s = enc.update(4880 + 800, 30_500 + 8_000)  # 0.005 rev in 8 ms = 0.625 rev/s
    assert s.omega == pytest.approx(3.9269908169872414, rel=1e-12)
    assert s.dt == pytest.approx(0.008)
    s = enc.update(5680 - 3200, 38_500 + 20_000)  # backwards 0.02 rev in 20 ms = -1 rev/s
    assert s.omega == pytest.approx(-TWO_PI, rel=1e-12)
    assert s.theta == pytest.approx(0.0973893722612836, rel=1e-12)  # 0.0155 rev


def test_velocity_across_count_wrap() -> None:
    enc = EncoderTracker()
    enc.update(2**31 - 5, 0)
    s = enc.update(-(2**31) + 5, 10_000)  # +10 counts
    assert s.omega == pytest.approx(0.039269908169872414, rel=1e-12)  # 10/160000*2pi/0.01
    enc = EncoderTracker()
    enc.update(-(2**31) + 5, 0)
    s = enc.update(2**31 - 5, 10_000)  # -10 counts
    assert s.omega == pytest.approx(-0.039269908169872414, rel=1e-12)


def test_velocity_across_time_wrap() -> None:
    enc = EncoderTracker()
    enc.update(0, 2**20 - 5_000)
    s = enc.update(1600, 5_000)  # 10 ms across the wrap
    assert s.omega == pytest.approx(TWO_PI, rel=1e-12)
    assert s.dt == pytest.approx(0.01)


def test_long_run_unwraps_theta() -> None:
    """Ten full turns in 1600-count steps through the int32 wrap: theta = 20*pi."""
    enc = EncoderTracker()
    c, t = 2**31 - 800_000, 1_040_000
    enc.update(c, t)
    for _ in range(1000):
        c = ((c + 1600 + 2**31) % 2**32) - 2**31
        t = (t + 10_000) % 2**20
        s = enc.update(c, t)
        assert s.omega == pytest.approx(TWO_PI, rel=1e-12)
    assert s.theta == pytest.approx(10 * TWO_PI, rel=1e-12)


def test_configurable_counts_per_rev() -> None:
    enc = EncoderTracker(counts_per_rev=4096)
    enc.update(0, 0)
    s = enc.update(1024, 10_000)  # quarter turn in 10 ms
    assert s.omega == pytest.approx(157.07963267948966, rel=1e-12)  # 50*pi
    with pytest.raises(ValueError, match="counts_per_rev"):
        EncoderTracker(counts_per_rev=0)


def test_duplicate_timestamp_keeps_previous_omega() -> None:
    enc = EncoderTracker()
    enc.update(0, 0)
    enc.update(1600, 10_000)
    s = enc.update(1600, 10_000)
    assert s.omega == pytest.approx(TWO_PI, rel=1e-12)
    assert s.dt == 0.0


def test_reset_makes_next_sample_first() -> None:
    enc = EncoderTracker()
    enc.update(0, 0)
    enc.update(1600, 10_000)
    enc.reset()
    s = enc.update(999_999, 70_000)
    assert (s.theta, s.omega) == (0.0, 0.0)


def test_span_is_the_distance_between_interval_midpoints() -> None:
    """Velocities are interval averages: after a missed sample, two spans of 1.5 periods."""
    from stickslip_fw.core.encoder import EncoderTracker

    enc = EncoderTracker()
    spans = [enc.update(c, t).span for c, t in
             ((0, 0), (100, 10_000), (200, 20_000), (400, 40_000), (500, 50_000))]
    assert spans == pytest.approx([0.0, 0.0, 0.010, 0.015, 0.015])
