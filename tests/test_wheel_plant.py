"""Single-wheel plant (eq. 1): physics checked by invariants.

The energy test does not trust the integrator's bookkeeping: it records the state after
every 1 ms step and integrates the power terms itself (trapezoidal quadrature, friction
recomputed from the law at the recorded slip, N(t) recomputed from its formula).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from stickslip_sim.plants.friction import FrictionParams, mu
from stickslip_sim.plants.wheel import (
    BlockedWheel,
    Body,
    NormalForce,
    QuarterVehicle,
    WheelParams,
    WheelPlant,
    WheelState,
    make_stage_solver,
)

DT = 1e-3  # [s] the paper's dynamics step
FRICTION = FrictionParams()


def sawtooth(t: float) -> float:
    """0 -> 8 Nm over 1 s, then 1 s at 0 Nm: breaks away, slips, re-sticks, every 2 s."""
    ph = t % 2.0
    return 8.0 * ph if ph < 1.0 else 0.0


def n_formula(t: float) -> float:
    """The default NormalForce written out independently [N]."""
    return 100.0 + 50.0 * math.sin(2.0 * math.pi * 0.2 * t)


@dataclass
class Run:
    plant: WheelPlant
    states: list[WheelState]
    taus: list[float]  # torque held during step k (between states k and k+1)


def record(
    plant: WheelPlant, profile: Callable[[float], float], duration: float, dt: float = DT
) -> Run:
    st = plant.initial_state()
    states = [st]
    taus = []
    for k in range(round(duration / dt)):
        tau = profile(k * dt)
        st = plant.step(st, tau, dt)
        taus.append(tau)
        states.append(st)
    return Run(plant, states, taus)


def episodes(states: list[WheelState], p: FrictionParams) -> tuple[int, int]:
    """(number of stick->slip transitions, number of slip->stick transitions)."""
    slipping = False
    up = down = 0
    for s in states:
        a = abs(s.slip_velocity)
        if not slipping and a > p.v_k:
            slipping, up = True, up + 1
        elif slipping and a < p.v_s:
            slipping, down = False, down + 1
    return up, down


def independent_energy(run: Run) -> dict[str, float]:
    """Trapezoidal quadrature of the power terms from the recorded samples."""
    wp = run.plant.params
    body = run.plant.body
    m = body.mass if isinstance(body, QuarterVehicle) else 0.0
    fl = body.f_load if isinstance(body, QuarterVehicle) else 0.0
    cl = body.c_load if isinstance(body, QuarterVehicle) else 0.0

    def contact_power(s: WheelState) -> float:
        slip = wp.r * s.omega - s.v
        return mu(slip, FRICTION) * n_formula(s.t) * slip

    w_in = damping = contact = load = 0.0
    for k, tau in enumerate(run.taus):
        a, b = run.states[k], run.states[k + 1]
        h = b.t - a.t
        w_in += 0.5 * h * tau * (a.omega + b.omega)
        damping += 0.5 * h * wp.B * (a.omega**2 + b.omega**2)
        contact += 0.5 * h * (contact_power(a) + contact_power(b))
        load += 0.5 * h * ((fl + cl * a.v) * a.v + (fl + cl * b.v) * b.v)
    first, last = run.states[0], run.states[-1]
    dke = 0.5 * wp.J * (last.omega**2 - first.omega**2) + 0.5 * m * (last.v**2 - first.v**2)
    return {
        "work_in": w_in,
        "damping_loss": damping,
        "contact_loss": contact,
        "load_work": load,
        "dke": dke,
        "residual": w_in - (dke + damping + contact + load),
    }


BODIES: dict[str, Body] = {
    "blocked": BlockedWheel(),
    "quarter": QuarterVehicle(mass=5.5, f_load=30.0, c_load=20.0),
}


@pytest.fixture(
    scope="module",
    params=[(b, j) for b in BODIES for j in (0.005, 0.06, 0.2)],
    ids=lambda p: f"{p[0]}-J{p[1]}",
)
def sawtooth_run(request: pytest.FixtureRequest) -> Run:
    body, j = request.param
    plant = WheelPlant(WheelParams(J=j), FRICTION, NormalForce(), BODIES[body])
    return record(plant, sawtooth, 20.0)


# ------------------------------------------------------------------ (a) energy balance


def test_energy_balance_independent_quadrature(sawtooth_run: Run) -> None:
    run = sawtooth_run
    up, down = episodes(run.states, FRICTION)
    assert up >= 2 and down >= 2, "profile must make the wheel stick and slip repeatedly"
    e = independent_energy(run)
    assert e["work_in"] > 100.0
    assert e["contact_loss"] > 0.05 * e["work_in"]  # slipping really happened
    # spec: within 1 % of the work in; the scheme gives ~1e-7, so also guard at 1e-4
    assert abs(e["residual"]) <= 0.01 * e["work_in"]
    assert abs(e["residual"]) <= 1e-4 * e["work_in"]


def test_own_accumulators_agree_with_quadrature(sawtooth_run: Run) -> None:
    run = sawtooth_run
    e = independent_energy(run)
    last = run.states[-1]
    scale = e["work_in"]
    for name in ("work_in", "damping_loss", "contact_loss", "load_work"):
        assert getattr(last, name) == pytest.approx(e[name], rel=1e-4, abs=1e-6 * scale), name
    assert abs(run.plant.energy_residual(run.states[0], last)) <= 1e-6 * scale
    if isinstance(run.plant.body, BlockedWheel):
        assert last.load_work == 0.0
        assert all(s.v == 0.0 and s.x == 0.0 for s in run.states)
    else:
        assert last.load_work != 0.0


def test_energy_check_detects_a_wrong_plant() -> None:
    # The same quadrature against a plant whose N is 10 % off must fail the 1 % bound,
    # so the energy test above can fail.
    wrong = WheelPlant(WheelParams(), FRICTION, NormalForce(N0=110.0, amplitude=55.0))
    e = independent_energy(record(wrong, sawtooth, 20.0))
    assert abs(e["residual"]) > 0.01 * e["work_in"]


# ------------------------------------------------------------------ (d) dissipation sign


def test_dissipation_never_negative(sawtooth_run: Run) -> None:
    prev = None
    for s in sawtooth_run.states:
        assert s.traction * s.slip_velocity >= 0.0
        if prev is not None:
            assert s.contact_loss >= prev.contact_loss
            assert s.damping_loss >= prev.damping_loss
            assert s.slip_distance >= prev.slip_distance
        prev = s


# ------------------------------------------------------------------ (b) steady states


def constant_n_plant(body: Body | None = None, j: float = 0.06, n0: float = 100.0) -> WheelPlant:
    return WheelPlant(WheelParams(J=j), FRICTION, NormalForce(N0=n0, amplitude=0.0), body)


@pytest.mark.parametrize("tau", [1.0, 3.0, 4.0, -3.0])
def test_blocked_below_static_limit_sticks(tau: float) -> None:
    plant = constant_n_plant()
    wp = plant.params
    assert abs(tau) < wp.r * FRICTION.mu_s * 100.0  # 4.2 Nm
    st = plant.advance(plant.initial_state(), tau, 3.0)
    nxt = plant.step(st, tau, DT)
    # the velocity-based law creeps: |slip| < v_s, i.e. omega near 0
    assert abs(st.omega) < FRICTION.v_s / wp.r
    assert 0.0 < abs(st.slip_velocity) < FRICTION.v_s
    assert math.copysign(1.0, st.omega) == math.copysign(1.0, tau)
    assert abs(nxt.omega - st.omega) / DT < 1e-9  # settled
    assert st.traction == pytest.approx((tau - wp.B * st.omega) / wp.r, rel=1e-9)
    assert abs(st.traction) < st.mu_s_n


@pytest.mark.parametrize("j", [0.005, 0.06, 0.2])
def test_blocked_above_static_limit_slips(j: float) -> None:
    tau = 6.0  # > r mu_s N = 4.2 Nm
    plant = constant_n_plant(j=j)
    wp = plant.params
    a = plant.advance(plant.initial_state(), tau, 0.5)
    b = plant.step(a, tau, DT)
    c = plant.step(b, tau, DT)
    assert b.slip_velocity > FRICTION.v_k
    assert b.traction == pytest.approx(FRICTION.mu_k * 100.0, rel=1e-12)
    assert b.traction == pytest.approx(b.mu_k_n, rel=1e-12)
    alpha = (c.omega - a.omega) / (2 * DT)
    expected = (tau - wp.B * b.omega - wp.r * FRICTION.mu_k * 100.0) / j
    assert alpha == pytest.approx(expected, rel=1e-6)


def test_slipping_traction_tracks_varying_kinetic_friction() -> None:
    plant = WheelPlant(WheelParams(), FRICTION, NormalForce())
    st = plant.initial_state()
    for _ in range(500):
        st = plant.advance(st, 9.0, 0.01)  # > r mu_s N_max = 6.3 Nm: always slipping
        if st.t > 0.5:
            assert st.slip_velocity > FRICTION.v_k
            assert st.traction == pytest.approx(FRICTION.mu_k * n_formula(st.t), rel=1e-9)
            assert st.normal_force == pytest.approx(n_formula(st.t), rel=1e-12)
            assert st.mu_s_n == pytest.approx(FRICTION.mu_s * n_formula(st.t), rel=1e-12)


def test_breakaway_torque_is_static_friction() -> None:
    # slow ramp on a blocked wheel, constant N: breaks away at r mu_s N (+ B w, tiny)
    plant = constant_n_plant()
    st = plant.initial_state()
    tau = 0.0
    while st.slip_velocity < FRICTION.v_k:
        tau += 0.01 * 0.1  # 0.1 Nm/s in 10 ms ticks
        st = plant.advance(st, tau, 0.01)
        assert tau < 6.0
    assert tau == pytest.approx(plant.params.r * FRICTION.mu_s * 100.0, rel=0.01)


def test_quarter_vehicle_sliding_accelerations() -> None:
    body = QuarterVehicle(mass=5.5, f_load=30.0, c_load=20.0)
    plant = constant_n_plant(body=body)
    wp = plant.params
    tau = 8.0
    a = plant.advance(plant.initial_state(), tau, 0.5)
    b = plant.step(a, tau, DT)
    c = plant.step(b, tau, DT)
    assert b.slip_velocity > FRICTION.v_k
    t_k = FRICTION.mu_k * 100.0
    alpha = (c.omega - a.omega) / (2 * DT)
    acc = (c.v - a.v) / (2 * DT)
    assert alpha == pytest.approx((tau - wp.B * b.omega - wp.r * t_k) / wp.J, rel=1e-6)
    # 2nd-order scheme, body pole c/m = 3.6 1/s: O((h c/m)^2) ~ 1e-5 relative
    assert acc == pytest.approx((t_k - 30.0 - 20.0 * b.v) / 5.5, rel=1e-4)


def test_quarter_vehicle_rolls_at_terminal_speed_when_sticking() -> None:
    # below the slip limit the wheel rolls with the body; terminal speed where
    # tau / r = F + c v + B w / r (creep slip is below v_s)
    body = QuarterVehicle(mass=5.5, f_load=30.0, c_load=20.0)
    plant = constant_n_plant(body=body)
    wp = plant.params
    tau = 2.5  # needs T = 41.7 N at rest < mu_s N = 70 N
    st = plant.advance(plant.initial_state(), tau, 20.0)
    assert abs(st.slip_velocity) < FRICTION.v_s
    v_term = (tau / wp.r - 30.0 - wp.B * (st.omega) / wp.r) / 20.0
    assert st.v == pytest.approx(v_term, rel=1e-6)
    assert st.traction == pytest.approx(30.0 + 20.0 * st.v, rel=1e-6)


# ------------------------------------------------------------------ (c) stability, limits


def bang_bang(t: float) -> float:
    """+-10 Nm switching in an irregular pattern every 10 ms (worst case for a drive)."""
    k = int(t / 0.01 + 1e-9)
    return 10.0 if (k * 7919) % 13 < 6 else (-10.0 if (k * 104729) % 11 < 3 else 0.0)


@pytest.mark.parametrize("j", [0.005, 0.2])
@pytest.mark.parametrize("body", ["blocked", "quarter"])
@pytest.mark.parametrize(
    "friction",
    [FRICTION, FrictionParams(mu_s=1.0, mu_k=0.2), FrictionParams(mu_s=0.4, mu_k=0.9)],
    ids=["default", "fold", "rising"],
)
def test_stable_at_1ms(j: float, body: str, friction: FrictionParams) -> None:
    plant = WheelPlant(WheelParams(J=j), friction, NormalForce(), BODIES[body])
    st0 = plant.initial_state()
    st = st0
    for k in range(300):  # 3 s in 10 ms ticks
        st = plant.advance(st, bang_bang(k * 0.01), 0.01)
        vals = (st.omega, st.v, st.theta, st.x, st.traction, st.slip_velocity, st.work_in)
        assert all(math.isfinite(x) for x in vals)
        # bounded: kinetic energy never exceeds the work put in (plus what the load gave)
        assert plant.kinetic_energy(st) <= st.work_in - st.load_work + 1e-9 * (1 + abs(st.work_in))
        assert abs(st.traction) <= max(friction.mu_s, friction.mu_k) * st.normal_force * (1 + 1e-12)
        throughput = abs(st.work_in) + st.contact_loss + st.damping_loss + abs(st.load_work)
        assert abs(plant.energy_residual(st0, st)) <= 1e-3 * (1e-3 + throughput)


def test_no_ringing_after_sticking() -> None:
    # Stiffest case: J = 0.005, N = 150 N. After the wheel re-sticks, the 1 ms slip samples
    # must settle within a few steps. An A-stable-only scheme (implicit midpoint) rings
    # here with |R| ~ 0.8 per step; L-stable SDIRK2 damps the stiff mode by > 5x per step.
    plant = constant_n_plant(j=0.005, n0=150.0)
    st = plant.advance(plant.initial_state(), 8.0, 0.2)  # > 6.3 Nm: slipping
    assert st.slip_velocity > FRICTION.v_k
    slips = []
    for _ in range(400):
        st = plant.step(st, 3.0, DT)  # < r mu_k N = 4.5 Nm: decelerates and sticks
        slips.append(st.slip_velocity)
    final = slips[-1]
    assert 0.0 < final < FRICTION.v_s
    stuck = next(i for i, s in enumerate(slips) if abs(s) < FRICTION.v_s)
    err = [abs(s - final) for s in slips[stuck:]]
    for k in range(1, 12):
        assert err[k + 1] <= 0.5 * err[k] + 1e-13, k
    assert err[10] < 1e-7
    assert err[50] < 1e-14
    # and the settled value is the creep slip where mu(s) N r = tau - B w
    assert mu(final, FRICTION) * 150.0 * 0.06 == pytest.approx(3.0 - 0.01 * st.omega, rel=1e-9)


def test_second_order_convergence() -> None:
    # 1 ms result vs a 0.1 ms reference over a stick-slip-stick sequence
    def final(dt: float) -> WheelState:
        plant = WheelPlant(WheelParams(), FRICTION, NormalForce(), BODIES["quarter"])
        st = plant.initial_state()
        for k in range(200):  # 2 s
            st = plant.advance(st, sawtooth(k * 0.01), 0.01, dt)
        return st

    ref = final(1e-4)
    e1 = abs(final(1e-3).omega - ref.omega)
    e2 = abs(final(2e-3).omega - ref.omega)
    assert e1 < 1e-3 * max(1.0, abs(ref.omega))
    assert e2 / e1 > 3.0  # ~4 for a 2nd-order scheme


# ------------------------------------------------------------------ API


def test_advance_equals_repeated_steps() -> None:
    plant = WheelPlant(WheelParams(), FRICTION, NormalForce(), BODIES["quarter"])
    a = b = plant.advance(plant.initial_state(), 5.0, 0.3)
    a = plant.advance(a, 7.0, 0.01)
    for _ in range(10):
        b = plant.step(b, 7.0, DT)
    for name in ("t", "theta", "omega", "x", "v", "work_in", "contact_loss", "slip_distance"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-12, abs=1e-12), name
    assert a.torque == 7.0


def test_advance_duration_handling() -> None:
    plant = WheelPlant()
    st = plant.initial_state(t=1.0)
    assert plant.advance(st, 3.0, 0.0) is st
    st2 = plant.advance(st, 3.0, 0.0105)  # 11 equal steps, ends exactly
    assert st2.t == pytest.approx(1.0105, abs=1e-15)
    with pytest.raises(ValueError, match="duration"):
        plant.advance(st, 1.0, -0.01)
    with pytest.raises(ValueError, match="dt"):
        plant.advance(st, 1.0, 0.01, dt=0.0)
    with pytest.raises(ValueError, match="tau"):
        plant.step(st, math.nan, DT)
    with pytest.raises(ValueError, match="dt"):
        plant.step(st, 1.0, -1e-3)


def test_callable_normal_force_matches_normal_force() -> None:
    nf = NormalForce(N0=80.0, amplitude=20.0, f=0.5)
    p1 = WheelPlant(WheelParams(), FRICTION, nf)
    p2 = WheelPlant(WheelParams(), FRICTION, lambda t: 80.0 + 20.0 * math.sin(math.pi * t))
    a, b = p1.initial_state(), p2.initial_state()
    for k in range(100):
        a = p1.advance(a, sawtooth(k * 0.01) * 1.2, 0.01)
        b = p2.advance(b, sawtooth(k * 0.01) * 1.2, 0.01)
    assert a.omega == pytest.approx(b.omega, rel=1e-9, abs=1e-12)
    assert nf(0.5) == nf.n(0.5) == pytest.approx(100.0)
    assert p1.mu_s_n(0.5) == pytest.approx(70.0)
    assert p1.mu_k_n(0.5) == pytest.approx(50.0)


def test_initial_state() -> None:
    plant = WheelPlant(body=QuarterVehicle())
    st = plant.initial_state(omega=2.0, v=0.1)
    assert st.slip_velocity == pytest.approx(0.06 * 2.0 - 0.1)
    assert st.traction == pytest.approx(mu(0.02, FRICTION) * 100.0)
    assert st.work_in == st.contact_loss == st.slip_distance == 0.0
    with pytest.raises(ValueError, match=r"^v:"):
        WheelPlant(body=BlockedWheel()).initial_state(v=0.1)
    with pytest.raises(ValueError, match=r"^omega:"):
        plant.initial_state(omega=math.inf)


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: WheelParams(J=0.0), "J"),
        (lambda: WheelParams(J=-0.06), "J"),
        (lambda: WheelParams(B=-0.01), "B"),
        (lambda: WheelParams(r=0.0), "r"),
        (lambda: WheelParams(r=math.nan), "r"),
        (lambda: NormalForce(N0=-1.0), "N0"),
        (lambda: NormalForce(N0=40.0, amplitude=50.0), "amplitude"),
        (lambda: NormalForce(f=-0.2), "f"),
        (lambda: NormalForce(phase=math.inf), "phase"),
        (lambda: QuarterVehicle(mass=0.0), "mass"),
        (lambda: QuarterVehicle(f_load=math.nan), "f_load"),
        (lambda: QuarterVehicle(c_load=-1.0), "c_load"),
    ],
)
def test_validation_names_the_field(factory: Callable[[], object], field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}:"):
        factory()


def test_plant_rejects_wrong_types() -> None:
    with pytest.raises(TypeError, match="params"):
        WheelPlant(params=FRICTION)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="body"):
        WheelPlant(body=WheelParams())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="normal_force"):
        WheelPlant(normal_force=100.0)  # type: ignore[arg-type]
    lifting = WheelPlant(normal_force=lambda t: 100.0 - 1000.0 * t)  # N < 0 after 0.1 s
    with pytest.raises(ValueError, match=r"^normal_force:"):
        lifting.advance(lifting.initial_state(), 1.0, 0.2)


# ------------------------------------------------------------------ the stage equation


def _roots(a: float, c: float, p: FrictionParams) -> list[float]:
    """All roots of s + c mu(s) = a by a sign scan + bisection (slow, independent).

    Every root lies in [a - c max|mu|, a + c max|mu|] because s = a - c mu(s).
    """

    def g(s: float) -> float:
        return s + c * mu(s, p) - a

    span = c * max(p.mu_s, p.mu_k) + 1e-9
    lo, hi = a - span, a + span
    xs = [lo + (hi - lo) * i / 8000 for i in range(8001)]
    gs = [g(x) for x in xs]
    out = []
    for i in range(8000):
        x0, x1, g0 = xs[i], xs[i + 1], gs[i]
        if g0 == 0.0:
            out.append(x0)
        elif g0 * gs[i + 1] < 0.0:
            for _ in range(60):
                xm = 0.5 * (x0 + x1)
                if g(x0) * g(xm) <= 0.0:
                    x1 = xm
                else:
                    x0 = xm
            out.append(0.5 * (x0 + x1))
    return out


@pytest.mark.parametrize(
    "p", [FRICTION, FrictionParams(mu_s=0.4, mu_k=0.9)], ids=["default", "rising"]
)
def test_stage_solver_unique_root(p: FrictionParams) -> None:
    solve = make_stage_solver(p)
    for c in (0.0, 1e-4, 0.01, 0.04):
        for a in (-0.5, -0.03, -0.02, -0.011, -0.004, -1e-6, 0.0, 2e-7, 0.003, 0.0123, 0.027, 1.0):
            s, m = solve(a, c, 0.0)
            assert m == pytest.approx(mu(s, p), abs=1e-15)
            assert s + c * m == pytest.approx(a, abs=1e-15 + 1e-13 * abs(a))
            if c <= 0.04 and abs(a) < 0.1:
                roots = _roots(a, c, p)
                assert len(roots) == 1
                assert s == pytest.approx(roots[0], abs=1e-9)


def test_stage_solver_fold_keeps_the_previous_branch() -> None:
    # mu_s = 1, mu_k = 0.2: with c = 0.05 the stage equation has three roots for some a;
    # a sticking wheel takes the low root, a sliding one the high root.
    p = FrictionParams(mu_s=1.0, mu_k=0.2)
    solve = make_stage_solver(p)
    c = 0.05
    folded = 0
    for i in range(1, 100):
        a = 0.03 + i * 0.0004  # 0.0304 .. 0.0696
        roots = _roots(a, c, p)
        low, mu_low = solve(a, c, 0.001)  # previous: stuck
        high, mu_high = solve(a, c, 0.5)  # previous: sliding
        for s, m in ((low, mu_low), (high, mu_high)):
            assert s + c * m == pytest.approx(a, abs=1e-14)
        assert low == pytest.approx(min(roots), abs=1e-9)
        assert high == pytest.approx(max(roots), abs=1e-9)
        if len(roots) == 3:
            folded += 1
            assert high > low
            assert solve(-a, c, -0.001)[0] == pytest.approx(-low, abs=1e-15)
            assert solve(a, c, -0.5)[0] == pytest.approx(low, abs=1e-15)  # other direction
    assert folded > 10
