"""Wheel-stair contact of the robot plant: simple cases, features, energy, bad input."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.contact import ContactLaw, StairFeatures, normal_force
from stickslip_sim.stairs.geometry import GeometryError, RobotGeometry, Stairs
from stickslip_sim.stairs.rig import WheelRig

R = 0.06


def test_rest_normal_force_carries_the_weight():
    rig = WheelRig(load_mass=8.0, blocked=True)
    for _ in range(1000):  # 1 s: at eq. 17's 20 N s/mm the settling is overdamped (0.2 s: 1e-4)
        rig.step(0.0)
    assert rig.wheel.n_sum == pytest.approx(rig.weight, rel=1e-6)


def test_blocked_ramp_breaks_away_at_mu_s_n_r_and_slides_at_mu_k_n():
    fp = FrictionParams()
    rig = WheelRig(load_mass=8.0, blocked=True, friction=fp)
    peak, tau_peak = 0.0, 0.0
    for k in range(4000):  # 2 Nm/s for 4 s: past mu_s N r = 4.12 Nm
        tau = 2.0 * k * rig.dt
        rig.step(tau)
        if rig.wheel.t_sum > peak:
            peak, tau_peak = rig.wheel.t_sum, tau
    n = rig.wheel.n_sum
    assert n == pytest.approx(rig.weight, rel=1e-6)
    assert peak == pytest.approx(fp.mu_s * n, rel=1e-3)  # maximum static friction
    # the torque at breakaway is mu_s N r plus what accelerates the creeping wheel (< 1 %)
    assert tau_peak == pytest.approx(fp.mu_s * n * R, rel=0.01)
    assert rig.wheel.t_sum == pytest.approx(fp.mu_k * n, rel=1e-6)  # sliding: kinetic
    assert rig.omega > 10.0


def test_flat_floor_sticks_below_mu_s_n():
    """A free cart driven below breakaway rolls: traction below mu_s N, slip only creep."""
    fp = FrictionParams()
    rig = WheelRig(load_mass=8.0, blocked=False, friction=fp)
    m = 8.0 + 2.0
    tau = 1.0
    slip_max = 0.0
    for _ in range(1000):
        rig.step(tau)
        slip_max = max(slip_max, abs(rig.wheel.main_v))
    t = rig.wheel.t_sum
    assert 0.0 < t < fp.mu_s * rig.wheel.n_sum
    assert slip_max < fp.v_s  # never past the static transition speed
    # rolling: T = tau r m / (J + m r^2) less what damping takes (B w / r)
    w = rig.omega
    expect = (tau - 0.01 * w) * R * m / (0.06 + m * R * R)
    assert t == pytest.approx(expect, rel=0.02)


def test_above_breakaway_on_flat_floor_slides_at_mu_k_n():
    fp = FrictionParams()
    rig = WheelRig(load_mass=8.0, blocked=False, friction=fp)
    for _ in range(1000):
        # past mu_s N r + J mu_s g / r = 11 Nm the rim outruns the cart (a = mu g at most)
        rig.step(15.0)
    assert abs(rig.wheel.main_v) > fp.v_k
    assert rig.wheel.t_sum == pytest.approx(fp.mu_k * rig.wheel.n_sum, rel=1e-6)


def test_rig_energy_balance():
    rig = WheelRig(load_mass=8.0, blocked=True)
    for k in range(3000):
        rig.step(2.0 * k * rig.dt)
    e = rig.energy()
    assert e.contact_tangential > 0.0
    assert abs(e.residual) < 1e-6 * e.motor_work


# ------------------------------------------------------------------ features


def test_nosing_counted_once_and_corner_gives_two():
    s = Stairs(first_riser=1.0, rise=0.05, run=0.3, steps=2)
    f = StairFeatures(s)
    # wheel rolling over the first nosing: one contact, from the corner
    cx, cz = 1.0 - 0.02, 0.05 + 0.05
    cons = f.contacts(cx, cz, R)
    assert len(cons) == 1
    g, nx, nz, px, pz = cons[0]
    assert (px, pz) == (1.0, 0.05)
    assert g == pytest.approx(R - math.hypot(0.02, 0.05))
    assert math.hypot(nx, nz) == pytest.approx(1.0)
    # in the concave corner at the foot of a riser taller than r: tread and riser both touch
    f2 = StairFeatures(Stairs(first_riser=1.0, rise=0.08, run=0.3, steps=2))
    cons = f2.contacts(1.3 - R + 0.001, 0.08 + R - 0.001, R)
    assert sorted((c[1], c[2]) for c in cons) == [(-1.0, 0.0), (0.0, 1.0)]
    # on the top tread just past the nosing: the tread only
    cons = f.contacts(1.01, 0.05 + R - 0.0005, R)
    assert len(cons) == 1 and cons[0][2] == 1.0


def test_eq17_normal_force():
    law = ContactLaw()
    spring, coeff = normal_force(law, 1e-3, 0.0)
    assert spring == pytest.approx(150.0)  # 150 N/mm^2.1 at 1 mm
    assert coeff == law.c
    assert normal_force(law, 5e-5, 0.0)[1] == pytest.approx(law.c * 0.5)  # STEP midpoint
    assert normal_force(law, -1e-4, 1.0) == (0.0, 0.0)
    assert law.elastic_energy(1e-3) == pytest.approx(150.0 * 1e-3 / 3.1)


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize("kw, field", [
    (dict(rocker_a=-0.1), "rocker_a"),
    (dict(coupler=0.5), "rocker_a_angle"),  # the four-bar cannot close
    (dict(r=0.0), "r"),
    (dict(stops=(0.1, 0.3)), "stops"),
    (dict(w1_uv=(-0.05, -0.05)), "w1_uv"),
])
def test_geometry_errors_name_the_field(kw, field):
    with pytest.raises(GeometryError, match=f"^{field}"):
        replace(RobotGeometry(), **kw)


def test_stairs_errors_and_wheel_inside_a_step():
    with pytest.raises(GeometryError, match=r"^rise"):
        Stairs(rise=-0.05)
    with pytest.raises(GeometryError, match=r"^steps"):
        Stairs(steps=0)
    from stickslip_sim.stairs.robot import RobotPlant

    with pytest.raises(GeometryError,
                       match=r"^\[stairs\] first_riser: wheel w1 starts inside a step"):
        RobotPlant(RobotGeometry(), Stairs(first_riser=0.55))


def test_toml_errors(tmp_path):
    from stickslip_sim.stairs.geometry import load_robot, load_stairs

    p = tmp_path / "r.toml"
    p.write_text("[robot]\nrocker_b = -1\n")
    with pytest.raises(GeometryError, match=r"r.toml: \[robot\] rocker_b: must be > 0"):
        load_robot(p)
    p.write_text("[robot]\nbogus = 1\n")
    with pytest.raises(GeometryError, match="unknown key 'bogus'"):
        load_robot(p)
    p.write_text("[stairs]\nrise = 'high'\n")
    with pytest.raises(GeometryError, match="rise: must be a number"):
        load_stairs(p)
    with pytest.raises(GeometryError, match="cannot read"):
        load_stairs(tmp_path / "missing.toml")


# ------------------------------------------------------------------ compiled loop


def test_compiled_loop_matches_the_python_reference():
    from stickslip_sim.stairs import fast
    from stickslip_sim.stairs.robot import RobotPlant
    from stickslip_sim.stairs.scenario import StairsScenario

    if fast.load() is None:
        pytest.skip(f"compiled loop unavailable: {fast.why_not}")
    scn = StairsScenario()
    out = []
    for compiled in (False, True):
        p = RobotPlant(scn.geometry, scn.stairs, compiled=compiled)
        assert p.compiled is compiled
        for k in range(300):  # 3 s: drive into the first riser, then back off
            tau = 4.0 if k < 200 else -2.0
            p.step_held(dict.fromkeys(p.nodes, tau), 10)
        out.append((p.body(), [p.truth(n) for n in (1, 2, 3)], p.energy()))
    (b0, t0, e0), (b1, t1, e1) = out
    assert b0 == b1  # same arithmetic in the same order: bit for bit
    assert t0 == t1
    assert e0 == e1
    assert any(t.slip_distance > 0.01 for t in t0)  # it did something


def test_no_compiler_falls_back_to_python(monkeypatch, tmp_path):
    from stickslip_sim.stairs import fast

    monkeypatch.setattr(fast, "_tried", False)
    monkeypatch.setattr(fast, "_lib", None)
    monkeypatch.setenv("CC", "definitely-not-a-compiler")
    monkeypatch.setenv("PATH", str(tmp_path))  # no gcc either
    monkeypatch.setenv("STICKSLIP_CACHE", str(tmp_path / "cache"))
    assert fast.load() is None
    assert "no C compiler" in (fast.why_not or "")
    rig = WheelRig(blocked=True)
    assert not rig.compiled
    rig.step(1.0)
