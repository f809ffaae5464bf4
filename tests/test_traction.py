"""Stick-slip traction controller, eqs. 14-16 of Choi et al. (2007).

Every expected number below is worked out by hand and written as a literal; the
tests do not recompute the controller's formulas. With the Table 2 defaults
(sigma = 100 rad/s, dt = 0.01 s) the filter is a_{k+1} = (a_k + 100*(w_{k+1}-w_k)) / 2
and one ramp step is k_i*dt = k_d*dt = 0.04 Nm, which keeps the arithmetic easy.
"""

from __future__ import annotations

import random

import pytest
from stickslip_fw.core.params import SwitchTiming, TractionParams, replace_validated
from stickslip_fw.core.traction import (
    RampState,
    TractionController,
    TractionState,
    traction_output,
    traction_step,
)

INC, DEC = RampState.INCREASING, RampState.DECREASING
P = TractionParams()  # Table 2
EPS = 1e-12


def approx(v: float | list[float]) -> object:
    return pytest.approx(v, abs=EPS, rel=0)


def run(ctl: TractionController, omegas: list[float]) -> tuple[list[float], list[float], list[int]]:
    torques, alphas, states = [], [], []
    for w in omegas:
        r = ctl.step(w)
        torques.append(r.torque)
        alphas.append(r.alpha_hat)
        states.append(int(r.state))
    return torques, alphas, states


# -- initial state ------------------------------------------------------------------------


def test_initial_state_is_x0() -> None:
    x = TractionState()
    assert (x.omega, x.omega_prev, x.alpha_hat, int(x.state), x.tau) == (0.0, 0.0, 0.0, 3, 0.0)
    ctl = TractionController()
    assert ctl.x == TractionState()
    out = ctl.output()
    assert out.torque == 0.0
    assert out.state is INC
    assert int(RampState.DECREASING) == 2 and int(RampState.INCREASING) == 3


def test_reset_returns_to_x0() -> None:
    ctl = TractionController()
    run(ctl, [0.0, 0.3, 0.9, 0.2])
    assert ctl.x != TractionState()
    ctl.reset()
    assert ctl.x == TractionState()


def test_first_step_from_x0() -> None:
    x1 = traction_step(P, TractionState(), 0.0)
    assert x1 == TractionState(0.0, 0.0, 0.0, INC, approx(0.04))


# -- switching: st_{k+1} from a_k, strict inequalities ------------------------------------


@pytest.mark.parametrize("st_k", [INC, DEC])
def test_switch_to_decreasing_above_alpha_max(st_k: RampState) -> None:
    x = TractionState(omega=1.0, omega_prev=1.0, alpha_hat=1.0001, state=st_k, tau=1.0)
    assert traction_step(P, x, 1.0).state is DEC


@pytest.mark.parametrize("st_k", [INC, DEC])
def test_switch_to_increasing_below_alpha_min(st_k: RampState) -> None:
    x = TractionState(omega=1.0, omega_prev=1.0, alpha_hat=-0.7001, state=st_k, tau=1.0)
    assert traction_step(P, x, 1.0).state is INC


@pytest.mark.parametrize("a_k", [1.0, -0.7, 0.0, 0.9999, -0.6999])
@pytest.mark.parametrize("st_k", [INC, DEC])
def test_state_unchanged_between_and_at_thresholds(a_k: float, st_k: RampState) -> None:
    """alpha_min <= a_k <= alpha_max keeps st: both comparisons are strict."""
    x = TractionState(omega=1.0, omega_prev=1.0, alpha_hat=a_k, state=st_k, tau=1.0)
    assert traction_step(P, x, 1.0).state is st_k


def test_switch_uses_previous_alpha_not_new_one() -> None:
    """Literal timing: a huge new acceleration does not switch st in the same step."""
    x = TractionState(omega=0.0, omega_prev=0.0, alpha_hat=0.0, state=INC, tau=1.0)
    x1 = traction_step(P, x, 1.0)  # a_{k+1} = (0 + 100*1)/2 = 50
    assert x1.alpha_hat == approx(50.0)
    assert x1.state is INC


# -- ramp: tau_{k+1} from st_k --------------------------------------------------------------


def test_ramp_up_in_state_3() -> None:
    x = TractionState(omega=1.0, omega_prev=1.0, alpha_hat=0.0, state=INC, tau=1.0)
    assert traction_step(P, x, 1.0).tau == approx(1.04)
    p = TractionParams(k_i=2.5, k_d=4.0)
    assert traction_step(p, x, 1.0).tau == approx(1.025)


