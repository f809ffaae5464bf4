"""Encoder maths: counts to angle and velocity, with wraparound. Pure.

Counts per wheel revolution = encoder lines x quadrature x gear ratio
(:func:`counts_per_rev`; ``[drives]`` of the robot config). The default,
:data:`COUNTS_PER_REV` = 160,000: 500-line encoder, x4 quadrature, 80:1
harmonic drive. Counts are int32 and wrap; drive sample timestamps are
unsigned microseconds of ``time_bits`` bits (20 in the DBC) and wrap too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

ENCODER_LINES = 500  # [lines/motor rev] default encoder
QUADRATURE = 4  # [counts/line] x4 quadrature decoding
GEAR_RATIO = 80  # [motor rev/wheel rev] default gearhead


def counts_per_rev(lines: int, quadrature: int, gear_ratio: float) -> int:
    """Encoder counts per wheel revolution [counts/rev] = lines x quadrature x gear ratio.

    ValueError unless the product is a positive integer (a fractional count per revolution
    would drift).
    """
    c = lines * quadrature * gear_ratio
    n = round(c)
    if n <= 0 or abs(c - n) > 1e-9 * max(1.0, abs(c)):
        raise ValueError(f"counts per revolution {lines} x {quadrature} x {gear_ratio!r} = "
                         f"{c!r}: must be a positive integer")
    return n


COUNTS_PER_REV = counts_per_rev(ENCODER_LINES, QUADRATURE, GEAR_RATIO)  # 160,000
INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
TIME_BITS = 20


def wrap_int32(x: int) -> int:
    """Wrap an integer into int32 two's complement range."""
    return ((x - INT32_MIN) & 0xFFFFFFFF) + INT32_MIN


def count_delta(new: int, old: int) -> int:
    """Signed count difference new - old across an int32 wrap [counts]."""
    return wrap_int32(new - old)


def time_delta_us(new: int, old: int, bits: int = TIME_BITS) -> int:
    """Elapsed drive time new - old [us] for a ``bits``-bit wrapping timestamp."""
    return (new - old) & ((1 << bits) - 1)


def counts_to_rad(counts: int, counts_per_rev: int = COUNTS_PER_REV) -> float:
    """Wheel angle [rad] for a count (or count difference)."""
    return counts * (2.0 * math.pi / counts_per_rev)


@dataclass(frozen=True, slots=True)
class EncoderSample:
    """Result of one encoder update."""

    theta: float  # [rad] unwrapped wheel angle since the first sample
    omega: float  # [rad/s] count difference over the drive's sample-time difference
    dt: float  # [s] drive time since the previous sample (0 on the first)
    span: float  # [s] time between this velocity and the previous one (0 on the first
    #              two samples): each velocity is an interval average, so this is the
    #              distance between interval midpoints, (dt_prev + dt) / 2


class EncoderTracker:
    """Turns (count, sample_time_us) pairs into unwrapped angle and velocity.

    Velocity uses the drive's own timestamps, so host receive jitter does not
    become velocity noise. A zero time difference (duplicate sample) keeps the
    previous velocity.
    """

    __slots__ = ("_count", "_dt_prev", "_omega", "_t_us", "counts_per_rev", "theta", "time_bits")

    def __init__(self, counts_per_rev: int = COUNTS_PER_REV, time_bits: int = TIME_BITS) -> None:
        if counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev: must be > 0, got {counts_per_rev}")
        self.counts_per_rev = counts_per_rev
        self.time_bits = time_bits
        self.reset()

    def reset(self) -> None:
        """Forget the history; the next sample is a first sample."""
        self._count: int | None = None
        self._t_us = 0
        self._omega = 0.0
        self._dt_prev = 0.0
        self.theta = 0.0

    def update(self, count: int, sample_time_us: int) -> EncoderSample:
        """Feed one drive sample; returns angle [rad] and velocity [rad/s]."""
        if self._count is None:
            self._count = count
            self._t_us = sample_time_us
            return EncoderSample(0.0, 0.0, 0.0, 0.0)
        dc = count_delta(count, self._count)
        dt_us = time_delta_us(sample_time_us, self._t_us, self.time_bits)
        self._count = count
        self._t_us = sample_time_us
        dtheta = dc * (2.0 * math.pi / self.counts_per_rev)
        self.theta += dtheta
        dt = dt_us * 1e-6
        if dt_us > 0:
            self._omega = dtheta / dt
        span = 0.5 * (self._dt_prev + dt) if self._dt_prev > 0.0 else 0.0
        self._dt_prev = dt
        return EncoderSample(self.theta, self._omega, dt, span)
