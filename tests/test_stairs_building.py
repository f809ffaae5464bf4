"""Building stairs (issue 15): the named stairs files and their family, the linkage search
(seeded, reproducible, every design in its file), the shipped design's score, the climbs of
the building flight, and the chassis/link collisions with the stairs."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from repro import GEOMETRY_REL, across_machines, printed, same_machine
from stickslip_cli.main import cli
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs import linkage as lk
from stickslip_sim.stairs.catalog import family, named_stairs, resolve_stairs
from stickslip_sim.stairs.design import fourbar
from stickslip_sim.stairs.geometry import (
    DATA,
    GeometryError,
    RobotGeometry,
    default_robot,
    load_robot,
)
from stickslip_sim.stairs.mjcf import build_mjcf
from stickslip_sim.stairs.scenario import setups_for


def _run(*args: object) -> Any:
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_the_named_stairs_load_with_rise_run_robot_and_friction() -> None:
    ns = named_stairs()
    assert set(ns) >= {"reference", "building"}
    ref, b = ns["reference"], ns["building"]
    assert (ref.stairs.rise, ref.stairs.run, ref.stairs.steps) == (0.05, 0.30, 2)
    assert ref.robot() == default_robot() and (ref.mu_s, ref.mu_k) == (0.7, 0.5)
    assert 0.15 <= b.stairs.rise <= 0.17 and 0.25 <= b.stairs.run <= 0.30
    assert b.stairs.steps >= 3 and b.stairs.landing >= 0.5
    assert 0.9 <= b.mu_s <= 1.0 and 0.7 <= b.mu_k <= 0.8
    assert b.robot_path.name == "robot_building.toml"
    # issue 22: no solid 60 mm design climbs the flight; the builder's change, a 75 mm wheel
    # (and a higher chassis underside), Table 1's masses kept
    assert 0.06 < b.robot().r <= 0.10 and b.robot().total_mass == default_robot().total_mass


def test_the_family_spans_risers_100_to_180_and_runs_240_to_320() -> None:
    fam = family("building")
    rises = {round(s.rise, 3) for s in fam}
    runs = {round(s.run, 3) for s in fam}
    assert min(rises) == 0.10 and max(rises) == 0.18 and min(runs) == 0.24 and max(runs) == 0.32
    assert len(fam) == len(rises) * len(runs)


def test_an_unknown_stairs_is_one_line() -> None:
    with pytest.raises(GeometryError, match="neither a shipped stairs"):
        resolve_stairs("nowhere")
    r = _run("sim", "stairs", "--stairs", "nowhere")
    assert r.exit_code != 0 and "nowhere" in r.output.strip().splitlines()[-1]


def test_sim_stairs_lists_the_stairs_with_rise_and_run() -> None:
    r = _run("sim", "stairs", "--list")
    assert r.exit_code == 0, r.output
    line = next(x for x in r.output.splitlines() if x.startswith("building"))
    assert "rise  160 mm" in line and "run  280 mm" in line
    assert "reference" in r.output and "family" in r.output
    h = _run("sim", "stairs", "--help")
    assert "building (rise 160 mm" in " ".join(h.output.split())


def test_the_traction_all_layout_puts_every_wheel_on_traction() -> None:
    from stickslip_fw.config import ROBOT_TRACTION, ROBOT_VELOCITY

    s = setups_for("traction-all", (1, 2, 3), ROBOT_TRACTION, ROBOT_VELOCITY)
    assert {w.kind for w in s} == {"traction"}
    with pytest.raises(ValueError, match="controller"):
        setups_for("bogus", (1,), ROBOT_TRACTION, ROBOT_VELOCITY)  # type: ignore[arg-type]


def test_the_search_is_reproducible_and_writes_every_design(tmp_path: Path) -> None:
    s = [replace(resolve_stairs("building").stairs, rise=0.08, steps=1, landing=0.6)]
    fr = FrictionParams(mu_s=1.0, mu_k=0.8)
    seen: list[lk.Evaluation] = []
    a = lk.search(s, fr, seed=3, budget=2, popsize=2, on_eval=seen.append)
    b = lk.search(s, fr, seed=3, budget=2, popsize=2)
    # same machine (tests/repro.py): the seeded search again, bit for bit
    same_machine([e.as_dict() for e in a], [e.as_dict() for e in b], "the search repeated")
    assert len(seen) == len(a) >= 2
    with pytest.raises(ValueError, match="seed"):
        lk.search(s, fr, seed=-1, budget=2)


def test_a_jittered_screening_climb_is_seeded_and_moves_with_the_seed() -> None:
    s = replace(resolve_stairs("building").stairs, rise=0.08, steps=1, landing=0.6)
    g, fr = resolve_stairs("building").robot(), FrictionParams(mu_s=1.0, mu_k=0.8)
    plain = lk.climb(g, s, fr, max_time=6.0)
    assert lk.climb(g, s, fr, max_time=6.0, jitter=1e-3, seed=0) != plain  # it samples late
    a = lk.climb(g, s, fr, max_time=6.0, jitter=1e-3, seed=1)
    same_machine(a, lk.climb(g, s, fr, max_time=6.0, jitter=1e-3, seed=1), "seed 1 again")
    assert a.seed == 1 and plain.seed == 0
    assert a != lk.climb(g, s, fr, max_time=6.0, jitter=1e-3, seed=2)
    # below the plant step: no jitter at all (the plain climb, bit for bit)
    assert lk.climb(g, s, fr, max_time=6.0, jitter=1e-5, seed=3) == plain
    with pytest.raises(ValueError, match="jitter"):
        lk.climb(g, s, fr, jitter=0.01)


def test_a_design_is_scored_over_every_stairs_and_jitter_seed() -> None:
    s = [replace(resolve_stairs("building").stairs, rise=h, steps=1, landing=0.6)
         for h in (0.06, 0.08)]
    fr = FrictionParams(mu_s=1.0, mu_k=0.8)
    ev = lk.evaluate(lk.START, s, fr, seeds=3, jitter=1e-3)
    assert [(c.rise, c.seed) for c in ev.climbs] == [(h, k) for h in (0.06, 0.08)
                                                     for k in range(3)]
    assert ev.score == sum(c.score for c in ev.climbs) / 6
    assert len(lk.evaluate(lk.START, s, fr, seeds=3).climbs) == 2  # no jitter: one per stairs
    with pytest.raises(ValueError, match="seeds"):
        lk.evaluate(lk.START, s, fr, seeds=0, jitter=1e-3)


def test_the_builders_dimensions_join_the_space_only_when_asked() -> None:
    assert lk.space() == lk.SPACE
    wide = lk.space(radius=True, clearance=True, spacing=True)
    names = [q.name for q in wide]
    assert names == [q.name for q in lk.SPACE] + ["r", "ground_clearance"]
    bounds = {q.name: (q.lo, q.hi) for q in wide}
    assert bounds["r"] == (0.06, 0.10) and bounds["x2"][1] > 0.55 and bounds["arm"][1] > 0.40
    assert [q.name for q in lk.space(clearance=True)][-1] == "ground_clearance"
    p = dict(lk.START, r=0.08, ground_clearance=0.09)
    assert lk.decode(lk.encode(p, wide), wide) == pytest.approx(p)
    g, g0 = lk.build(p), lk.build(lk.START)
    assert (g.r, g.ground_clearance) == (0.08, 0.09)
    assert (g.total_mass, g.J, g.wheel_mass) == (g0.total_mass, g0.J, g0.wheel_mass)
    assert g0.r == 0.06


def test_a_design_is_built_with_its_own_centre_of_mass_inside_its_own_body() -> None:
    # a clearance 67.7 mm above the axles at r = 60 mm, the design's centre of mass at 77.7 mm:
    # inside its body, though the default robot's (60 mm above the axles) would not be
    p = dict(lk.START, com_z=0.0777, ground_clearance=0.1277)
    g = lk.build(p)
    assert g.ground_clearance == 0.1277 and g.chassis_com[1] == 0.0777
    assert g.chassis_com[1] >= g.ground_clearance - g.r
    # where the base's centre of mass was inside too, the same geometry as the clearance set
    # on the base before the linkage was built (the searches' histories stay as they were)
    q = dict(p, ground_clearance=0.11)
    g0 = RobotGeometry()
    assert lk.build(q) == fourbar(base=replace(g0, ground_clearance=0.11),
                                  **lk.design_point(q))
    with pytest.raises(GeometryError, match="chassis_com"):  # below its underside: rejected
        lk.build(dict(p, com_z=0.05))


def test_the_search_on_a_process_pool_finds_what_it_finds_in_this_process() -> None:
    from stickslip_sim.stairs.compare import make_executor

    s = [replace(resolve_stairs("building").stairs, rise=0.08, steps=1, landing=0.6)]
    fr = FrictionParams(mu_s=1.0, mu_k=0.8)
    params = lk.space(radius=True)
    kw: dict[str, Any] = dict(seed=4, budget=8, popsize=2, seeds=2, jitter=1e-3,
                              params=params)
    a = lk.search(s, fr, **kw)
    with make_executor("process", 2) as ex:
        b = lk.search(s, fr, executor=ex, **kw)
    same_machine([e.as_dict() for e in a], [e.as_dict() for e in b], "pool against serial")
    assert len(a) >= 4 and all("r" in e.point for e in a)
    assert [e.index for e in a] == list(range(len(a)))
    assert sum(len(e.climbs) for e in a) <= 8
    with pytest.raises(ValueError, match="budget: must be >= 2"):
        lk.search(s, fr, **{**kw, "budget": 1})


def test_the_search_command_names_every_option_that_is_not_the_default() -> None:
    assert lk.search_command(1, 330, 10, 3, 1e-3) == "design linkage --seed 1 --budget 330"
    assert lk.search_command(2, 90, 6, 1, 0.002, radius=True, clearance=True,
                             spacing=True) == ("design linkage --seed 2 --budget 90 "
                                               "--popsize 6 --seeds 1 --jitter 2 "
                                               "--vary-radius --vary-clearance "
                                               "--wide-spacing")


def test_design_linkage_cli_searches_the_builders_dimensions_when_asked(tmp_path: Path) -> None:
    robot = tmp_path / "robot.toml"
    r = _run("design", "linkage", "--seed", 2, "--budget", 3, "--popsize", 2, "--seeds", 1,
             "--vary-radius", "--vary-clearance", "--workers", 2, "--write", robot, "--json")
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert res["space"][-2:] == ["r", "ground_clearance"] and res["workers"] == 2
    assert res["command"] == ("stickslip design linkage --seed 2 --budget 3 --popsize 2 "
                              "--seeds 1 --vary-radius --vary-clearance")
    g = load_robot(robot)
    assert g.r == pytest.approx(res["best"]["point"]["r"], rel=1e-12)
    assert g.ground_clearance == pytest.approx(res["best"]["point"]["ground_clearance"],
                                               rel=1e-12)
    head = " ".join(robot.read_text().split())
    assert f"`{res['command']}`" in head and f"r = {g.r * 1e3:.0f} mm" in head


def test_design_linkage_cli_writes_each_design_and_a_loadable_robot(tmp_path: Path) -> None:
    out, robot = tmp_path / "designs.jsonl", tmp_path / "robot.toml"
    r = _run("design", "linkage", "--seed", 2, "--budget", 3, "--popsize", 2, "--seeds", 1,
             "--out", out, "--write", robot, "--json")
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(lines) == res["designs"] >= 1
    assert max(x["score"] for x in lines) == res["best"]["score"]
    g, want = load_robot(robot), lk.build(res["best"]["point"])
    # angles go through degrees in the file: equal to the last bits
    assert replace(g, rocker_a_angle=want.rocker_a_angle, stops=want.stops) == want
    assert g.rocker_a_angle == pytest.approx(want.rocker_a_angle, rel=1e-12)
    assert "--seed 2 --budget 3" in robot.read_text()


def _shipped_header() -> dict[str, str]:
    """What the shipped robot file's header says (``linkage.robot_header``): the command that
    found it, the design's index, its score, its climbs' outcomes and design point as printed."""
    head = " ".join(ln.lstrip("# ") for ln in (DATA / "robot_building.toml").read_text()
                    .splitlines() if ln.startswith("#"))
    m = re.search(r"Found by `stickslip (design linkage[^`]*)`.*?design #(\d+),\s*score "
                  r"(\d+\.\d+).*?rise/run: ([^)]*)\)\.\s*Design point: (\S.*?)\s*"
                  r"(?:Searched|See|$)", head)
    assert m is not None, head[:400]
    return {"command": m[1], "index": m[2], "score": m[3], "climbs": m[4], "point": m[5]}


def test_the_shipped_design_reproduces_its_score() -> None:
    """Across machines (tests/repro.py): the shipped geometry's score (the search's: every
    search stairs over its jitter seeds, the solid model at the default plant) prints as its
    file's header says, and so do its climbs' outcomes."""
    head = _shipped_header()
    assert "--seeds" not in head["command"] and "--jitter" not in head["command"]
    g = load_robot(DATA / "robot_building.toml")
    fr = lk.search_friction()
    climbs = [lk.climb(g, s, fr, jitter=lk.JITTER, seed=k) for s in lk.search_stairs()
              for k in range(lk.SEARCH_SEEDS)]
    printed(sum(c.score for c in climbs) / len(climbs), head["score"],
            "the shipped design's score")
    assert "; ".join(f"{c.rise * 1e3:.0f}/{c.run * 1e3:.0f} mm {c.outcome}"
                     for c in climbs) == head["climbs"]


def test_the_building_flight_under_velocity_control_with_the_links_on_top() -> None:
    # issue 22: the solid re-design (75 mm wheels) climbs its flight, every wheel to the top
    ns = resolve_stairs("building")
    c = lk.climb(ns.robot(), ns.stairs, FrictionParams(mu_s=ns.mu_s, mu_k=ns.mu_k))
    assert c.outcome == "top" and c.heights == (ns.stairs.top,) * 3
    # the shipped design's links clear this flight; where links touch a flight they do not
    # sink into it (below, and the collision test)
    assert c.max_penetration < 2e-3
    tall = replace(ns.stairs, rise=0.18, run=0.26)
    c2 = lk.climb(ns.robot(), tall, FrictionParams(mu_s=ns.mu_s, mu_k=ns.mu_k))
    assert c2.max_penetration < 2e-3


@pytest.mark.parametrize("controller", ["velocity", "traction"])
def test_sim_stairs_building_solid_outcome(controller: str) -> None:
    # issue 22: the solid re-design reaches the top under either controller
    r = _run("sim", "stairs", "--stairs", "building", "--controller", controller, "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output[r.output.index("{"):])
    assert d["outcome"] == "top", d["outcome"]
    assert d["scenario"]["rise"] >= 0.15 and d["scenario"]["mu_s"] >= 0.9


def test_the_chassis_and_links_collide_with_the_stairs_stiffly() -> None:
    import mujoco

    xml = build_mjcf(default_robot(), resolve_stairs("building").stairs)
    m = mujoco.MjModel.from_xml_string(xml)
    chassis = [m.geom(i) for i in range(m.ngeom) if m.geom(i).name.startswith("chassis")]
    steps = [m.geom(i) for i in range(m.ngeom) if m.geom(i).name.startswith("step")]
    assert chassis and steps
    for g in (*chassis, *steps):
        assert g.solref[0] == pytest.approx(0.004)
    # robot geoms collide with stair geoms, not with each other
    cg, sg = chassis[0], steps[0]
    assert int(cg.contype[0]) & int(sg.conaffinity[0])
    assert not int(cg.contype[0]) & int(cg.conaffinity[0])


def test_a_stairs_file_without_climb_is_todays_robot_at_the_papers_friction(
        tmp_path: Path) -> None:
    st = tmp_path / "mine.toml"
    st.write_text("[stairs]\nrise = 0.04\n")
    ns = resolve_stairs(st)
    assert ns.robot() == default_robot() and (ns.mu_s, ns.mu_k) == (0.7, 0.5)
    st.write_text("[stairs]\nrise = 0.04\n[climb]\nmu_s = 0.5\nmu_k = 0.6\n")
    with pytest.raises(GeometryError, match="mu_k"):
        resolve_stairs(st)
    st.write_text("[stairs]\nrise = 0.04\n[climb]\nfriction = 1\n")
    with pytest.raises(GeometryError, match="friction: unknown key"):
        resolve_stairs(st)


def test_reach_reports_the_tallest_riser_climbed() -> None:
    from stickslip_sim.stairs.reach import tallest_riser

    base = replace(resolve_stairs("building").stairs, steps=1, landing=0.6)
    # (at eq. 17's 20 N s/mm today's robot does not climb this flight's single 40 mm riser at
    # 0.7/0.5 under velocity control: stuck at 0.5 and 0.25 ms; it did at 2 N s/mm)
    r = tallest_riser(default_robot(), base, FrictionParams(), "velocity", rises=(0.03, 0.25))
    assert r.best == 0.03
    assert [c["outcome"] for c in r.climbs] == ["top", "stuck"]


def test_the_search_history_figure(tmp_path: Path) -> None:
    from stickslip_sim.figures import robot as rf

    p = tmp_path / "h.png"
    rf.plot_search([0.1, 0.5, 1.1], [["stuck"], ["stuck"], ["top"]], p)
    assert p.stat().st_size > 1000
    with pytest.raises(rf.FigureError, match="no design"):
        rf.plot_search([], [], tmp_path / "e.png")


@pytest.mark.parametrize(("args", "msg"), [
    (["design", "linkage", "--budget", "1"], "budget: must be >= 9 climbs"),
    (["design", "linkage", "--seeds", "2", "--budget", "5"], "budget: must be >= 6 climbs"),
    (["design", "linkage", "--jitter", "0", "--budget", "2"], "budget: must be >= 3 climbs"),
    (["design", "linkage", "--mu-s", "0.5", "--mu-k", "0.6"], "mu_k: must be in (0, mu_s"),
    (["sim", "stairs", "--stairs", "building", "--mu-k", "1.2"], "must be below mu_s"),
])
def test_bad_search_and_friction_input_is_one_line(args: list[str], msg: str) -> None:
    r = _run(*args)
    assert r.exit_code != 0 and msg in r.output.strip().splitlines()[-1], r.output


@pytest.mark.hil  # the whole search: 432 climbs, about 5-10 min in one process (make hil)
def test_design_linkage_seed_reproduces_the_shipped_design_and_score(tmp_path: Path) -> None:
    """Across machines (tests/repro.py): the command of the shipped robot file's header, run
    again with ``--write``, finds the same design (index, climbs' outcomes: equal), its score
    and design point print as the header's, and the written geometry is the shipped one
    within a relative 1e-9 (every searched number; the last bits differ across CPUs)."""
    head = _shipped_header()
    written = tmp_path / "robot.toml"
    r = _run(*head["command"].split(), "--json", "--write", written)
    assert r.exit_code == 0, r.output
    best = json.loads(r.output[r.output.index("{"):])["best"]
    assert best["index"] == int(head["index"])  # discrete: the design found
    printed(best["score"], head["score"], "the score")
    assert "; ".join(f"{c['rise'] * 1e3:.0f}/{c['run'] * 1e3:.0f} mm {c['outcome']}"
                     for c in best["climbs"]) == head["climbs"]
    for item in head["point"].split(", "):
        name, text = item.split("=")
        printed(best["point"][name], text, f"design point {name}")
    across_machines(load_robot(written), load_robot(DATA / "robot_building.toml"),
                    "the written robot against robot_building.toml", rel=GEOMETRY_REL)