def test_ramp_down_in_state_2() -> None:
    x = TractionState(omega=1.0, omega_prev=1.0, alpha_hat=0.0, state=DEC, tau=1.0)
    assert traction_step(P, x, 1.0).tau == approx(0.96)
    p = TractionParams(k_i=4.0, k_d=7.0)
    assert traction_step(p, x, 1.0).tau == approx(0.93)


def test_ramp_uses_old_state_even_when_state_switches() -> None:
    """st_k = 3 and a_k > alpha_max: st_{k+1} = 2 but tau_{k+1} still goes up."""
    x = TractionState(omega=1.0, omega_prev=1.0, alpha_hat=2.0, state=INC, tau=1.0)
    x1 = traction_step(P, x, 1.0)
    assert x1.state is DEC
    assert x1.tau == approx(1.04)


# -- the two-sample delay, and the immediate variant ----------------------------------------

JUMP = [0.0, 0.0, 0.05, 0.05, 0.05, 0.05, 0.0, 0.0, 0.0]
#  step:  1     2     3     4     5     6     7    8    9


def test_literal_two_sample_delay_full_cycle() -> None:
    """Jump of w at step 3 -> first torque decrease at step 5; drop at step 7 -> rise at 9.

    a:   0, 0, (0+5)/2=2.5, 1.25, 0.625, 0.3125, (0.3125-5)/2=-2.34375, -1.171875, -0.5859375
    st:  3, 3, 3 (a_2=0), 2 (a_3=2.5), 2, 2 (a_5 between), 2 (a_6 between), 3 (a_7<-0.7), 3
    tau: 0.04, 0.08, 0.12, 0.16 (st_3=3), 0.12 (st_4=2), 0.08, 0.04, 0.00 (st_7=2), 0.04 (st_8=3)
    """
    torques, alphas, states = run(TractionController(P), JUMP)
    assert alphas == approx([0.0, 0.0, 2.5, 1.25, 0.625, 0.3125, -2.34375, -1.171875, -0.5859375])
    assert states == [3, 3, 3, 2, 2, 2, 2, 3, 3]
    assert torques == approx([0.04, 0.08, 0.12, 0.16, 0.12, 0.08, 0.04, 0.0, 0.04])
    # the direction change: increments up to step 4 positive, step 5 the first negative one
    assert torques[3] > torques[2] and torques[4] < torques[3]


def test_immediate_variant_has_no_switch_delay() -> None:
    """IMMEDIATE: a_{k+1}, st_{k+1} from a_{k+1}, tau_{k+1} from st_{k+1}.

    The step that sees the jump (3) already ramps down: the torque turns at step 3,
    two samples before the literal version (step 5); the rise after the drop at step 7
    happens at step 7 instead of 9.
    st:  3, 3, 2 (a_3=2.5), 2, 2, 2, 3 (a_7=-2.34375), 3, 3
    tau: 0.04, 0.08, 0.04, 0.00, 0.00 (held at tau_min), 0.00, 0.04, 0.08, 0.12
    """
    p = TractionParams(switch=SwitchTiming.IMMEDIATE)
    torques, alphas, states = run(TractionController(p), JUMP)
    assert alphas == approx([0.0, 0.0, 2.5, 1.25, 0.625, 0.3125, -2.34375, -1.171875, -0.5859375])
    assert states == [3, 3, 2, 2, 2, 2, 3, 3, 3]
    assert torques == approx([0.04, 0.08, 0.04, 0.0, 0.0, 0.0, 0.04, 0.08, 0.12])


def test_literal_is_the_default() -> None:
    assert TractionParams().switch is SwitchTiming.LITERAL


# -- the filter -------------------------------------------------------------------------------


def test_filter_formula_with_numbers() -> None:
    # sigma=50, dt=0.01: (0.3 + 50*(2.03-2.0)) / (1 + 0.5) = 1.8/1.5 = 1.2
    p = TractionParams(sigma=50.0)
    x = TractionState(omega=2.0, omega_prev=1.9, alpha_hat=0.3, state=INC, tau=0.5)
    x1 = traction_step(p, x, 2.03)
    assert x1.alpha_hat == pytest.approx(1.2, abs=1e-12)
    assert (x1.omega, x1.omega_prev) == (2.03, 2.0)
    # defaults: (-0.4 + 100*(0.99-1.0)) / 2 = -0.7
    x = TractionState(omega=1.0, omega_prev=1.0, alpha_hat=-0.4, state=DEC, tau=0.5)
    assert traction_step(P, x, 0.99).alpha_hat == pytest.approx(-0.7, abs=1e-12)
    # sigma=200, dt=0.005: (1.0 + 200*(0.5-0.4)) / (1 + 1) = 21/2 = 10.5
    p = TractionParams(sigma=200.0, period=0.005)
    x = TractionState(omega=0.4, omega_prev=0.0, alpha_hat=1.0, state=INC, tau=0.0)
    assert traction_step(p, x, 0.5).alpha_hat == pytest.approx(10.5, abs=1e-12)


