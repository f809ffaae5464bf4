"""The literal algorithm's two failure modes (issue 7), reproduced on one wheel.

A wheel of the robot's J (0.06 kg m^2) under a quarter vehicle (5.5 kg against a 20 N +
400 N s/m load) on a constant normal force of 50 N (about a robot wheel's load), driven by
the pure core's literal controller (Table 2) at 10 ms with the plant at 1 ms and the
one-tick command delay:

1. alpha_min = -0.7 rad/s^2: after the first breakaway the wheel never re-sticks. The
   decreasing ramp turns up again as soon as the deceleration is less than |alpha_min|,
   i.e. once the torque is about J |alpha_min| below the kinetic level; from there the
   ramp hovers at the kinetic level and the wheel keeps slipping.
2. alpha_min low enough (here from -2 rad/s^2; -1.5 on the prototypes' robot): once the
   ramp is DECREASING only a deceleration below alpha_min re-arms it. A wheel that slows
   gently (here: after the vehicle's own acceleration tripped alpha_max = 1 at the start)
   never shows one, so the ramp runs down to tau_min (0 Nm) and parks there in DECREASING
   while the load pushes the vehicle back.
"""

from __future__ import annotations

import pytest
from stickslip_fw.core.params import TractionParams
from stickslip_fw.core.traction import RampState, TractionController
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.plants.wheel import NormalForce, QuarterVehicle, WheelParams, WheelPlant

N = 50.0  # [N] about a robot wheel's load
R = 0.06


def _run(alpha_min: float, seconds: float = 20.0):
    plant = WheelPlant(WheelParams(J=0.06, B=0.01, r=R), FrictionParams(),
                       NormalForce(N0=N, amplitude=0.0),
                       QuarterVehicle(mass=5.5, f_load=20.0, c_load=400.0))
    ctl = TractionController(TractionParams(alpha_min=alpha_min))
    st = plant.initial_state()
    pending = applied = 0.0
    log = []
    for _ in range(round(seconds / 0.01)):
        applied, out = pending, ctl.step(st.omega)
        pending = out.torque
        st = plant.advance(st, applied, 0.01, 1e-3)
        log.append((st.t, applied, st.slip_velocity, out.state, st.v))
    return log


def test_alpha_min_minus_0_7_never_resticks_after_breakaway():
    fp = FrictionParams()
    log = _run(-0.7)
    broke = next(i for i, row in enumerate(log) if row[2] > fp.v_k)
    after = log[broke:]
    assert after[0][0] < 15.0
    # from breakaway on, the wheel never gets back below the static transition speed
    assert min(row[2] for row in after) > fp.v_s
    # the ramp hovers around the kinetic level r mu_k N = 1.5 Nm, never near mu_s N r
    late = [row[1] for row in after if row[0] > after[0][0] + 5.0]
    kinetic = R * fp.mu_k * N
    assert abs(sum(late) / len(late) - kinetic) < 0.15
    assert max(late) < R * fp.mu_s * N
    assert after[-1][2] > 0.05  # still slipping at the end: > 50 mm/s


@pytest.mark.parametrize("alpha_min", [-2.0, -3.0])
def test_low_alpha_min_parks_in_decreasing_at_zero(alpha_min):
    fp = FrictionParams()
    log = _run(alpha_min)
    t_end, tau_end, v_end, st_end, body_v = log[-1]
    assert st_end is RampState.DECREASING
    assert tau_end == 0.0  # parked at tau_min
    assert abs(v_end) < fp.v_s  # the wheel sticks: nothing re-arms the ramp
    assert body_v < 0.0  # and the load pushes the vehicle back
    active = [row[0] for row in log if row[1] != 0.0 or row[3] is not RampState.DECREASING]
    assert max(active) < t_end - 15.0  # parked for good: the last 15 s of 20


def test_literal_algorithm_is_unchanged_by_the_variant_parameters():
    """The governed variant's keys do nothing to the literal algorithm."""
    a = _run(-0.7, seconds=3.0)
    from dataclasses import replace as _r

    from stickslip_fw.core.params import Variant

    base = TractionParams(alpha_min=-0.7)
    other = _r(base, release=0.3, hold_time=0.9, gov_kp=2.0, k_slow=7.0)
    assert other.variant is Variant.LITERAL
    ctl_a, ctl_b = TractionController(base), TractionController(other)
    for _, _, v, _, _ in a:
        assert ctl_a.step(v / R) == ctl_b.step(v / R)
