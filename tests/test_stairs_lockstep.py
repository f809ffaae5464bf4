"""The robot on the stairs in lockstep: the climb, energy balance, determinism, CLI."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_sim.stairs.robot import RobotPlant
from stickslip_sim.stairs.scenario import StairsScenario, run_stairs


@pytest.fixture(scope="module")
def velocity_climb():
    """One full velocity-control climb at the paper's friction (mu_s 0.7, mu_k 0.5)."""
    scn = StairsScenario()
    assert (scn.friction.mu_s, scn.friction.mu_k) == (0.7, 0.5)
    return scn, run_stairs("velocity", scn)


def test_velocity_control_reaches_the_top(velocity_climb):
    scn, res = velocity_climb
    assert res.outcome == "top"
    # the finish line is the rear axle past the last riser: the rear wheel on the landing
    last = res.rows[-1]
    col = res.columns.index
    # (rows are sampled at the tick's SYNC, one tick (0.6 mm at 60 mm/s) before the check)
    assert last[col("body_x")] >= scn.finish_x - 1e-3
    assert last[col("body_z")] == pytest.approx(scn.stairs.top + scn.geometry.r, abs=3e-3)
    # the commanded traverse is about the paper's 1074 mm, at 60 mm/s
    assert 1.0 < scn.finish_x < 1.2
    assert 15.0 < res.time < 30.0


def test_energy_balance_over_a_climb(velocity_climb):
    """motor work = dKE + dPE + damping + contact (tangential + normal) + stops/contacts."""
    _, res = velocity_climb
    e = res.energy
    assert e["motor_work"] > 10.0
    assert e["potential"] > 0.0  # the robot rose by two steps
    for k in ("damping", "contact_tangential", "contact_normal"):
        assert e[k] > 0.0, k  # dissipation is dissipation
    assert abs(e["residual"]) < 0.01 * e["motor_work"]  # the target: 1 % of the motor work
    assert abs(e["residual"]) < 1e-4 * e["motor_work"]  # what it is: ~1e-7
    # per-wheel contact dissipation (the penetrations' storage excluded) adds up to the plant
    # total; 1e-4: per wheel, the storage is taken at the positions the last step started from
    per_wheel = sum(w["contact_work"] for w in res.wheels.values())
    assert per_wheel == pytest.approx(e["contact_tangential"] + e["contact_normal"], rel=1e-4)


def test_zero_torque_energy_change_is_minus_dissipation():
    scn = StairsScenario()
    plant = RobotPlant(scn.geometry, scn.stairs, scn.friction, scn.law, scn.plant_dt, settle=0.0)
    for _ in range(1500):  # dropped from its start pose (not settled): it falls onto its wheels
        plant.step({})
    e = plant.energy()
    assert e.motor_work == 0.0
    change = e.kinetic + e.potential + e.elastic
    dissipated = e.damping + e.contact_tangential + e.contact_normal + e.constraint
    assert change < 0.0 and dissipated > 0.0
    assert change == pytest.approx(-dissipated, rel=1e-3, abs=1e-6)


def test_lockstep_is_deterministic(tmp_path):
    runner = CliRunner()
    outs = []
    for i in range(2):
        p = tmp_path / f"t{i}.csv"
        r = runner.invoke(cli, ["sim", "stairs", "--controller", "traction", "--max-time", "1.5",
                                "--out", str(p)])
        assert r.exit_code == 0, r.output
        outs.append(p.read_bytes())
    assert outs[0] == outs[1]
    head = outs[0].split(b"\n", 1)[0].decode()
    for c in ("t", "wheel", "omega", "alpha_hat", "state", "torque", "slip_velocity", "traction",
              "normal_force", "mu_s_n", "mu_k_n", "body_x", "body_z", "body_pitch", "linkage"):
        assert c in head.split(","), c


def test_sim_stairs_json_and_bad_input(tmp_path):
    runner = CliRunner()
    r = runner.invoke(cli, ["sim", "stairs", "--controller", "velocity", "--max-time", "0.5",
                            "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output[r.output.index("{"):])
    assert s["outcome"] == "timeout" and set(s["wheels"]) == {"1", "2", "3"}
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nrocker_a = -0.1\n")
    r = runner.invoke(cli, ["sim", "stairs", "--geometry", str(bad)])
    assert r.exit_code != 0
    assert "rocker_a: must be > 0" in r.output and "Traceback" not in r.output
    st = tmp_path / "st.toml"
    st.write_text("[stairs]\nfirst_riser = 0.5\n")
    r = runner.invoke(cli, ["sim", "stairs", "--stairs", str(st)])
    assert r.exit_code != 0 and "[stairs] first_riser: wheel w2 starts inside a step" in r.output


def test_stuck_ends_the_run():
    """A riser no one climbs: the run ends as stuck, not at a fixed time."""
    scn = StairsScenario()
    scn = replace(scn, stairs=replace(scn.stairs, rise=0.10), stuck_time=2.0)
    res = run_stairs("velocity", scn)
    assert res.outcome == "stuck"
    assert res.time < 20.0
