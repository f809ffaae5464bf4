"""Both sides of the robot in 3-D (``StairsScenario(model="3d")``): the planar climb reproduced
with identical sides, unequal sides told apart, the energy balance, the CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.geometry import GeometryError
from stickslip_sim.stairs.robot3d import Robot3DPlant
from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

FIGURES = ("slip_distance", "slip_sliding", "contact_work", "motor_energy", "work_in")


@pytest.fixture(scope="module")
def planar_and_3d():
    """The reference velocity climb (mu_s 0.7 / mu_k 0.5), planar and 3-D with both sides alike."""
    return (run_stairs("velocity", StairsScenario()),
            run_stairs("velocity", StairsScenario(model="3d")))


@pytest.fixture(scope="module")
def low_friction_left():
    """3-D: left side at 0.7 / 0.5, right side at 1.0 / 0.8, the same stairs."""
    scn = StairsScenario(model="3d", friction=replace(FrictionParams(), mu_s=0.7, mu_k=0.5),
                         right_friction=replace(FrictionParams(), mu_s=1.0, mu_k=0.8))
    return run_stairs("velocity", scn)


def test_identical_sides_reproduce_the_planar_climb(planar_and_3d):
    """Both sides alike, the 3-D robot is two copies of the planar one: same outcome, the same
    arrival time, each side's wheel figures those of the planar wheels, twice the energy.

    Tolerance 1 %: the two runs differ only by rounding (MuJoCo's solver on a twice heavier
    system with a roll joint, the 3-D loop's lateral lever arms at a roll of ~1e-17 rad), which
    stick-slip transitions could amplify; measured here they agree to about 1e-5.
    """
    planar, three = planar_and_3d
    assert planar.outcome == three.outcome == "top"
    assert three.time == pytest.approx(planar.time, abs=0.05)
    assert set(three.wheels) == {1, 2, 3, 4, 5, 6}
    for n in (1, 2, 3):
        for k in FIGURES:
            p = planar.wheels[n][k]
            for m in (n, n + 3):  # left and right wheel of the same place
                assert three.wheels[m][k] == pytest.approx(p, rel=0.01, abs=1e-3), (m, k)
    for k in ("motor_work", "potential", "contact_tangential", "damping"):
        assert three.energy[k] == pytest.approx(2.0 * planar.energy[k], rel=0.01), k
    t = three.three_d
    assert t is not None and abs(t["roll_peak"]) < 1e-9  # symmetric: no roll
    assert abs(t["yaw_moment"]["peak"]) < 1e-6  # and no yaw moment
    assert three.law_check()["passed"]


def test_energy_balance_closes_in_3d(planar_and_3d, low_friction_left):
    for res in (planar_and_3d[1], low_friction_left):
        e = res.energy
        assert e["motor_work"] > 20.0 and e["potential"] > 0.0
        for k in ("damping", "contact_tangential", "contact_normal"):
            assert e[k] > 0.0, k
        assert abs(e["residual"]) < 1e-4 * e["motor_work"]  # as the planar climb: ~1e-6
        per_wheel = sum(w["contact_work"] for w in res.wheels.values())
        assert per_wheel == pytest.approx(e["contact_tangential"] + e["contact_normal"],
                                          rel=1e-4)


def test_a_low_friction_side_gives_different_wheels_and_roll(low_friction_left):
    res = low_friction_left
    assert res.outcome == "top"
    t = res.three_d
    assert t is not None
    assert (t["left"]["mu_s"], t["right"]["mu_s"]) == (0.7, 1.0)
    # the grippier right side slips less and does more of the work
    assert t["right"]["slip_distance"] < 0.9 * t["left"]["slip_distance"]
    assert t["right"]["work_in"] > 1.1 * t["left"]["work_in"]
    for n in (1, 2, 3):
        assert res.wheels[n + 3]["slip_distance"] != pytest.approx(
            res.wheels[n]["slip_distance"], rel=0.05), n
    assert t["roll_peak"] > 1e-5  # unequal loads roll the chassis (a little: same stairs)
    assert t["yaw_moment"]["peak"] > 1.0  # [N m] the held yaw moment of the unequal pushes
    # each side's rows checked against its own friction law
    assert res.law_check()["passed"]


def test_a_lower_stair_on_one_side_rolls_the_robot():
    """Right side on 30 mm risers, left on 50 mm: on the landings the chassis rolls by about
    atan(2 x 20 mm / track)."""
    base = StairsScenario(model="3d")
    res = run_stairs("velocity", replace(base, right_stairs=replace(base.stairs, rise=0.03)))
    assert res.outcome == "top"
    t = res.three_d
    assert t is not None
    expected = math.atan2(base.stairs.top - 0.06, base.geometry.track)
    assert t["roll_final"] == pytest.approx(expected, rel=0.05)  # left (y > 0) up: positive
    assert t["right"]["slip_distance"] != pytest.approx(t["left"]["slip_distance"], rel=0.05)


def test_3d_plant_refuses_a_right_wheel_inside_a_step():
    base = StairsScenario()
    with pytest.raises(GeometryError, match=r"\[right stairs\] first_riser: wheel w4"):
        Robot3DPlant(base.geometry, base.stairs, replace(base.stairs, first_riser=0.5))


def test_scenario_refuses_right_side_without_3d():
    with pytest.raises(ValueError, match="need model = '3d'"):
        StairsScenario(right_friction=FrictionParams())
    with pytest.raises(ValueError, match="model: must be one of"):
        StairsScenario(model="4d")  # type: ignore[arg-type]


def test_sim_stairs_3d_cli_json_and_bad_input(tmp_path):
    runner = CliRunner()
    r = runner.invoke(cli, ["sim", "stairs", "--model", "3d", "--controller", "velocity",
                            "--right-mu-s", "1.0", "--right-mu-k", "0.8", "--max-time", "0.5",
                            "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output[r.output.index("{"):])
    assert s["model"] == "3d" and set(s["wheels"]) == {"1", "2", "3", "4", "5", "6"}
    assert s["scenario"]["right"]["mu_s"] == 1.0 and s["scenario"]["mu_s"] == 0.7
    assert s["three_d"]["right"]["mu_k"] == 0.8
    r = runner.invoke(cli, ["sim", "stairs", "--model", "3d", "--max-time", "0.3"])
    assert r.exit_code == 0, r.output
    assert "w6" in r.output and "roll:" in r.output
    traces = []
    for i in range(2):  # deterministic, with the roll column and rows of all six wheels
        p = tmp_path / f"t{i}.csv"
        r = runner.invoke(cli, ["sim", "stairs", "--model", "3d", "--right-mu-s", "1.0",
                                "--right-mu-k", "0.8", "--max-time", "0.5", "--out", str(p)])
        assert r.exit_code == 0, r.output
        traces.append(p.read_bytes())
    assert traces[0] == traces[1]
    lines = traces[0].decode().splitlines()
    head = lines[0].split(",")
    assert head[-1] == "roll" and "linkage" in head
    assert {ln.split(",")[head.index("wheel")] for ln in lines[1:]} == set("123456")
    for args, msg in (
            (["--right-mu-s", "1.0"], "--right-mu-s: need --model 3d"),
            (["--model", "3d", "--right-mu-s", "0.6", "--right-mu-k", "0.8"],
             "right mu_k (0.8) must be below right mu_s (0.6)"),
            (["--model", "3d", "--right-stairs", "nope"], "nope"),
            (["--model", "3d", "--right-mu-k", "-1"], "mu_k")):
        r = runner.invoke(cli, ["sim", "stairs", "--max-time", "0.1", *args])
        assert r.exit_code == 2, (args, r.output)
        assert msg in r.output and "Traceback" not in r.output, (args, r.output)
    st = tmp_path / "st.toml"
    st.write_text("[stairs]\nfirst_riser = 0.5\n")
    r = runner.invoke(cli, ["sim", "stairs", "--model", "3d", "--right-stairs", str(st)])
    assert r.exit_code == 1
    assert "[right stairs] first_riser: wheel w5 starts inside a step" in r.output
    assert "Traceback" not in r.output


def test_3d_compiled_loop_matches_the_python_reference():
    """The C loop's 3-D mode (each side's features, friction and stop, the lateral lever arms,
    the yaw moment) does the Python reference's arithmetic: bit for bit."""
    from stickslip_sim.stairs import fast

    if fast.load() is None:
        pytest.skip(f"compiled loop unavailable: {fast.why_not}")
    scn = StairsScenario()
    right = replace(scn.stairs, rise=0.03)
    grippy = replace(FrictionParams(), mu_s=1.0, mu_k=0.8)
    out = []
    for compiled in (False, True):
        p = Robot3DPlant(scn.geometry, scn.stairs, right, scn.friction, grippy,
                         compiled=compiled)
        assert p.compiled is compiled
        for k in range(300):  # 3 s: into the first risers, then back off; the sides unequal
            tau = 4.0 if k < 200 else -2.0
            p.step_held({n: tau * (1.0 if n < 4 else 1.2) for n in p.nodes}, 10)
        out.append((p.body(), p.roll(), [p.truth(n) for n in p.nodes], p.energy(),
                    p.yaw_moment, p.redone, p.linkage_angles()))
    assert out[0] == out[1]
    assert abs(out[0][1]) > 1e-3 and out[0][4]["peak"] > 1.0  # it rolled and pushed unequally
