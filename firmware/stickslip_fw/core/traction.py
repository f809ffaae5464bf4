"""Stick-slip traction controller, eqs. 14-16 of Choi et al. (2007). Pure.

State X_k = [w_k, w_{k-1}, a_k, st_k, tau_k], X_0 = [0, 0, 0, 3, 0]. At each
controller period the newly measured angular velocity w_{k+1} produces X_{k+1};
the output is Y = tau_{k+1} + tau_v, clamped to the torque limits.

Reverse driving mirrors the algorithm: with ``direction = -1`` the controller
sees -w and emits -tau, so "torque increasing" always means "more drive in the
commanded direction". All quantities in the state are in that mirrored frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import IntEnum

from stickslip_fw.core.governor import governor
from stickslip_fw.core.params import SwitchTiming, TractionParams, Variant
from stickslip_fw.core.selfcal import SelfcalState, selfcal_step


class RampState(IntEnum):
    """Torque ramp state st_k, with the paper's values."""

    DECREASING = 2
    INCREASING = 3


@dataclass(frozen=True, slots=True)
class TractionState:
    """X_k in the controller (direction-mirrored) frame."""

    omega: float = 0.0  # [rad/s] w_k
    omega_prev: float = 0.0  # [rad/s] w_{k-1}
    alpha_hat: float = 0.0  # [rad/s^2] a_k, filtered angular acceleration
    state: RampState = RampState.INCREASING  # st_k
    tau: float = 0.0  # [Nm] tau_k, the ramp torque (before tau_v)


@dataclass(frozen=True, slots=True)
class TractionOutput:
    """What one step commands, in the wheel's (unmirrored) frame."""

    torque: float  # [Nm] applied torque = clamp(dir * (tau_k + tau_v))
    omega: float  # [rad/s] measured velocity the step used
    alpha_hat: float  # [rad/s^2] filtered acceleration after the step
    state: RampState  # ramp state after the step
    limited: bool  # the ramp or the output hit a torque limit
    #: [Nm] the selfcal variant's friction estimates (0: none yet, or another variant):
    friction_s: float = 0.0  # breakaway torque ~ static friction x N x r
    friction_k: float = 0.0  # kinetic level ~ kinetic friction x N x r
    cycles: int = 0  # accepted stick-slip cycles of the selfcal variant


def _switch(p: TractionParams, a: float, st: RampState) -> RampState:
    if a > p.alpha_max:
        return RampState.DECREASING
    if a < p.alpha_min:
        return RampState.INCREASING
    return st


def traction_step(
    p: TractionParams, x: TractionState, omega_meas: float, periods: float = 1.0
) -> TractionState:
    """Eq. 15: X_{k+1} from X_k and the measured w_{k+1} [rad/s].

    The ramp torque tau_{k+1} is kept inside [tau_min, tau_max] (anti-windup);
    the literal switch timing uses a_k for st_{k+1} and st_k for tau_{k+1}.
    ``periods`` > 1 means samples were missed since w_k: the velocity difference then
    spans ``periods * dt``, and the backward-Euler filter takes one step of that length
    (with periods = 1 this is eq. 15 exactly). The ramp moves one step either way: the
    torque was held while the samples were missing.
    """
    w1 = p.direction * float(omega_meas)
    dt = p.period
    a1 = (x.alpha_hat + p.sigma * (w1 - x.omega)) / (1.0 + p.sigma * dt * periods)
    if p.switch is SwitchTiming.LITERAL:
        st1 = _switch(p, x.alpha_hat, x.state)
        ramp_state = x.state
    else:
        st1 = _switch(p, a1, x.state)
        ramp_state = st1
    if ramp_state is RampState.DECREASING:
        tau1 = x.tau - p.k_d * dt
    else:
        tau1 = x.tau + p.k_i * dt
    if tau1 > p.tau_max:
        tau1 = p.tau_max
    elif tau1 < p.tau_min:
        tau1 = p.tau_min
    return TractionState(w1, x.omega, a1, st1, tau1)


def traction_output(p: TractionParams, x: TractionState) -> TractionOutput:
    """Eq. 16 plus tau_v and the limits: the torque to command for state X_k."""
    raw = x.tau + p.tau_v
    out = min(max(raw, -p.tau_max), p.tau_max)
    limited = (out != raw or x.tau >= p.tau_max
               or (x.tau <= p.tau_min and x.state is RampState.DECREASING))
    d = p.direction
    return TractionOutput(d * out, d * x.omega, d * x.alpha_hat, x.state, limited)


# --------------------------------------------------------------------------- governed variant


@dataclass(frozen=True, slots=True)
class GovernedState:
    """State of the governed variant, in the controller (direction-mirrored) frame."""

    omega: float = 0.0  # [rad/s] w_k
    alpha_hat: float = 0.0  # [rad/s^2] a_k, eq. 15's filter
    state: RampState = RampState.INCREASING  # of the ceiling
    ceiling: float = 0.0  # [Nm] the stick-slip ramp: upper bound of the torque
    tau_b: float = 0.0  # [Nm] torque at the last breakaway (0: none yet)
    held: float = 0.0  # [s] time spent in DECREASING since the breakaway
    integral: float = 0.0  # [rad] governor integral of the speed error
    tau: float = 0.0  # [Nm] the applied torque (before the direction)
    limited: bool = False


