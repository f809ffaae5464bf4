"""``design reach`` over jitter seeds: deterministic, the same in a process pool, the
>= 4 of 5 rule, the seeds' summary in the JSON, one-line errors."""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.core.params import PIDParams
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs import reach
from stickslip_sim.stairs.catalog import resolve_stairs
from stickslip_sim.stairs.geometry import DATA, default_robot

#: one 30 mm riser (climbed) and one 250 mm riser (not), short: a cheap scan
BASE = replace(resolve_stairs("building").stairs, steps=1, landing=0.6)
RISES = (0.03, 0.25)


def _run(*args: object) -> Any:
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_the_default_share_of_seeds_is_four_of_five() -> None:
    assert [reach.default_min_tops(n) for n in (1, 2, 3, 4, 5, 10)] == [1, 2, 3, 4, 4, 8]
    with pytest.raises(ValueError, match="seeds"):
        reach.default_min_tops(0)


def test_a_value_counts_when_enough_seeds_reach_the_top() -> None:
    climbs = [{"outcome": o, "time": t, "slip_distance": s}
              for o, t, s in (("top", 30.0, 0.5), ("top", 31.0, 0.7), ("stuck", 12.0, 2.0),
                              ("top", 29.0, 0.6), ("top", 40.0, 0.9))]
    v = reach._summary(0.1, climbs, 4)
    assert (v["tops"], v["seeds"], v["fraction"], v["climbed"]) == (4, 5, 0.8, True)
    assert v["time"] == {"median": 30.5, "min": 29.0, "max": 40.0}  # over the tops only
    assert reach._summary(0.1, climbs, 5)["climbed"] is False
    none = reach._summary(0.1, climbs[2:3], 1)
    assert none["climbed"] is False and none["time"]["median"] is None


def test_seeds_are_deterministic_and_a_pool_gives_the_same_climbs() -> None:
    kw: dict[str, Any] = {"rises": RISES, "seeds": (0, 1), "jitter": 0.001}
    one = reach.tallest_riser(default_robot(), BASE, FrictionParams(), "velocity", **kw)
    assert [(c["rise"], c["seed"]) for c in one.climbs] == [(0.03, 0), (0.03, 1),
                                                             (0.25, 0), (0.25, 1)]
    assert [c["outcome"] for c in one.climbs] == ["top", "top", "stuck", "stuck"]
    assert one.best == 0.03
    assert [(v["rise"], v["tops"], v["climbed"]) for v in one.values] == [
        (0.03, 2, True), (0.25, 0, False)]
    # the jitter is applied: the two seeds' climbs of the 30 mm riser differ
    assert one.climbs[0]["slip_distance"] != one.climbs[1]["slip_distance"]
    with ProcessPoolExecutor(2) as ex:
        pooled = reach.tallest_riser(default_robot(), BASE, FrictionParams(), "velocity",
                                     executor=ex, **kw)
    assert pooled.climbs == one.climbs and pooled.values == one.values


def test_given_gains_replace_the_shipped_pid() -> None:
    fr = FrictionParams()
    shipped = reach.tallest_riser(default_robot(), BASE, fr, "velocity", rises=(0.03,))
    paper = reach.tallest_riser(default_robot(), BASE, fr, "velocity", rises=(0.03,),
                                pid=PIDParams())  # kp 3, ki 30
    assert shipped.climbs[0]["slip_distance"] != paper.climbs[0]["slip_distance"]
    per_wheel = reach.tallest_riser(default_robot(), BASE, fr, "velocity", rises=(0.03,),
                                    wheel_pids=(PIDParams(),) * 3)
    assert per_wheel.climbs == paper.climbs  # the same PID on every wheel


def test_cli_reports_the_seeds_per_value(tmp_path: Path) -> None:
    st = tmp_path / "one.toml"
    st.write_text("[stairs]\nrise = 0.03\nrun = 0.28\nsteps = 1\nlanding = 0.6\n"
                  "first_riser = 0.8\n")
    out = tmp_path / "r.json"
    r = _run("design", "reach", "--stairs", st, "--controller", "velocity", "--scan", "friction",
             "--seeds", 2, "--tuned", DATA / "tuned.toml", "--out", out)
    assert r.exit_code == 0, r.output
    got = json.loads(out.read_text())
    assert (got["seeds"], got["jitter"], got["min_tops"]) == ([0, 1], 0.001, 2)
    assert got["gains"]["velocity"] == "tuned"
    assert got["gains"]["tuned"]["contender"] == "velocity_pid"
    vals = got["controllers"]["velocity"]["values"]
    assert [(v["mu_s"], v["mu_k"]) for v in vals] == list(reach.FRICTION_PAIRS)
    assert all(v["seeds"] == 2 and len(v["outcomes"]) == 2 for v in vals)
    assert "lowest friction climbed" in r.output


@pytest.mark.parametrize(("args", "msg"), [
    (["--seeds", "2", "--jitter", "0"], "must be above 0 with --seeds > 1"),
    (["--seeds", "3", "--min-tops", "4"], "must be at most --seeds (3), got 4"),
    (["--jitter", "10"], "--jitter"),
])
def test_bad_seed_input_is_one_line(args: list[str], msg: str) -> None:
    r = _run("design", "reach", "--controller", "velocity", *args)
    assert r.exit_code != 0 and msg in r.output.strip().splitlines()[-1], r.output


def _flat_speed(columns: Any, rows: Any) -> float:
    """The chassis' mean speed [m/s] over the second half of a run on the flat."""
    import numpy as np

    a = np.asarray(rows, dtype=float)
    t, x = a[:, columns.index("t")], a[:, columns.index("body_x")]
    h = len(t) // 2
    return float((x[-1] - x[h]) / (t[-1] - t[h]))


def test_the_set_points_are_60_mm_s_on_the_robot_s_own_wheel(tmp_path: Path) -> None:
    """The building robot's 75 mm wheels: the shipped controllers (the config's radius is
    today's 60 mm) run their 60 mm/s set point on the robot's own wheel, on the flat
    (run_stairs' defaults and sim stairs alike; sim stairs' velocity layout ran 50 mm/s at
    the config's radius here)."""
    from stickslip_fw.runtime.trace import read_trace
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    ns = resolve_stairs("building")
    g = ns.robot()
    assert g.r > 0.07
    scn = StairsScenario(geometry=g, stairs=ns.stairs, max_time=2.0)
    for c in ("traction-all", "velocity"):
        res = run_stairs(c, scn, path="core")
        assert _flat_speed(res.columns, res.rows) == pytest.approx(0.06, rel=0.05), c
    trace = tmp_path / "t.csv"
    r = _run("sim", "stairs", "--stairs", "building", "--controller", "velocity",
             "--max-time", 2, "--out", trace)
    assert r.exit_code == 0, r.output
    cols = read_trace(trace)
    pairs = [(float(t), float(x)) for t, x in zip(cols["t"], cols["body_x"], strict=True)
             if t and x]
    assert _flat_speed(("t", "body_x"), pairs) == pytest.approx(0.06, rel=0.05)
