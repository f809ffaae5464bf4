"""The contact obeys the Fig. 6 law with the N the law used: every step, and in the trace of the
reference traction climb (issue 15, item 4)."""

from __future__ import annotations

from dataclasses import replace

import pytest
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.contact import ContactLaw, law_check
from stickslip_sim.stairs.rig import WheelRig

FP = FrictionParams()


def _torque_step(tau: float, law: ContactLaw, compiled: bool | None = None
                 ) -> tuple[WheelRig, float, float, int]:
    """A blocked wheel under a torque step of ``tau`` [Nm] (past breakaway, 4.12 Nm, so the
    slip speed jumps across v_s within one step), released after 0.2 s. Returns the rig, the
    largest |T| / (mu_s N) and the largest | |T| / (mu_k N) - 1 | over the sliding steps
    (|v| >= v_k), and the number of sliding steps, every step checked."""
    rig = WheelRig(load_mass=8.0, blocked=True, law=law, compiled=compiled)
    over = dev = 0.0
    sliding = 0
    for k in range(300):
        rig.step(tau if k < 200 else 0.0)
        w = rig.wheel
        over = max(over, abs(w.t_sum) / (FP.mu_s * w.n_sum))
        if abs(w.main_v) >= FP.v_k:
            sliding += 1
            dev = max(dev, abs(abs(w.t_sum) / (FP.mu_k * w.n_sum) - 1.0))
    return rig, over, dev, sliding


@pytest.mark.parametrize("tau", [5.0, 8.0, 30.0])
def test_torque_step_across_v_s_stays_on_the_law(tau: float) -> None:
    law = ContactLaw()
    rig, over, dev, sliding = _torque_step(tau, law)
    assert sliding > 250  # it broke away at once and slid
    assert over <= 1.0 + law.tol / FP.mu_s  # never above mu_s N (to the iteration's tol N)
    assert dev <= law.tol / FP.mu_k  # sliding: mu_k N
    assert rig.redone[0] > 0  # the steps across v_s were redone ...
    assert rig.redone[1] == 0  # ... and ended on the law


def test_one_linearised_solve_overshoots_mu_s_n() -> None:
    """The old step (the stick slope linearised at the step's start only) overshoots when the
    slip speed jumps across v_s: what the iteration fixes."""
    _, over, dev, _ = _torque_step(30.0, ContactLaw(max_iter=1))
    assert over > 1.5
    assert dev > 0.05


def test_reported_n_is_the_n_the_law_used() -> None:
    """A wheel sliding (30 Nm, blocked) as its cart drops onto the floor: at every step the
    traction is mu_k N with the N the plant reports (the end-of-step, implicitly damped normal
    force, reported before, was up to 49 % off it during the impact)."""
    rig = WheelRig(load_mass=8.0, blocked=True, settle=0.0)
    dev, steps, peak = 0.0, 0, 0.0
    for _ in range(300):
        rig.step(30.0)
        w = rig.wheel
        if w.n_sum > 0.0 and abs(w.main_v) >= FP.v_k:
            steps += 1
            peak = max(peak, w.n_sum)
            dev = max(dev, abs(abs(w.t_sum) / (FP.mu_k * w.n_sum) - 1.0))
    assert steps > 290
    assert peak > 1.2 * rig.weight  # the impact overshoots the weight
    assert dev < 1e-9


def test_energy_balance_with_redone_steps() -> None:
    """The bookkeeping follows the solve that was kept: motor work = the sinks, to rounding
    (at c = 2 N s/mm, where eq. 17's damping ramp adds nothing measurable: below)."""
    for tau in (8.0, 30.0):
        rig, _, _, _ = _torque_step(tau, ContactLaw(c=2000.0))
        e = rig.energy()
        assert rig.redone[0] > 0
        assert e.contact_tangential > 0.1 * e.motor_work
        assert abs(e.residual) < 1e-9 * e.motor_work


def test_energy_residual_of_the_damping_ramp_is_first_order_in_the_step() -> None:
    """At eq. 17's 20 N s/mm the balance leaves a residual of the damping's STEP ramp (the
    coefficient changes within a step as the wheel presses in): 2e-5 J of 13 J at 1 ms,
    halving with the step (first order), so at the default step below 1e-6 of the work."""
    res = []
    for dt in (1e-3, 5e-4):
        rig = WheelRig(load_mass=8.0, blocked=True, law=ContactLaw(), dt=dt)
        for k in range(round(0.3 / dt)):
            rig.step(8.0 if k < round(0.2 / dt) else 0.0)
        e = rig.energy()
        res.append((abs(e.residual), e.motor_work))
    (r1, _w1), (r2, w2) = res
    assert 0.4 * r1 < r2 < 0.6 * r1
    assert r2 < 1e-6 * w2