def test_constant_acceleration_converges_to_alpha() -> None:
    """w_k = 0.5*k*dt: the error halves every step (1/(1+sigma*dt) = 1/2)."""
    ctl = TractionController(P)
    alpha, dt = 0.5, 0.01
    first = [ctl.step(alpha * dt * k).alpha_hat for k in range(1, 4)]
    assert first == approx([0.25, 0.375, 0.4375])
    for k in range(4, 80):
        r = ctl.step(alpha * dt * k)
    assert abs(r.alpha_hat - 0.5) < 1e-9
    assert r.state is INC  # 0.5 is between the thresholds: ramp keeps rising


def test_filter_fixed_point_is_exact() -> None:
    """a = alpha solves a = (a + sigma*alpha*dt)/(1+sigma*dt) exactly, no bias.

    sigma=64, dt=1/16 and alpha=0.5 are exact binary numbers: (0.5 + 64/32)/5 == 0.5.
    """
    p = TractionParams(sigma=64.0, period=0.0625)
    x = TractionState(omega=3.0, omega_prev=3.0 - 0.03125, alpha_hat=0.5, state=INC, tau=0.0)
    for k in range(1, 50):
        x = traction_step(p, x, 3.0 + 0.03125 * k)
        assert x.alpha_hat == 0.5


# -- tau_v, output limits, anti-windup ---------------------------------------------------------


def test_tau_v_added_to_output() -> None:
    ctl = TractionController(TractionParams(tau_v=0.5))
    r = ctl.step(0.0)
    assert r.torque == approx(0.54)
    assert ctl.x.tau == approx(0.04)  # tau_v is not part of the ramp state
    r = ctl.step(0.0)
    assert r.torque == approx(0.58)
    assert not r.limited


def test_negative_tau_v() -> None:
    ctl = TractionController(TractionParams(tau_v=-0.25))
    assert ctl.step(0.0).torque == approx(-0.21)


def test_output_clamped_to_tau_max() -> None:
    p = TractionParams(tau_max=1.0, tau_v=0.9)
    x = TractionState(omega=0.0, omega_prev=0.0, alpha_hat=0.0, state=INC, tau=0.2)
    out = traction_output(p, x)  # raw 1.1
    assert out.torque == 1.0
    assert out.limited
    p = TractionParams(tau_max=1.0, tau_v=-1.5)
    out = traction_output(p, x)  # raw -1.3
    assert out.torque == -1.0
    assert out.limited
    p = TractionParams(tau_max=1.0, tau_v=0.3)
    out = traction_output(p, x)  # raw 0.5: inside
    assert out.torque == approx(0.5)
    assert not out.limited


def test_ramp_anti_windup_at_tau_max() -> None:
    """The ramp stops at tau_max, so it comes off the limit as soon as it turns down.

    tau: 0.04, 0.08, 0.1, 0.1, 0.1, 0.1 | jump at 7: 0.1 (st_6=3), 0.1 (st_7=3), 0.06, 0.02
    (a naive ramp would sit at 0.28 and need five decrements before leaving 0.1).
    """
    ctl = TractionController(TractionParams(tau_max=0.1))
    torques, _, states = run(ctl, [0.0] * 6 + [0.05] * 4)
    assert torques == approx([0.04, 0.08, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.06, 0.02])
    assert states == [3, 3, 3, 3, 3, 3, 3, 2, 2, 2]
    assert ctl.x.tau == approx(0.02)


def test_ramp_limited_flag_at_tau_max() -> None:
    ctl = TractionController(TractionParams(tau_max=0.1))
    flags = [ctl.step(0.0).limited for _ in range(4)]
    assert flags == [False, False, True, True]


def test_ramp_anti_windup_at_tau_min() -> None:
    """Decreasing below tau_min stops at tau_min; a later rise starts from there.

    start st=2, tau=0.02; w = 0,0,0 -> tau 0, 0, 0; w = -0.02 x3:
    a = -1.0 (st stays 2, a_k=0), -0.5 (st -> 3 from -1.0), -0.25 (st 3)
    tau = 0, 0 (st_k=2), 0.04 (st_k=3)
    """
    x = TractionState(omega=0.0, omega_prev=0.0, alpha_hat=0.0, state=DEC, tau=0.02)
    ctl = TractionController(P)
    ctl.x = x
    torques, alphas, states = run(ctl, [0.0, 0.0, 0.0, -0.02, -0.02, -0.02])
    assert torques == approx([0.0, 0.0, 0.0, 0.0, 0.0, 0.04])
    assert alphas == approx([0.0, 0.0, 0.0, -1.0, -0.5, -0.25])
    assert states == [2, 2, 2, 2, 3, 3]


