"""Validated, frozen controller parameters (pure: no I/O).

Defaults are Table 2 of Choi et al. (2007). ``alpha_min`` = -0.7 rad/s^2 is
**reconstructed**: the extraction dropped its minus sign, the text calls it a
"specific deceleration". ``tau_v`` (velocity adjust torque, Fig. 10) is
**reconstructed** as an additive constant, default 0.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import StrEnum
from typing import Any

from stickslip_fw.core import limits
from stickslip_fw.core.numbers import NumberError, finite_float, positive_float

#: [s] the paper's 10 ms tick: the default of ``[loop] period`` (stickslip_fw.config), the one
#: owner of the loop period; code that runs a loop takes it from the config, and every other
#: default period is this name, never a literal.
DEFAULT_PERIOD: float = 0.01


class ParameterError(ValueError):
    """A controller parameter is invalid; the message names the field."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class SwitchTiming(StrEnum):
    """When a detected acceleration changes the ramp.

    ``LITERAL``: eqs. 14-16 as printed: st_{k+1} from a_k, tau_{k+1} from st_k, so a
    detection turns the torque two samples after the velocity that caused it.
    ``IMMEDIATE``: a_{k+1}, then st_{k+1} from a_{k+1}, then tau_{k+1} from st_{k+1}
    (our measured variant; never the default).
    """

    LITERAL = "literal"
    IMMEDIATE = "immediate"


def _finite(name: str, value: Any) -> float:
    try:
        return finite_float(value)
    except NumberError as exc:
        raise ParameterError(name, str(exc)) from None


def _positive(name: str, value: Any) -> float:
    try:
        return positive_float(value)
    except NumberError as exc:
        raise ParameterError(name, str(exc)) from None


class Variant(StrEnum):
    """Which traction algorithm runs.

    ``LITERAL``: eqs. 14-16 (with ``switch``), unchanged. ``GOVERNED``: ours, for the robot
    (see :mod:`stickslip_fw.core.traction` and docs/controller.md): the stick-slip ramp as
    a torque ceiling (released to ``release`` x the breakaway torque on breakaway, held until
    the wheel has re-stuck, ramped up again) under a velocity governor toward the commanded
    wheel speed; the applied torque is the smaller of the two, never below ``tau_min``.
    ``SELFCAL``: the governed structure plus online per-wheel self-calibration: every
    stick-slip cycle measures the wheel's breakaway torque (~ static friction x N x r) and
    kinetic level (~ kinetic friction x N x r) from its own torque and encoder (the inertia
    ``wheel_j`` and damping ``wheel_b`` corrected), publishes them, and places the ceiling
    from them: released to ``release`` x the kinetic estimate, slow (``k_slow``) above
    ``slow_band`` x the breakaway estimate.
    """

    LITERAL = "literal"
    GOVERNED = "governed"
    SELFCAL = "selfcal"


def _bounded(obj: Any, table: Any) -> None:
    """Check every field that has a bound in ``table`` (limits.py: the one place)."""
    for name, bound in table.items():
        if hasattr(obj, name):
            try:
                bound.check(name, getattr(obj, name))
            except limits.BoundError as exc:
                raise ParameterError(name, exc.reason) from None