def test_compiled_and_python_redo_alike() -> None:
    from stickslip_sim.stairs import fast

    if fast.load() is None:
        pytest.skip(f"compiled loop unavailable: {fast.why_not}")
    out = []
    for compiled in (False, True):
        rig, over, dev, sliding = _torque_step(8.0, ContactLaw(max_iter=3), compiled)
        assert rig.compiled is compiled
        w = rig.wheel
        out.append((over, dev, sliding, rig.redone, rig.energy(), w.slip, w.t_sum, w.n_sum,
                    rig.omega))
    assert out[0] == out[1]  # bit for bit


def test_law_bad_input() -> None:
    with pytest.raises(ValueError, match=r"^max_iter"):
        ContactLaw(max_iter=0)
    with pytest.raises(ValueError, match=r"^tol"):
        ContactLaw(tol=0.0)
    with pytest.raises(ValueError, match=r"^c:"):
        ContactLaw(c=-1.0)


def test_law_check_counts() -> None:
    cols = ("t", "slip_velocity", "traction", "normal_force")
    rows = [(0, 0.0, 0.0, 0.0),  # no contact
            (0, 0.05, 50.0, 100.0),  # sliding at mu_k N
            (0, -0.05, -51.5, 100.0),  # sliding, 3 % off
            (0, 0.001, 71.0, 100.0),  # above mu_s N by 1.4 %: passes
            (0, 0.001, 72.0, 100.0)]  # by 2.9 %: fails
    r = law_check(cols, rows, FP)
    assert (r["contact_rows"], r["sliding_rows"], r["sliding_off"], r["over_mu_s"]) == (4, 2, 1, 1)
    assert r["worst_sliding"] == pytest.approx(0.03)
    assert r["max_mu_s_ratio"] == pytest.approx(72.0 / 70.0)
    assert not r["passed"]
    assert law_check(cols, rows[:2], FP)["passed"]
    # the text of a trace CSV gives the same
    assert law_check(cols, [tuple(str(x) if x else "" for x in row) for row in rows], FP) == r
    with pytest.raises(ValueError, match="no slip_velocity"):
        law_check(cols, [(0, "", "1", "100")], FP)


# ------------------------------------------------------------------ the reference climb


def test_reference_traction_trace_passes_the_contact_law_check() -> None:
    """``stickslip sim stairs --controller traction`` on the reference stairs: every sliding
    row of the trace at mu_k N to 2 %, no row above 1.02 mu_s N, N the law's."""
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    r = run_stairs("traction")
    assert r.top
    chk = r.law_check()
    assert chk["sliding_rows"] >= 20  # the check has rows to judge
    assert chk["contact_rows"] > 0.9 * len(r.rows)
    assert chk["passed"], chk
    # at eq. 17's 20 N s/mm a few steps end off the law after the 8 solves (2 of 41,400)
    assert r.contact["off_law"] <= 1e-4 * r.time / StairsScenario().plant_dt
    assert r.summary()["contact"]["law_check"] == chk


def test_reference_climb_with_one_solve_fails_the_check() -> None:
    """The same climb with the step's friction linearised once (the old step), on the old
    plant (1 ms, 2 N s/mm; at the default 0.5 ms and 20 N s/mm one solve stays on the law):
    the check finds sliding rows off mu_k N, so it can fail."""
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    base = StairsScenario()
    r = run_stairs("traction", replace(base, plant_dt=1e-3,
                                       law=replace(base.law, c=2000.0, max_iter=1)))
    chk = r.law_check()
    assert r.contact["off_law"] > 0
    assert not chk["passed"]
    assert chk["sliding_off"] > 0


def test_bench_contact_cli() -> None:
    """``stickslip bench contact`` (the convergence table of docs/robot.md) on one point."""
    import json

    from click.testing import CliRunner
    from stickslip_cli.main import cli

    r = CliRunner().invoke(cli, ["bench", "contact", "--dt", "1", "--c", "2",
                                 "--controller", "traction"])
    assert r.exit_code == 0, r.output
    (row,) = json.loads(r.stdout)["rows"]
    assert (row["controller"], row["dt"], row["c"], row["outcome"]) == ("traction", 1e-3, 2.0,
                                                                          "top")
    assert row["law"]["passed"] and row["off_law"] == 0
    assert 0.05 < row["normal_share"] < 0.5
    assert abs(row["residual"]) < 1e-5 * row["motor_work"]
    from stickslip_sim.stairs.convergence import markdown

    md = markdown([row])
    assert md.splitlines()[2].startswith(f"| traction | 2 | {row['slip']:.4f} / ")
    for bad in (["--dt", "x"], ["--c", "-1"], ["--dt", "0"]):
        r = CliRunner().invoke(cli, ["bench", "contact", *bad])
        assert r.exit_code == 2 and "Invalid value" in r.output, r.output
