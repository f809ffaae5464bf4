"""The governed traction variant, transition by transition, against hand-computed numbers.

Parameters are chosen so the arithmetic is readable: period 0.01 s and sigma 100 rad/s make
eq. 15's denominator 1 + sigma dt = 2, so a_{k+1} = (a_k + 100 (w_{k+1} - w_k)) / 2; v_ref =
radius = 0.06 makes the governor's speed setpoint 1 rad/s, so err = 1 - w.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import pytest
from stickslip_fw.core.params import TractionParams, Variant, replace_validated
from stickslip_fw.core.traction import (
    GovernedState,
    RampState,
    TractionController,
    TractionState,
    governed_output,
    governed_step,
    traction_output,
    traction_step,
)

INC, DEC = RampState.INCREASING, RampState.DECREASING

P = TractionParams(
    variant="governed", period=0.01, sigma=100.0, alpha_max=5.0, alpha_min=-0.7,
    release=0.5, restick_alpha=-1.0, hold_time=0.05, k_i=10.0, k_slow=1.0, slow_band=0.75,
    v_ref=0.06, radius=0.06, gov_kp=2.0, gov_ki=4.0, tau_min=0.0, tau_max=10.0,
)


def step(x: GovernedState, w: float, p: TractionParams = P, periods: float = 1.0) -> GovernedState:
    return governed_step(p, x, w, periods)


# --------------------------------------------------------------------------- eq. 15 filter


def test_filter_value_after_a_step() -> None:
    x1 = step(GovernedState(), 0.1)
    assert x1.omega == 0.1
    assert x1.alpha_hat == pytest.approx((0.0 + 100 * 0.1) / 2)  # 5.0
    x2 = step(x1, 0.1)  # no change of speed: the filter decays by half
    assert x2.alpha_hat == pytest.approx(2.5)
    x3 = step(x2, 0.05)  # (2.5 + 100 * -0.05) / 2
    assert x3.alpha_hat == pytest.approx(-1.25)


def test_alpha_max_itself_is_no_breakaway() -> None:
    x1 = step(GovernedState(ceiling=4.0, tau=3.0), 0.1)  # a = 5.0, not > 5
    assert x1.state is INC and x1.tau_b == 0.0


# --------------------------------------------------------------------------- breakaway


def test_breakaway_sets_tau_b_ceiling_and_state() -> None:
    x0 = GovernedState(ceiling=4.0, tau=3.0, held=0.7)
    x1 = step(x0, 0.2)  # a = 100 * 0.2 / 2 = 10 > 5
    assert x1.alpha_hat == pytest.approx(10.0)
    assert x1.state is DEC
    assert x1.tau_b == 3.0  # the torque that was applied, not the ceiling
    assert x1.ceiling == 1.5  # release 0.5 * 3.0
    assert x1.held == 0.0
    # governor: err = 1 - 0.2 = 0.8, u = 2 * 0.8 + 4 * (0.8 * 0.01) = 1.632 > 1.5
    assert x1.tau == 1.5 and x1.limited
    assert x1.integral == 0.0  # held by the ceiling while the error pushes up: frozen


def test_no_breakaway_while_decreasing() -> None:
    x0 = GovernedState(state=DEC, ceiling=1.5, tau_b=3.0, tau=1.5)
    x1 = step(x0, 0.2)  # a = 10 again, but already DECREASING
    assert x1.state is DEC and x1.tau_b == 3.0 and x1.ceiling == 1.5
    assert x1.held == pytest.approx(0.01)


# --------------------------------------------------------------------------- DECREASING


def test_decreasing_holds_the_ceiling() -> None:
    x = GovernedState(omega=0.2, alpha_hat=10.0, state=DEC, ceiling=1.5, tau_b=3.0, tau=1.5)
    for k in range(1, 4):  # omega constant: a = 5, 2.5, 1.25, all above restick_alpha, no dip
        x = step(x, 0.2)
        assert x.state is DEC and x.ceiling == 1.5
        assert x.held == pytest.approx(0.01 * k)
    assert x.alpha_hat == pytest.approx(1.25)


def test_restick_needs_the_dip_first() -> None:
    # a_k = 0 (> restick_alpha = -1): rising to -0.5 is no re-stick, the deceleration never began
    x = GovernedState(omega=0.5, alpha_hat=0.0, state=DEC, ceiling=1.5, tau_b=3.0)
    x1 = step(x, 0.49)  # a = (0 - 1) / 2 = -0.5
    assert x1.alpha_hat == pytest.approx(-0.5) and x1.state is DEC
    # a_k = -2 (<= -1): a_{k+1} = (-2 + 100 * 0.01) / 2 = -0.5 > -1: re-stuck
    x = GovernedState(omega=0.5, alpha_hat=-2.0, state=DEC, ceiling=1.5, tau_b=3.0)
    x2 = step(x, 0.51)
    assert x2.alpha_hat == pytest.approx(-0.5) and x2.state is INC
    assert x2.ceiling == 1.5  # the ramp starts on the next period
    x3 = step(x2, 0.51)
    assert x3.state is INC and x3.ceiling == pytest.approx(1.6)  # k_i: + 10 * 0.01
    # still in the dip (a_{k+1} = -1.0 = restick_alpha, not above): DECREASING
    x = GovernedState(omega=0.5, alpha_hat=-2.0, state=DEC, ceiling=1.5, tau_b=3.0)
    x4 = step(x, 0.5)
    assert x4.alpha_hat == pytest.approx(-1.0) and x4.state is DEC
    # a_k exactly restick_alpha counts as the dip: (-1 + 100 * 0.01) / 2 = 0 > -1
    x = GovernedState(omega=0.5, alpha_hat=-1.0, state=DEC, ceiling=1.5, tau_b=3.0)
    assert step(x, 0.51).state is INC


def test_hold_time_exit() -> None:
    x = GovernedState(omega=0.5, alpha_hat=0.0, state=DEC, ceiling=1.5, tau_b=3.0, held=0.035)
    x1 = step(x, 0.5)  # held 0.045 < 0.05
    assert x1.state is DEC and x1.held == pytest.approx(0.045)
    x2 = step(x1, 0.5)  # held 0.055 >= 0.05
    assert x2.state is INC and x2.held == pytest.approx(0.055)
    x3 = step(x2, 0.5)
    assert x3.held == pytest.approx(0.055)  # only DECREASING counts
    assert x3.ceiling == pytest.approx(1.6)


# --------------------------------------------------------------------------- INCREASING


def test_k_i_before_any_breakaway() -> None:
    # tau_b = 0: no breakaway yet, k_i all the way (slow_band * 0 would otherwise be 0)
    x1 = step(GovernedState(omega=1.0, ceiling=5.0), 1.0)
    assert x1.ceiling == pytest.approx(5.1)


def test_k_i_below_and_k_slow_above_the_slow_band() -> None:
    # slow_band * tau_b = 0.75 * 4 = 3.0
    def ceil_after(c: float) -> float:
        return step(GovernedState(omega=1.0, ceiling=c, tau_b=4.0), 1.0).ceiling

    assert ceil_after(2.9) == pytest.approx(3.0)  # k_i: + 0.1
    assert ceil_after(2.95) == pytest.approx(3.05)  # slope chosen from the ceiling before
    assert ceil_after(3.0) == pytest.approx(3.01)  # at the band: k_slow, + 1 * 0.01
    assert ceil_after(3.5) == pytest.approx(3.51)
    assert ceil_after(4.5) == pytest.approx(4.51)  # past tau_b it keeps probing at k_slow


def test_ceiling_clamped_to_the_torque_limits() -> None:
    x1 = step(GovernedState(omega=1.0, ceiling=9.95), 1.0)
    assert x1.ceiling == 10.0  # tau_max
    p = replace_validated(P, tau_min=0.5)
    x2 = step(GovernedState(ceiling=4.0, tau=0.6), 0.2, p)  # breakaway: 0.5 * 0.6 = 0.3
    assert x2.state is DEC and x2.tau_b == 0.6
    assert x2.ceiling == 0.5  # raised to tau_min
    x3 = step(GovernedState(omega=1.0, ceiling=0.0), 1.0, p)  # below tau_min: raised too
    assert x3.ceiling == 0.5


# --------------------------------------------------------------------------- governor


def test_governor_p_and_i_terms() -> None:
    # err = 1 - 0.5 = 0.5; integral 0 + 0.5 * 0.01 = 0.005; u = 2 * 0.5 + 4 * 0.005 = 1.02
    x1 = step(GovernedState(omega=0.5, ceiling=5.0), 0.5)
    assert x1.integral == pytest.approx(0.005)
    assert x1.tau == pytest.approx(1.02) and not x1.limited
    # with an integral of 0.1 already: u = 1.0 + 4 * 0.105 = 1.42
    x2 = step(GovernedState(omega=0.5, ceiling=5.0, integral=0.1), 0.5)
    assert x2.integral == pytest.approx(0.105) and x2.tau == pytest.approx(1.42)
    # at the setpoint: only the integral term, u = 4 * 0.25 = 1.0
    x3 = step(GovernedState(omega=1.0, ceiling=5.0, integral=0.25), 1.0)
    assert x3.integral == pytest.approx(0.25) and x3.tau == pytest.approx(1.0)


def test_torque_is_min_of_governor_and_ceiling() -> None:
    # ceiling 0.4 + k_i 0.1 = 0.5 < u = 1.02: the ceiling wins, the integral is frozen
    x1 = step(GovernedState(omega=0.5, ceiling=0.4), 0.5)
    assert x1.ceiling == pytest.approx(0.5) and x1.tau == pytest.approx(0.5) and x1.limited
    assert x1.integral == 0.0
    # ceiling 1.9 + 0.1 = 2.0 > u = 1.02: the governor wins
    x2 = step(GovernedState(omega=0.5, ceiling=1.9), 0.5)
    assert x2.tau == pytest.approx(1.02) and not x2.limited


def test_no_windup_but_unwinding_at_the_ceiling() -> None:
    # err = 1 - 1.5 = -0.5 pulls down; u = -1 + 4 * (1.0 - 0.005) = 2.98 > ceiling 0.5
    x1 = step(GovernedState(omega=1.5, ceiling=0.4, integral=1.0), 1.5)
    assert x1.tau == pytest.approx(0.5) and x1.limited
    assert x1.integral == pytest.approx(0.995)  # unwinding is allowed


def test_no_windup_but_unwinding_at_tau_min() -> None:
    # err = 1 - 2 = -1; u = -2 + 4 * (-0.01) = -2.04 < tau_min 0: held, integral frozen
    x1 = step(GovernedState(omega=2.0, ceiling=5.0), 2.0)
    assert x1.tau == 0.0 and x1.limited and x1.integral == 0.0
    # integral -1, err = +0.5: u = 1 + 4 * (-0.995) = -2.98 < 0, held, but unwinding
    x2 = step(GovernedState(omega=0.5, ceiling=5.0, integral=-1.0), 0.5)
    assert x2.tau == 0.0 and x2.limited and x2.integral == pytest.approx(-0.995)
    # tau_min 0.3: the governor asks 0.2 -> 0.3
    p = replace_validated(P, tau_min=0.3)
    x3 = step(GovernedState(omega=1.0, ceiling=5.0, integral=0.05), 1.0, p)
    assert x3.tau == 0.3 and x3.limited and x3.integral == pytest.approx(0.05)


def test_tau_min_wins_over_the_ceiling() -> None:
    # the ceiling is kept >= tau_min, so the torque never drops below tau_min either
    p = replace_validated(P, tau_min=0.5)
    x1 = step(GovernedState(ceiling=4.0, tau=0.6), 0.2, p)
    assert x1.ceiling == 0.5 and x1.tau == 0.5 and x1.limited


# --------------------------------------------------------------------------- direction, periods


def test_direction_mirrors_everything() -> None:
    pn = replace_validated(P, direction=-1)
    seq = [0.2, 0.2, 0.1, 0.05, 0.3, 0.9, 1.2, 1.0, 0.4]
    xp = xn = GovernedState(ceiling=4.0, tau=3.0)
    for w in seq:
        xp, xn = step(xp, w), step(xn, -w, pn)
        assert xn == xp  # the state is in the mirrored frame: identical
        op, on = governed_output(P, xp), governed_output(pn, xn)
        assert on.torque == -op.torque and on.omega == -op.omega
        assert on.alpha_hat == -op.alpha_hat and on.state is op.state
        assert on.limited == op.limited
    # the hand-computed first step, reversed: breakaway from w = -0.2
    x1 = step(GovernedState(ceiling=4.0, tau=3.0), -0.2, pn)
    assert x1.omega == 0.2 and x1.state is DEC and x1.tau_b == 3.0 and x1.ceiling == 1.5
    o = governed_output(pn, x1)
    assert o.torque == -1.5 and o.omega == -0.2 and o.alpha_hat == pytest.approx(-10.0)


def test_missed_samples() -> None:
    # periods = 2: a = (0 + 100 * 0.09) / (1 + 100 * 0.01 * 2) = 3; ceiling + 10 * 0.02;
    # integral + 0.91 * 0.02; u = 2 * 0.91 + 4 * 0.0182 = 1.8928
    x1 = step(GovernedState(ceiling=5.0), 0.09, periods=2.0)
    assert x1.alpha_hat == pytest.approx(3.0)
    assert x1.ceiling == pytest.approx(5.2)
    assert x1.integral == pytest.approx(0.0182)
    assert x1.tau == pytest.approx(1.8928)
    # DECREASING counts both periods towards hold_time
    x = GovernedState(omega=0.5, state=DEC, ceiling=1.5, tau_b=3.0, held=0.02)
    x2 = step(x, 0.5, periods=3.0)
    assert x2.held == pytest.approx(0.05) and x2.state is INC
    # k_slow scales too
    x3 = step(GovernedState(omega=1.0, ceiling=3.5, tau_b=4.0), 1.0, periods=4.0)
    assert x3.ceiling == pytest.approx(3.54)


# --------------------------------------------------------------------------- controller wrapper


def test_controller_dispatch_and_set_params_restart() -> None:
    c = TractionController(P)
    assert c.x == GovernedState()
    o = c.step(0.1)
    assert isinstance(c.x, GovernedState) and c.x.omega == 0.1
    assert o == governed_output(P, c.x) == c.output()
    for w in (0.2, 0.3, 0.3):
        c.step(w)
    before = c.x
    assert before != GovernedState()
    c.set_params(replace_validated(P, release=0.6, gov_kp=1.0))  # tuning: keeps the state
    assert c.x is before
    c.set_params(replace_validated(P, release=0.6, gov_kp=1.0, direction=-1))  # restart
    assert c.x == GovernedState()
    c.step(-0.3)
    assert c.x != GovernedState()
    c.set_params(replace_validated(c.params, variant="literal"))  # restart, literal state
    assert c.x == TractionState()
    o = c.step(-0.1)  # literal, mirrored: a = 5, tau = k_i dt = 0.1 -> -0.1
    assert isinstance(c.x, TractionState) and o.torque == pytest.approx(-0.1)
    assert c.x.alpha_hat == pytest.approx(5.0)
    c.set_params(replace_validated(c.params, variant=Variant.GOVERNED))
    assert c.x == GovernedState()
    c.reset()
    assert c.x == GovernedState()


GOVERNED_KEYS = ("release", "restick_alpha", "hold_time", "k_slow", "slow_band", "v_ref",
                 "radius", "gov_kp", "gov_ki")


def test_literal_algorithm_ignores_the_governed_keys() -> None:
    base = TractionParams()
    other = replace_validated(base, release=0.2, restick_alpha=-5.0, hold_time=2.0, k_slow=7.0,
                              slow_band=0.3, v_ref=0.5, radius=0.1, gov_kp=9.0, gov_ki=9.0)
    assert {f.name for f in fields(TractionParams)} >= set(GOVERNED_KEYS)
    assert all(getattr(base, k) != getattr(other, k) for k in GOVERNED_KEYS)
    ca, cb = TractionController(base), TractionController(other)
    seq = [0.1, 0.1, 0.3, 0.6, 0.6, 0.5, 0.2, 0.2, 0.25, 0.3] * 3
    for w in seq:
        assert ca.step(w) == cb.step(w)
        assert ca.x == cb.x
    # and eq. 15 by hand for the first literal step: a = 5, st from a_0 = 0, tau = 4 * 0.01
    x1 = traction_step(base, TractionState(), 0.1)
    assert x1 == TractionState(0.1, 0.0, pytest.approx(5.0), INC, pytest.approx(0.04))  # type: ignore[arg-type]
    assert traction_output(base, x1).torque == pytest.approx(0.04)


# --------------------------------------------------------------------------- property


hyp = pytest.importorskip("hypothesis")
st = pytest.importorskip("hypothesis.strategies")

from stickslip_fw.config import ROBOT_TRACTION  # noqa: E402

PARAM_SETS = (
    ROBOT_TRACTION,
    P,
    replace_validated(P, tau_min=0.3, tau_max=2.0, hold_time=0.02, release=1.0),
    replace(ROBOT_TRACTION, tau_min=-1.0),  # a negative floor (braking allowed)
)


@hyp.settings(max_examples=200, deadline=None)
@hyp.given(
    which=st.integers(0, len(PARAM_SETS) - 1),
    direction=st.sampled_from((1, -1)),
    omegas=st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=80),
    periods=st.lists(st.sampled_from((1.0, 1.0, 1.0, 2.0, 3.5)), min_size=1, max_size=8),
)
def test_torque_and_ceiling_always_within_the_limits(
    which: int, direction: int, omegas: list[float], periods: list[float]
) -> None:
    p = replace_validated(PARAM_SETS[which], direction=direction)
    c = TractionController(p)
    for i, w in enumerate(omegas):
        o = c.step(w, periods[i % len(periods)])
        x = c.x
        assert isinstance(x, GovernedState)
        assert math.isfinite(o.torque)
        lo, hi = sorted((direction * p.tau_min, direction * p.tau_max))
        assert lo <= o.torque <= hi
        assert o.torque == direction * x.tau
        assert p.tau_min <= x.ceiling <= p.tau_max
        assert x.tau <= x.ceiling or x.tau == p.tau_min
        assert math.isfinite(x.integral) and x.held >= 0.0


def test_resume_after_a_gap_keeps_the_governed_variant() -> None:
    """A resume (after a stall, a safe action, a drive hold) must not turn the governed
    controller into the literal one: it keeps the ceiling, the breakaway memory and the
    integral, forgets the velocity memory and the acceleration estimate."""
    from stickslip_fw.core.traction import GovernedState, TractionController

    ctl = TractionController(ROBOT_TRACTION)
    for w in (0.0, 0.2, 0.5, 0.8, 1.0, 1.0):
        ctl.step(w)
    before = ctl.x
    assert isinstance(before, GovernedState)
    ctl.resume(0.3, 1.0)
    after = ctl.x
    assert isinstance(after, GovernedState)
    assert (after.omega, after.alpha_hat) == (0.3, 0.0)
    assert (after.ceiling, after.tau_b, after.integral, after.state, after.tau) == (
        before.ceiling, before.tau_b, before.integral, before.state, before.tau)
    # and the literal controller still resumes as before
    lit = TractionController(TractionParams())
    lit.step(0.5)
    lit.resume(0.2)
    assert lit.x.omega == 0.2 and lit.x.omega_prev == 0.2 and lit.x.alpha_hat == 0.0
