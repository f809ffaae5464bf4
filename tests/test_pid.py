"""PID velocity controller (the paper's baseline), hand-computed numbers.

Default setpoint: v_ref = 0.06 m/s on r = 0.06 m -> omega_ref = 1 rad/s; dt = 0.01 s.
"""

from __future__ import annotations

import pytest
from stickslip_fw.core.params import PIDParams
from stickslip_fw.core.pid import PIDVelocityController

EPS = 1e-12


def approx(v: float | list[float]) -> object:
    return pytest.approx(v, abs=EPS, rel=0)


def test_proportional_only() -> None:
    pid = PIDVelocityController(PIDParams(kp=2.0, ki=0.0, kd=0.0))
    r = pid.step(0.25)  # e = 0.75 -> 1.5 Nm
    assert r.error == approx(0.75)
    assert r.torque == approx(1.5)
    assert r.omega == 0.25
    assert pid.step(1.5).torque == approx(-1.0)  # e = -0.5
    assert pid.step(1.0).torque == approx(0.0)
    assert not r.limited


def test_integral_accumulates() -> None:
    """kp=3, ki=30: e=1 each step, I = 0.01, 0.02, 0.03 -> 3.3, 3.6, 3.9 Nm."""
    pid = PIDVelocityController(PIDParams())
    torques = [pid.step(0.0).torque for _ in range(3)]
    assert torques == approx([3.3, 3.6, 3.9])
    assert pid.integral == approx(0.03)
    # e = -0.5 now: I = 0.03 - 0.005 = 0.025 -> -1.5 + 0.75 = -0.75
    assert pid.step(1.5).torque == approx(-0.75)


def test_integral_only() -> None:
    pid = PIDVelocityController(PIDParams(kp=0.0, ki=10.0))
    torques = [pid.step(w).torque for w in (0.0, 0.0, 0.5, 2.0)]
    # I: 0.01, 0.02, 0.025, 0.015 -> 0.1, 0.2, 0.25, 0.15
    assert torques == approx([0.1, 0.2, 0.25, 0.15])


def test_derivative_on_measurement() -> None:
    pid = PIDVelocityController(PIDParams(kp=0.0, ki=0.0, kd=0.1))
    assert pid.step(0.0).torque == approx(0.0)  # no derivative on the first sample
    assert pid.step(0.5).torque == approx(-5.0)  # -0.1 * (0.5-0)/0.01
    assert pid.step(0.5).torque == approx(0.0)


def test_output_limited_to_tau_max() -> None:
    pid = PIDVelocityController(PIDParams(kp=100.0, ki=0.0, tau_max=10.0))
    r = pid.step(0.0)  # raw 100
    assert r.torque == 10.0 and r.limited
    r = pid.step(5.0)  # raw -400
    assert r.torque == -10.0 and r.limited
    r = pid.step(0.95)  # raw 5
    assert r.torque == approx(5.0) and not r.limited
    pid = PIDVelocityController(PIDParams(kp=3.0, ki=30.0, tau_max=2.0))
    for _ in range(50):
        r = pid.step(0.0)
        assert -2.0 <= r.torque <= 2.0


def _naive_steps_to_recover(saturated_steps: int, p: PIDParams, w_stuck: float,
                            w_over: float) -> int:
    """A naive PID: unbounded integrator, output clamp only."""
    i = 0.0
    for _ in range(saturated_steps):
        i += (p.omega_ref - w_stuck) * p.period
    n = 0
    while True:
        n += 1
        e = p.omega_ref - w_over
        i += e * p.period
        raw = p.kp * e + p.ki * i
        if abs(raw) < p.tau_max:
            return n


def test_anti_windup_recovers_much_sooner_than_naive() -> None:
    """Wheel stuck (w=0, e=1) for 5 s, then over speed (w=2, e=-1).

    Naive: I = 500*0.01 = 5.0; it stays >= 10 Nm while 30*I - 3 >= 10, i.e. I >= 0.4333,
    which takes 457 steps (I = 5.0 - 0.01*n < 0.4333 first at n = 457).
    Ours: the integrator stopped at 0.23 (0.24 would give 10.2 > 10), so the first step with
    e = -1 gives -3 + 30*0.22 = 3.6 Nm: out of saturation at once.
    """
    p = PIDParams()
    pid = PIDVelocityController(p)
    for _ in range(500):
        r = pid.step(0.0)
    assert r.torque == 10.0 and r.limited
    assert pid.integral == approx(0.23)
    naive = _naive_steps_to_recover(500, p, 0.0, 2.0)
    assert naive == 457
    ours = None
    for n in range(1, 600):
        r = pid.step(2.0)
        if n == 1:
            assert r.torque == approx(3.6)
        if not r.limited and ours is None:
            ours = n
    assert ours is not None and ours <= 3
    assert naive - ours >= 400


def test_integrator_bounded_by_tau_max_over_ki() -> None:
    p = PIDParams(kp=0.0, ki=30.0, tau_max=10.0)
    pid = PIDVelocityController(p)
    for _ in range(1000):
        pid.step(0.0)
    assert abs(pid.integral) <= 10.0 / 30.0 + EPS


def test_reverse_setpoint() -> None:
    """v_ref = -0.06 m/s: omega_ref = -1, everything mirrors."""
    p = PIDParams(v_ref=-0.06)
    pid = PIDVelocityController(p)
    torques = [pid.step(0.0).torque for _ in range(3)]
    assert torques == approx([-3.3, -3.6, -3.9])
    for _ in range(500):
        r = pid.step(0.0)
    assert r.torque == -10.0 and r.limited
    assert pid.integral == approx(-0.23)
    r = pid.step(-2.0)  # over speed backwards: e = +1
    assert r.torque == approx(-3.6)
    assert not r.limited


def test_reverse_mirrors_forward() -> None:
    fwd = PIDVelocityController(PIDParams(kd=0.01))
    rev = PIDVelocityController(PIDParams(kd=0.01, v_ref=-0.06))
    ws = [0.0, 0.2, 0.5, 0.9, 1.3, 1.1, 0.95, 1.0, 3.0, 0.0] * 20
    for w in ws:
        a, b = fwd.step(w), rev.step(-w)
        assert b.torque == pytest.approx(-a.torque, abs=1e-12)
        assert b.limited == a.limited


def test_reset() -> None:
    pid = PIDVelocityController(PIDParams(kd=0.1))
    pid.step(0.0)
    pid.step(0.5)
    pid.reset()
    assert pid.integral == 0.0
    assert pid.step(0.5).torque == approx(1.65)  # 3*0.5 + 30*0.005; first sample: no D term