def test_nonzero_tau_min() -> None:
    p = TractionParams(tau_min=0.1)
    x = TractionState(omega=0.0, omega_prev=0.0, alpha_hat=0.0, state=DEC, tau=0.12)
    x = traction_step(p, x, 0.0)
    assert x.tau == approx(0.1)
    x = traction_step(p, x, 0.0)
    assert x.tau == approx(0.1)
    assert traction_output(p, x).limited


# -- reverse driving ------------------------------------------------------------------------


def test_reverse_hand_values() -> None:
    """direction=-1 with w = -JUMP: the forward numbers with flipped signs."""
    ctl = TractionController(TractionParams(direction=-1))
    torques, alphas, states = run(ctl, [-w for w in JUMP])
    assert torques == approx([-0.04, -0.08, -0.12, -0.16, -0.12, -0.08, -0.04, 0.0, -0.04])
    assert alphas == approx([0.0, 0.0, -2.5, -1.25, -0.625, -0.3125, 2.34375, 1.171875, 0.5859375])
    assert states == [3, 3, 3, 2, 2, 2, 2, 3, 3]


@pytest.mark.parametrize("switch", list(SwitchTiming))
def test_reverse_mirrors_forward_exactly(switch: SwitchTiming) -> None:
    rng = random.Random(20070101)
    w, omegas = 0.0, []
    for k in range(3000):
        w += rng.gauss(0.0, 0.004)
        if k % 97 == 50:
            w += rng.choice([-1, 1]) * rng.uniform(0.02, 0.2)  # slips and re-sticks
        omegas.append(w)
    fwd_p = TractionParams(tau_v=0.3, tau_max=2.0, tau_min=-0.5, switch=switch)
    rev_p = replace_validated(fwd_p, direction=-1)
    fwd, rev = TractionController(fwd_p), TractionController(rev_p)
    n_switch = 0
    for w in omegas:
        a, b = fwd.step(w), rev.step(-w)
        assert b.torque == -a.torque
        assert b.alpha_hat == -a.alpha_hat
        assert b.omega == -a.omega
        assert b.state is a.state
        assert b.limited == a.limited
        n_switch += a.state is DEC
    assert 0 < n_switch < len(omegas)  # the sequence exercised both ramp directions


def test_direction_change_resets_to_x0() -> None:
    ctl = TractionController(P)
    run(ctl, [0.0, 0.0, 0.05, 0.05])
    assert ctl.x != TractionState()
    ctl.set_params(replace_validated(P, direction=-1))
    assert ctl.x == TractionState()
    assert ctl.params.direction == -1
    assert ctl.step(0.0).torque == approx(-0.04)


def test_same_direction_set_params_keeps_state() -> None:
    ctl = TractionController(P)
    run(ctl, [0.0, 0.0])
    x = ctl.x
    ctl.set_params(replace_validated(P, k_i=8.0))
    assert ctl.x == x
    assert ctl.step(0.0).torque == approx(0.16)  # 0.08 + 8*0.01


def test_missed_samples_do_not_fake_an_acceleration_jump() -> None:
    """After a gap, the filter takes one backward-Euler step of the gap's length."""
    p = TractionParams(alpha_max=100.0)  # never switch: look at the filter only
    alpha = 0.8  # [rad/s^2], just below the default alpha_max of 1
    full, gappy = TractionController(p), TractionController(p)
    for k in range(1, 301):
        full.step(alpha * k * p.period)
    for k in range(1, 301):
        if k in (150, 151):
            continue  # two samples missing
        gappy.step(alpha * k * p.period, periods=3 if k == 152 else 1)
    # constant acceleration: both settle to exactly alpha, the gap leaves no spike
    assert full.x.alpha_hat == pytest.approx(alpha, abs=1e-9)
    assert gappy.x.alpha_hat == pytest.approx(alpha, abs=1e-9)
    # and right after the gap the estimate is still alpha
    g2 = TractionController(p)
    for k in range(1, 150):
        g2.step(alpha * k * p.period)
    out = g2.step(alpha * 152 * p.period, periods=3)
    assert out.alpha_hat == pytest.approx(alpha, rel=1e-6)
    g3 = TractionController(p)
    for k in range(1, 150):
        g3.step(alpha * k * p.period)
    naive = g3.step(alpha * 152 * p.period)
    # a one-period step over a three-period difference: (0.8 + 100 * 0.024) / 2 = 1.6,
    # above the default alpha_max of 1: a false breakaway
    assert naive.alpha_hat == pytest.approx(1.6, abs=1e-9)