def governed_step(
    p: TractionParams, x: GovernedState, omega_meas: float, periods: float = 1.0
) -> GovernedState:
    """One period of the governed variant, from the measured w_{k+1} [rad/s].

    1. a_{k+1} by eq. 15 (the same filter as the literal algorithm).
    2. Breakaway (a_{k+1} > alpha_max while INCREASING): remember tau_b = the torque that was
       applied, release the ceiling to ``release * tau_b``, DECREASING.
    3. DECREASING holds the ceiling until the deceleration has ended (a > restick_alpha after
       it went below, i.e. the wheel has re-stuck) or ``hold_time`` passed: INCREASING.
    4. INCREASING ramps the ceiling up at k_i, or k_slow above ``slow_band * tau_b``.
    5. The governor (PI on the speed error to v_ref / radius, integrating only when it is not
       held by the ceiling or the limits) asks for u; the torque is min(u, ceiling), kept in
       [tau_min, tau_max]. So the wheel never pushes harder than needed to keep its speed
       (rolling), and never harder than the stick-slip ramp allows (traction limit).
    """
    dt = p.period
    w1 = p.direction * float(omega_meas)
    a1 = (x.alpha_hat + p.sigma * (w1 - x.omega)) / (1.0 + p.sigma * dt * periods)
    st, ceiling, tau_b, held = x.state, x.ceiling, x.tau_b, x.held
    if st is RampState.INCREASING:
        if a1 > p.alpha_max:
            tau_b = x.tau
            ceiling = p.release * tau_b
            st, held = RampState.DECREASING, 0.0
        else:
            slope = p.k_slow if tau_b > 0.0 and ceiling >= p.slow_band * tau_b else p.k_i
            ceiling = ceiling + slope * dt * periods
    else:
        held += dt * periods
        if (a1 > p.restick_alpha and x.alpha_hat <= p.restick_alpha) or held >= p.hold_time:
            st = RampState.INCREASING
    ceiling = min(max(ceiling, p.tau_min), p.tau_max)
    tau, integral, limited = governor(p, w1, x.integral, dt, periods, ceiling)
    return GovernedState(w1, a1, st, ceiling, tau_b, held, integral, tau, limited)


def governed_output(p: TractionParams, x: GovernedState) -> TractionOutput:
    """The command of the governed variant for state ``x``."""
    d = p.direction
    return TractionOutput(d * x.tau, d * x.omega, d * x.alpha_hat, x.state, x.limited)


def selfcal_output(p: TractionParams, x: SelfcalState) -> TractionOutput:
    """The command of the selfcal variant for state ``x``, with its friction estimates [Nm]
    (magnitudes: the same in either direction)."""
    d = p.direction
    return TractionOutput(d * x.tau, d * x.omega, d * x.alpha_hat, RampState(x.state),
                          x.limited, x.tau_s_hat, x.tau_k_hat, x.cycles)


_State = TractionState | GovernedState | SelfcalState


class TractionController:
    """Stateful wrapper: ``step(omega)`` once per period returns the command.

    Runs the algorithm ``params.variant`` selects (literal eqs. 14-16 by default).
    """

    __slots__ = ("params", "x")

    def __init__(self, params: TractionParams | None = None) -> None:
        self.params = params if params is not None else TractionParams()
        self.x: _State = self._initial()

    def _initial(self) -> _State:
        v = self.params.variant
        if v is Variant.GOVERNED:
            return GovernedState()
        if v is Variant.SELFCAL:
            return SelfcalState()
        return TractionState()

    def reset(self) -> None:
        """Back to the initial state (X_0 = [0, 0, 0, 3, 0] for the literal algorithm)."""
        self.x = self._initial()

    def resume(self, omega_meas: float, torque: float | None = None) -> None:
        """Continue after a gap in the measurements (a stall, a drive watchdog hold).

        The ramp torque and state are kept (no torque jump: the ramp is continuous by
        construction, ``torque`` is not needed); the velocity memory is set to ``omega_meas``
        and the acceleration estimate to 0, so the next step sees no false acceleration.
        """
        w = self.params.direction * float(omega_meas)
        x = self.x
        if isinstance(x, GovernedState):
            # the governed variant keeps its ceiling, breakaway memory and governor integral
            self.x = replace(x, omega=w, alpha_hat=0.0)
        elif isinstance(x, SelfcalState):
            # ... and the selfcal one its estimates too; the friction filter restarts at the
            # last command, the peak history and this cycle's samples are dropped
            self.x = replace(x, omega=w, alpha_hat=0.0, tau_1=x.tau, tau_2=x.tau,
                             f_hat=x.tau, f_hist=(), w_hist=(), slide_run=0, k_sum=0.0,
                             k_n=0, peak_left=0, omega_stuck=w)
        else:
            self.x = TractionState(w, w, 0.0, x.state, x.tau)

    def set_params(self, params: TractionParams) -> None:
        """Swap parameters; a direction or variant change restarts from the initial state."""
        restart = (params.direction != self.params.direction
                   or params.variant != self.params.variant)
        self.params = params
        if restart:
            self.x = self._initial()

    def step(self, omega_meas: float, periods: float = 1.0) -> TractionOutput:
        """Advance with the measured w_{k+1} [rad/s]; return Y_{k+1}.

        ``periods``: controller periods since the previous measurement (see traction_step).
        """
        x = self.x
        if isinstance(x, GovernedState):
            self.x = x = governed_step(self.params, x, omega_meas, periods)
            return governed_output(self.params, x)
        if isinstance(x, SelfcalState):
            self.x = x = selfcal_step(self.params, x, omega_meas, periods)
            return selfcal_output(self.params, x)
        self.x = x = traction_step(self.params, x, omega_meas, periods)
        return traction_output(self.params, x)

    def output(self) -> TractionOutput:
        """The command for the current state without stepping (e.g. on a stale tick)."""
        x = self.x
        if isinstance(x, GovernedState):
            return governed_output(self.params, x)
        if isinstance(x, SelfcalState):
            return selfcal_output(self.params, x)
        return traction_output(self.params, x)
