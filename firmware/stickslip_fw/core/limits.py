"""Every parameter's bounds, in one place (pure: no I/O).

Each bound is the intersection of what is physically plausible for this robot and what the
CAN frames can encode. The config loader (``[traction]``, ``[velocity]``, ``[loop]``,
``[emulator]``, ``[tuning]``), the tuning path (``TUNE_REQUEST``, through the parameter
classes) and the CLI (``stickslip tune set``) all check against these tables, so a value
refused at one entry is refused at every entry, with the same reason.

The encodable torque range is that of ``DRIVE_COMMAND_n.torque`` in the DBC (int16, 0.001 Nm:
+-32.767 Nm); :class:`~stickslip_fw.wire.frames.CanAdapter` checks at start-up that the DBC
it loads can encode at least :data:`TORQUE_ENCODABLE`, so the two cannot drift apart.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

__all__ = [
    "BITRATE_RANGE",
    "LOOP",
    "PID",
    "TORQUE_ENCODABLE",
    "TRACTION",
    "TUNING",
    "Bound",
    "BoundError",
    "bound_for",
]

#: [Nm] largest |torque| a DRIVE_COMMAND can carry (DBC: 16 bit signed, 0.001 Nm).
TORQUE_ENCODABLE = 32.767
#: [rad/s^2] largest |alpha| CTRL_TELEMETRY can carry (16 bit signed, 0.01 rad/s^2).
ALPHA_ENCODABLE = 327.67
#: [rad/s] largest |omega| CTRL_TELEMETRY can carry (16 bit signed, 0.001 rad/s).
OMEGA_ENCODABLE = 32.767


class BoundError(ValueError):
    """A value is outside its bound; ``reason`` is the human part of the message."""

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"{name}: {reason}")
        self.field = name
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Bound:
    """A closed (or half-open) numeric interval with a unit and the reason for it."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False  # lo itself is not allowed (e.g. "> 0")
    why: str = ""
    integer: bool = False

    def describe(self) -> str:
        lo = f"({self.lo:g}" if self.lo_open else f"[{self.lo:g}"
        return f"{lo}, {self.hi:g}]" + (f" {self.unit}" if self.unit else "")

    def check(self, name: str, value: Any) -> float:
        """The value as float (int if ``integer``); BoundError naming ``name`` otherwise."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            kind = "an integer" if self.integer else "a number"
            raise BoundError(name, f"must be {kind}, got {value!r}")
        if self.integer and not isinstance(value, int):
            raise BoundError(name, f"must be an integer, got {value!r}")
        try:
            v = float(value)
        except OverflowError:
            raise BoundError(name, f"must be finite, got {value!r}") from None
        if not math.isfinite(v):
            raise BoundError(name, f"must be finite, got {value!r}")
        low_bad = v <= self.lo if self.lo_open else v < self.lo
        if low_bad or v > self.hi:
            why = f" ({self.why})" if self.why else ""
            raise BoundError(name, f"must be in {self.describe()}{why}, got {value!r}")
        return int(value) if self.integer else v


_TQ = f"DRIVE_COMMAND torque encodes +-{TORQUE_ENCODABLE} Nm"


def _table(d: dict[str, Bound]) -> Mapping[str, Bound]:
    return MappingProxyType(d)


#: Stick-slip traction controller (TractionParams; ``period`` is the loop period).
TRACTION = _table({
    "k_i": Bound(0.0, 1000.0, "Nm/s", lo_open=True),
    "k_d": Bound(0.0, 1000.0, "Nm/s", lo_open=True),
    "alpha_max": Bound(-ALPHA_ENCODABLE, ALPHA_ENCODABLE, "rad/s^2",
                       why="CTRL_TELEMETRY alpha_hat range"),
    "alpha_min": Bound(-ALPHA_ENCODABLE, ALPHA_ENCODABLE, "rad/s^2",
                       why="CTRL_TELEMETRY alpha_hat range"),
    "sigma": Bound(0.0, 10_000.0, "rad/s", lo_open=True),
    "period": Bound(0.001, 1.0, "s"),
    "tau_v": Bound(-TORQUE_ENCODABLE, TORQUE_ENCODABLE, "Nm", why=_TQ),
    "tau_max": Bound(0.0, TORQUE_ENCODABLE, "Nm", lo_open=True, why=_TQ),
    "tau_min": Bound(-TORQUE_ENCODABLE, TORQUE_ENCODABLE, "Nm", why=_TQ),
    # the governed variant's own parameters
    "release": Bound(0.0, 1.0, lo_open=True),
    "restick_alpha": Bound(-ALPHA_ENCODABLE, 0.0, "rad/s^2", why="a deceleration"),
    "hold_time": Bound(0.0, 10.0, "s", lo_open=True),
    "k_slow": Bound(0.0, 1000.0, "Nm/s", lo_open=True),
    "slow_band": Bound(0.0, 1.0, lo_open=True),
    "v_ref": Bound(-1.0, 1.0, "m/s", why="wheel surface speed of a stair climber"),
    "radius": Bound(0.01, 1.0, "m"),
    "gov_kp": Bound(0.0, 1000.0, "Nm/(rad/s)"),
    "gov_ki": Bound(0.0, 10_000.0, "Nm/rad"),
    # the selfcal variant's own parameters
    "wheel_j": Bound(0.0, 100.0, "kg m^2", lo_open=True),
    "wheel_b": Bound(0.0, 100.0, "N m s"),
    "slide_speed": Bound(0.0, 1.0, "m/s", lo_open=True),
})

#: PID velocity controller (PIDParams).
PID = _table({
    "kp": Bound(0.0, 1000.0, "Nm/(rad/s)"),
    "ki": Bound(0.0, 10_000.0, "Nm/rad"),
    "kd": Bound(0.0, 100.0, "Nm s"),
    "v_ref": Bound(-1.0, 1.0, "m/s", why="wheel surface speed of a stair climber"),
    "radius": Bound(0.01, 1.0, "m"),
    "period": Bound(0.001, 1.0, "s"),
    "tau_max": Bound(0.0, TORQUE_ENCODABLE, "Nm", lo_open=True, why=_TQ),
})

#: ``[loop]`` (cross-field rules, e.g. collect_deadline < period, live in the config loader).
LOOP = _table({
    "period": Bound(0.001, 1.0, "s", why="1 ms .. 1 s tick"),
    "collect_deadline": Bound(0.0, 1.0, "s", lo_open=True),
    "stale_limit": Bound(0.001, 1.0, "s", why="a wheel without feedback must reach its safe "
                                                "action within 1 s"),
    "spin_us": Bound(0, 5000, "us", integer=True),
})

#: ``[tuning]``: tuning over CAN.
TUNING = _table({
    "rate": Bound(0.0, 100.0, "requests/s", lo_open=True),
    "burst": Bound(1, 100, "requests", integer=True),
})

_BY_SECTION = {"traction": TRACTION, "velocity": PID, "loop": LOOP, "tuning": TUNING}


def bound_for(section: str, name: str) -> Bound | None:
    """The bound of ``[section] name`` (None if that key has none)."""
    return _BY_SECTION.get(section, {}).get(name)

#: [bit/s] the bit rates a CAN bus may be given (config ``[bus]`` and the CLI's -b /
#: --data-bitrate)
BITRATE_RANGE = (1, 10_000_000)