@dataclass(frozen=True, slots=True)
class TractionParams:
    """Stick-slip traction controller parameters (eqs. 14-16, Table 2)."""

    k_i: float = 4.0  # [Nm/s] torque increase slope
    k_d: float = 4.0  # [Nm/s] torque decrease slope
    alpha_max: float = 1.0  # [rad/s^2] breakaway threshold (st -> 2)
    alpha_min: float = -0.7  # [rad/s^2] re-stick threshold (st -> 3), reconstructed sign
    sigma: float = 100.0  # [rad/s] cut-off of the filtered derivative
    period: float = DEFAULT_PERIOD  # [s] controller sampling time dt
    tau_v: float = 0.0  # [Nm] velocity adjust torque, added to tau_k (reconstructed)
    tau_max: float = 10.0  # [Nm] upper limit of ramp state and applied torque
    tau_min: float = 0.0  # [Nm] lower limit of the ramp state (in the driving direction)
    direction: int = 1  # +1 forward, -1 reverse: the algorithm is mirrored
    switch: SwitchTiming = SwitchTiming.LITERAL
    variant: Variant = Variant.LITERAL
    # governed variant only:
    release: float = 0.7  # [-] ceiling after breakaway as a fraction of the breakaway torque
    restick_alpha: float = -0.3  # [rad/s^2] the deceleration after a breakaway has ended above this
    hold_time: float = 0.3  # [s] longest wait for the re-stick before ramping up again
    k_slow: float = 1.0  # [Nm/s] ceiling slope near the last breakaway torque
    slow_band: float = 0.9  # [-] ... above this fraction of it (k_i below)
    v_ref: float = 0.06  # [m/s] governor setpoint: wheel surface speed
    radius: float = 0.06  # [m] wheel radius for v_ref
    gov_kp: float = 1.0  # [Nm s/rad] governor proportional gain
    gov_ki: float = 3.0  # [Nm/rad] governor integral gain
    # selfcal variant only (it also uses the governed keys; there ``release`` is a fraction of
    # the kinetic estimate and ``slow_band`` a fraction of the breakaway estimate):
    wheel_j: float = 0.06  # [kg m^2] wheel inertia about its axle (rotor reflected), for J alpha
    wheel_b: float = 0.01  # [N m s] wheel module viscous damping, for B omega
    slide_speed: float = 0.02  # [m/s] surface speed above the stuck speed that counts as sliding

    def __post_init__(self) -> None:
        for name in ("k_i", "k_d", "sigma", "period", "hold_time", "k_slow", "radius", "wheel_j",
                     "slide_speed"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        for name in ("restick_alpha", "v_ref"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        for name in ("gov_kp", "gov_ki", "wheel_b"):
            v = _finite(name, getattr(self, name))
            if v < 0.0:
                raise ParameterError(name, f"must be >= 0, got {v}")
            object.__setattr__(self, name, v)
        for name in ("release", "slow_band"):
            v = _finite(name, getattr(self, name))
            if not 0.0 < v <= 1.0:
                raise ParameterError(name, f"must be in (0, 1], got {v}")
            object.__setattr__(self, name, v)
        for name in ("alpha_max", "alpha_min", "tau_v", "tau_min"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        object.__setattr__(self, "tau_max", _positive("tau_max", self.tau_max))
        _bounded(self, limits.TRACTION)
        if self.alpha_max <= self.alpha_min:
            raise ParameterError(
                "alpha_max", f"must be > alpha_min ({self.alpha_min}), got {self.alpha_max}"
            )
        if self.tau_min >= self.tau_max:
            raise ParameterError("tau_min",
                                 f"must be < tau_max ({self.tau_max}), got {self.tau_min}")
        if type(self.direction) is not int or self.direction not in (1, -1):
            raise ParameterError("direction", f"must be +1 or -1, got {self.direction!r}")
        try:
            object.__setattr__(self, "variant", Variant(self.variant))
        except ValueError:
            raise ParameterError(
                "variant", f"must be one of {[s.value for s in Variant]}, got {self.variant!r}"
            ) from None
        try:
            object.__setattr__(self, "switch", SwitchTiming(self.switch))
        except ValueError:
            raise ParameterError(
                "switch", f"must be one of {[s.value for s in SwitchTiming]}, got {self.switch!r}"
            ) from None


@dataclass(frozen=True, slots=True)
class PIDParams:
    """PID wheel-velocity controller (the paper's conventional baseline).

    The setpoint is a wheel surface speed ``v_ref`` [m/s] (60 mm/s in the paper),
    converted with ``radius`` [m]. Derivative acts on the measurement.
    """

    kp: float = 3.0  # [Nm/(rad/s)]
    ki: float = 30.0  # [Nm/rad]
    kd: float = 0.0  # [Nm s]
    v_ref: float = 0.06  # [m/s] wheel surface speed setpoint
    radius: float = 0.06  # [m] wheel radius for v_ref -> omega_ref
    period: float = DEFAULT_PERIOD  # [s]
    tau_max: float = 10.0  # [Nm] symmetric torque limit |tau| <= tau_max

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            v = _finite(name, getattr(self, name))
            if v < 0.0:
                raise ParameterError(name, f"must be >= 0, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "v_ref", _finite("v_ref", self.v_ref))
        for name in ("radius", "period", "tau_max"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        _bounded(self, limits.PID)
        if abs(self.omega_ref) > limits.OMEGA_ENCODABLE:
            raise ParameterError("v_ref", f"v_ref / radius must be within +-"
                                 f"{limits.OMEGA_ENCODABLE} rad/s (CTRL_TELEMETRY omega range), "
                                 f"got {self.omega_ref:g}")

    @property
    def omega_ref(self) -> float:
        """Wheel angular velocity setpoint [rad/s]."""
        return self.v_ref / self.radius


def replace_validated(params: Any, **changes: Any) -> Any:
    """Return a copy of a parameter dataclass with ``changes``; validation re-runs.

    Raises ParameterError for an unknown field or an invalid value.
    """
    names = {f.name for f in fields(params)}
    for key in changes:
        if key not in names:
            raise ParameterError(key, f"unknown parameter for {type(params).__name__}")
    values = {f.name: getattr(params, f.name) for f in fields(params)}
    values.update(changes)
    return type(params)(**values)
