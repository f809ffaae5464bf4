"""The scenario suite (issue 16): scenario and suite files, the generator and its fixed split,
the perturbation seeds (start offset, SYNC jitter), per-wheel PIDs, the tuning's budget and
the held-out report's figures; ``compare stairs --scenario`` on a hand-written file."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from repro import across_machines
from stickslip_cli.main import cli
from stickslip_fw.core.params import PIDParams, TractionParams
from stickslip_sim.stairs import generalize as gz
from stickslip_sim.stairs.geometry import GeometryError
from stickslip_sim.stairs.scenario import StairsScenario, run_stairs, setups_for
from stickslip_sim.stairs.suite import (
    SUITE_FILE,
    Scenario,
    generate,
    load_scenario,
    load_suite,
    suite_toml,
)


def _write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def test_a_hand_written_scenario_file_loads_with_its_defaults(tmp_path: Path) -> None:
    p = _write(tmp_path, "mine.toml", '[scenario]\nstairs = "building"\nrise = 0.12\n'
               "mu_s = 0.9\nmu_k = 0.7\npayload = 4.0\nseeds = 2\n")
    sc = load_scenario(p)
    assert sc.name == "mine" and sc.seeds == 2 and sc.friction() == (0.9, 0.7)
    scn = sc.stairs_scenario(0)
    assert scn.stairs.rise == 0.12 and scn.stairs.run == 0.28  # the building stairs' run
    base = Scenario("b", "building").stairs_scenario(0)
    assert scn.geometry.chassis_mass == pytest.approx(base.geometry.chassis_mass + 2.0)


def test_a_stairs_file_is_read_relative_to_the_scenario(tmp_path: Path) -> None:
    _write(tmp_path, "s.toml", "[stairs]\nfirst_riser = 0.8\nrise = 0.04\nrun = 0.3\n"
           "steps = 2\nlanding = 1.0\napproach = 1.0\n")
    sc = load_scenario(_write(tmp_path, "x.toml", '[scenario]\nstairs = "s.toml"\n'))
    assert sc.stairs_scenario(0).stairs.rise == 0.04


@pytest.mark.parametrize("body, msg", [
    ('[scenario]\nstairs = "reference"\nrize = 0.1\n', "rize: unknown key"),
    ('[scenario]\nrise = 0.1\n', "stairs: missing"),
    ('[scenario]\nstairs = "reference"\nmu_s = 0.5\nmu_k = 0.6\n', "mu_k: must be <"),
    ('[scenario]\nstairs = "reference"\njitter = 0.5\n', "jitter: must be in"),
    ('[scenario]\nstairs = "nowhere"\n', "neither a shipped stairs"),
    ('[other]\n', "needs a [scenario] table"),
    ('[scenario\n', "not valid TOML"),
])
def test_bad_scenario_files_are_one_line(tmp_path: Path, body: str, msg: str) -> None:
    p = _write(tmp_path, "bad.toml", body)
    with pytest.raises(GeometryError, match=msg.replace("[", r"\[")):
        load_scenario(p)
    r = CliRunner().invoke(cli, ["compare", "stairs", "--scenario", str(p), "--json"])
    assert r.exit_code != 0
    assert msg in r.output.strip().splitlines()[-1]


def test_the_shipped_suite_is_the_generators_and_its_split_is_fixed() -> None:
    text = SUITE_FILE.read_text()
    assert "generator_seed = 2026" in text
    train, held = load_suite(split="training"), load_suite(split="held-out")
    assert {s.name for s in train}.isdisjoint({s.name for s in held})
    assert {"reference", "building"} <= {s.name for s in train}
    assert len(held) >= 12 and all(s.seeds >= 5 for s in train + held)
    # the file is the list: regenerating from its seed gives the same scenarios
    again = generate(2026, len(train), len(held), 5)
    across_machines([s.as_dict() for s in again], [s.as_dict() for s in train + held],
                    "the suite generated again against suite.toml")
    # the suite spans the issue's ranges
    rises = [s.rise for s in train + held if s.rise is not None]
    assert min(rises) <= 0.05 and max(rises) >= 0.15
    assert {(s.mu_s, s.mu_k) for s in held if s.mu_s} >= {(1.0, 0.8)}


def test_the_building_stratum_is_where_the_scan_tops_the_building_robot() -> None:
    """The building stratum stands on the re-design's family scan (docs/bench/reach-redesign-
    family-*.json, `design reach --scan family`): at each of its friction pairs velocity control
    tops most of the scanned (rise, run) points inside its ranges, and every building scenario
    of the shipped suite lies inside those ranges at those pairs."""
    from stickslip_sim.stairs.suite import STRATA

    st = next(s for s in STRATA if s.stairs == "building")
    bench = Path(__file__).resolve().parents[1] / "docs" / "bench"
    for mu_s, mu_k in st.friction:
        scan = json.loads((bench / f"reach-redesign-family-{mu_s:.1f}.json").read_text())
        assert (scan["scenario"]["mu_s"], scan["scenario"]["mu_k"]) == (mu_s, mu_k)
        for c in ("velocity", "traction"):
            inside = [x for x in scan["controllers"][c]["climbs"]
                      if st.rise[0] - 1e-9 <= x["rise"] <= st.rise[1] + 1e-9
                      and st.run[0] - 1e-9 <= x["run"] <= st.run[1] + 1e-9]
            tops = sum(x["outcome"] == "top" for x in inside)
            assert len(inside) >= 4 and tops >= 0.75 * len(inside), (c, mu_s, tops, len(inside))
    drawn = [s for s in load_suite() if s.stairs == "building" and s.rise is not None]
    assert len(drawn) == 11  # 3 training + 8 held-out
    for s in drawn:
        assert s.rise is not None and s.run is not None and s.steps is not None
        assert st.rise[0] <= s.rise <= st.rise[1] and st.run[0] <= s.run <= st.run[1], s.name
        assert st.steps[0] <= s.steps <= st.steps[1] and (s.mu_s, s.mu_k) in st.friction, s.name


def test_suite_toml_round_trips(tmp_path: Path) -> None:
    sc = generate(7, 3, 2, 5)
    p = _write(tmp_path, "suite.toml", suite_toml(sc, "t", generator_seed=7))
    assert [s.as_dict() for s in load_suite(p)] == [s.as_dict() for s in sc]
    assert [s.name for s in load_suite(p, "held-out")] == [s.name for s in sc[-2:]]


def test_seeds_draw_different_offsets_and_jitter_and_repeat() -> None:
    sc = Scenario("x", "reference", offset=0.02, jitter=0.002)
    a, b, a2 = sc.stairs_scenario(0), sc.stairs_scenario(1), sc.stairs_scenario(0)
    assert a == a2 and a.stairs.first_riser != b.stairs.first_riser and a.seed != b.seed
    assert abs(a.stairs.first_riser - 0.80) <= 0.02
    offs = a.sample_offsets()
    assert offs is not None
    seq = [offs(k) for k in range(2000)]
    # on the plant's step grid, up to the jitter
    grid = {k * a.plant_dt for k in range(round(0.002 / a.plant_dt) + 1)}
    assert seq[0] == 0.0 and set(seq) == grid
    again = a.sample_offsets()
    assert again is not None and [again(k) for k in range(2000)] == seq
    assert StairsScenario().sample_offsets() is None


def test_jitter_moves_the_sample_times_and_the_climb() -> None:
    base = StairsScenario(max_time=1.5)
    plain = run_stairs("velocity", base)
    jit = run_stairs("velocity", StairsScenario(max_time=1.5, jitter=0.003, seed=4))
    assert len(plain.rows) == len(jit.rows)
    # the controller's clock stays on the grid; the plant truth is sampled late
    assert [r[0] for r in plain.rows] == [r[0] for r in jit.rows]
    diff = sum(1 for p, j in zip(plain.rows, jit.rows, strict=True) if p[6] != j[6])
    assert diff > len(plain.rows) // 2


def test_per_wheel_pids_reach_their_wheels() -> None:
    pids = [PIDParams(kp=k) for k in (1.0, 2.0, 3.0)]
    s = setups_for("velocity", (1, 2, 3, 4, 5, 6), TractionParams(), PIDParams(),
                   wheel_pids=pids)
    assert [w.pid.kp for w in s] == [1.0, 2.0, 3.0, 1.0, 2.0, 3.0]
    t = setups_for("traction", (1, 2, 3), TractionParams(), PIDParams(), wheel_pids=pids)
    assert [w.kind for w in t] == ["velocity", "traction", "traction"]
    assert t[0].pid.kp == 1.0


def _fake_result(top: bool, slip: float, work: float) -> dict[str, Any]:
    w = {k: 0.0 for k in ("slip_distance", "slip_sliding", "contact_work", "motor_energy")}
    return {"outcome": "top" if top else "stuck", "top": top, "time": 30.0,
            "totals": {"slip_distance": slip, "slip_sliding": slip, "contact_work": work,
                       "motor_energy": 1.0},
            "wheels": {n: dict(w) for n in ("1", "2", "3")}}


def test_tune_spends_the_budget_and_finds_the_families_minimum(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """CMA-ES over the PID family on a synthetic cost (no climbs): the budget in climbs is
    kept and the best found is near the cost's minimum."""
    spent: list[int] = []

    def fake_many(specs: list[Any], executor: Any, progress: Any = None) -> list[Any]:
        spent.append(len(specs))
        out = []
        for s in specs:
            g = [math.log(p.kp / 2.0) ** 2 + math.log(p.ki / 5.0) ** 2 for p in s.wheel_pids]
            out.append(_fake_result(True, 0.1 * (1 + sum(g)), 1.0 * (1 + sum(g))))
        return out

    monkeypatch.setattr(gz, "run_many", fake_many)
    scs = [Scenario("a", "reference"), Scenario("b", "reference", rise=0.04)]
    refs = [_fake_result(True, 0.1, 1.0)] * 2
    res = gz.tune(gz.PID_FAMILY, scs, refs, 400, 3, executor=None)  # type: ignore[arg-type]
    assert sum(spent) == res.climbs <= 400 and res.climbs >= 400 - 2 * 10
    assert len(res.history) == res.climbs // 2
    assert res.cost == min(e["cost"] for e in res.history)
    assert res.cost < min(e["cost"] for e in res.history[:10])  # it improved
    for i in (1, 2, 3):
        assert abs(math.log(res.values[f"kp{i}"] / 2.0)) < 0.7
    # the same seed gives the same search
    res2 = gz.tune(gz.PID_FAMILY, scs, refs, 400, 3, executor=None)  # type: ignore[arg-type]
    assert res2.values == res.values


def test_the_report_pairs_seeds_and_counts_what_the_issue_asks() -> None:
    scs = [Scenario("a", "reference", seeds=3), Scenario("b", "reference", seeds=3),
           Scenario("c", "reference", seeds=3)]
    base = {"a": [_fake_result(True, 1.0, 10.0)] * 3,
            "b": [_fake_result(True, 1.0, 10.0)] * 3,
            "c": [_fake_result(False, 1.0, 10.0)] * 3}
    trac = {"a": [_fake_result(True, 0.5, 8.0), _fake_result(True, 0.6, 9.0),
                  _fake_result(True, 0.4, 7.0)],
            "b": [_fake_result(True, 0.5, 12.0), _fake_result(False, 0.5, 5.0),
                  _fake_result(True, 0.5, 11.0)],
            "c": [_fake_result(True, 0.1, 1.0)] * 3}
    rep = gz.report(scs, {"t": trac, "p": base}, "t", "p")
    assert rep["scenarios"] == 3 and rep["seeds"] == 3 and rep["judged_scenarios"] == 2
    a, b, _c = rep["per_scenario"]
    assert a["won_both"] and a["won_seeds_fraction"] == 1.0
    assert a["slip_reduction_pct"] == pytest.approx(50.0)
    assert a["work_reduction_pct"] == pytest.approx(20.0)
    assert not b["won_both"] and b["stuck_where_baseline_climbs"] == 1
    assert b["work_reduction_pct"] == pytest.approx(-15.0)  # median of 12, 11 vs 10
    assert rep["won_both_fraction"] == 0.5 and rep["stuck_where_baseline_climbs"] == 1
    assert rep["only_traction_climbs"] == ["c"] and rep["pairs"] == 5
    from scipy.stats import wilcoxon

    logs = [math.log(x / 1.0) for x in (0.5, 0.6, 0.4, 0.5, 0.5)]
    assert rep["p_value_slip"] == pytest.approx(wilcoxon(logs, alternative="less").pvalue)
    assert [x["name"] for x in rep["losses"]] == ["b"]
    # spreads: per scenario over the seeds, and over the scenarios and the pairs
    assert a["seeds_reduction_range_pct"]["slip"] == pytest.approx([40.0, 60.0])
    assert a["traction"]["totals_range"]["contact_work"] == [7.0, 9.0]
    assert rep["slip_reduction_iqr_pct"] == pytest.approx([50.0, 50.0])
    assert rep["pair_slip_reduction_iqr_pct"] == pytest.approx([50.0, 50.0])
    assert "(+40 .. +60)" in gz.suite_markdown({**rep, "suite": "t"})


TUNED = """[contender.velocity_pid]
family = "velocity_pid"
layout = "velocity"
values = {kp1 = 0.74, ki1 = 3.0, kp2 = 0.74, ki2 = 3.0, kp3 = 0.74, ki3 = 3.0}

[contender.traction]
family = "traction_governed"
layout = "traction-all"
values = {gov_kp = 1.0, gov_ki = 3.0, k_slow = 1.0, release = 0.7}
"""


def test_compare_stairs_runs_a_hand_written_scenario(tmp_path: Path) -> None:
    sc = _write(tmp_path, "short.toml", '[scenario]\nstairs = "reference"\nseeds = 2\n'
                "jitter = 0.001\noffset = 0.01\nmax_time = 4.0\n")
    tuned = _write(tmp_path, "tuned.toml", TUNED)
    r = CliRunner().invoke(cli, ["compare", "stairs", "--scenario", str(sc), "--tuned",
                                 str(tuned), "--executor", "serial", "--json",
                                 "--out", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output[r.output.index("{"):])
    for k in ("scenarios", "seeds", "won_both_fraction", "median_slip_reduction_pct",
              "median_work_reduction_pct", "stuck_where_baseline_climbs", "p_value_slip",
              "p_value_work"):
        assert k in d
    assert d["scenarios"] == 1 and d["seeds"] == 2
    row = d["per_scenario"][0]
    assert row["baseline"]["outcomes"] == ["timeout", "timeout"]  # 4 s: not at the top
    assert {p.name for p in (tmp_path / "rep").iterdir()} == {"report.json", "report.md",
                                                             "heatmap.png"}


@pytest.mark.parametrize("args, msg", [
    (["--suite", "held-out", "--scenario", "x.toml"], "exclude each other"),
    (["--suite", "held-out", "--sweep"], "--sweep is not for --suite"),
    (["--suite", "held-out", "--stairs", "building"], "--stairs is not for --suite"),
    (["--seeds", "3"], "--seeds is for --suite/--scenario"),
])
def test_suite_option_clashes_are_usage_errors(tmp_path: Path, args: list[str],
                                               msg: str) -> None:
    x = _write(tmp_path, "x.toml", '[scenario]\nstairs = "reference"\n')
    r = CliRunner().invoke(cli, ["compare", "stairs",
                                 *[str(x) if a == "x.toml" else a for a in args]])
    assert r.exit_code == 2 and msg in r.output


def test_a_suite_run_is_the_same_serially_on_the_process_pool_and_on_dask(
        tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    from stickslip_sim.stairs.compare import make_executor

    tuned = gz.load_tuned(_write(tmp_path, "tuned.toml", TUNED))
    scs = [Scenario("a", "reference", jitter=0.002, offset=0.01, seeds=2, max_time=2.0),
           Scenario("b", "reference", rise=0.04, mu_s=0.9, mu_k=0.7, seeds=2, max_time=2.0)]

    def run(spec: str) -> dict[str, Any]:
        with make_executor(spec, 2 if spec == "process" else None) as ex:
            return gz.run_suite(scs, tuned["velocity_pid"], tuned["traction"], ex)

    serial = run("serial")
    assert serial == run("process")
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert serial == run(f"dask://{cluster.scheduler_address.removeprefix('tcp://')}")
    # the seeds differ: two climbs of a scenario are not the same climb
    with make_executor("serial") as ex:
        runs = gz.judge([tuned["velocity_pid"]], scs[:1], ex)["velocity_pid"]["a"]
    assert len(runs) == 2 and runs[0]["totals"] != runs[1]["totals"]


def test_suite_tune_tunes_on_the_training_set_only_and_writes_a_loadable_file(
        tmp_path: Path) -> None:
    sc = [Scenario("tr", "reference", "training", max_time=2.0, seeds=1),
          Scenario("ho", "reference", "held-out", rise=0.04, max_time=2.0, seeds=1)]
    suite = _write(tmp_path, "suite.toml", suite_toml(sc))
    out, hist = tmp_path / "tuned.toml", tmp_path / "hist.jsonl"
    r = CliRunner().invoke(cli, ["design", "suite-tune", "--suite-file", str(suite),
                                 "--budget", "2", "--executor", "serial", "--write", str(out),
                                 "--out", str(hist), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output[r.output.index("{"):])
    assert d["training"] == ["tr"] and [x["climbs"] for x in d["results"]] == [2, 2]
    assert "ho" not in out.read_text()
    got = gz.load_tuned(out)
    assert set(got) == {"velocity_pid", "traction_selfcal"}
    assert got["traction_selfcal"].layout == "traction"
    # the traction layout's front wheel runs the tuned PID's front gains
    assert got["traction_selfcal"].wheel_pids[0].kp == got["velocity_pid"].wheel_pids[0].kp
    assert len(hist.read_text().splitlines()) == 4  # two evaluations per family


def test_the_shipped_tuned_file_was_tuned_on_the_training_set_with_equal_budgets() -> None:
    from stickslip_sim.stairs.geometry import DATA

    text = (DATA / "tuned.toml").read_text()
    got = gz.load_tuned(DATA / "tuned.toml")
    assert set(got) == {"velocity_pid", "traction_selfcal"}
    names = text.split("suite (", 1)[1].split(")", 1)[0].split(", ")
    # tuned.toml is the tuning on the training set before the building stratum was re-drawn
    # (issue 22): its three building points are the old ones; re-tuning on today's is issue 23
    redrawn = {"t04-b173": "t04-b156", "t05-b135": "t05-b138", "t06-b115": "t06-b128"}
    assert [redrawn.get(n, n) for n in names] == [s.name for s in load_suite(split="training")]
    assert not {s.name for s in load_suite(split="held-out")} & set(names)
    import tomllib

    climbs = {n: t["climbs"] for n, t in tomllib.loads(text)["contender"].items()}
    assert len(set(climbs.values())) == 1  # the same number of climbs each
    assert got["traction_selfcal"].wheel_pids[0] == got["velocity_pid"].wheel_pids[0]


def test_the_upper_bound_is_summarised_where_both_climb() -> None:
    def row(name: str, slip: float | None, work: float | None, up: float,
            tr: float) -> dict[str, Any]:
        return {"name": name, "traction": {"top_fraction": tr},
                "vs_pid_upper": {"top_fraction": up, "slip_reduction_pct": slip,
                                 "work_reduction_pct": work}}

    u = gz.upper_summary([row("a", 10.0, 5.0, 1.0, 1.0), row("b", -20.0, 3.0, 1.0, 1.0),
                          row("c", None, None, 1.0, 0.0), row("d", 30.0, -1.0, 0.2, 1.0)])
    assert u["scenarios"] == 3 and u["won_both"] == 1
    assert u["median_slip_reduction_pct"] == 10.0 and u["median_work_reduction_pct"] == 3.0
    assert u["upper_climbs_where_traction_does_not"] == ["c"]


@pytest.mark.parametrize("body, msg", [
    ("[contender.x\n", "not valid TOML"),
    ("[other]\n", "needs [contender.NAME] tables"),
    ('[contender.p]\nfamily = "nope"\nvalues = {}\n', "family: must be one of"),
    ('[contender.p]\nfamily = "velocity_pid"\nvalues = {kp1 = 1.0}\n', "values: must set"),
    ('[contender.t]\nfamily = "traction_selfcal"\nvalues = {alpha_margin = 1.0, '
     'release = 0.85, slow_band = 0.95, gov_gain = 1.0}\nfront = [1.0]\n',
     "front: must be a list of 2 numbers"),
])
def test_bad_tuned_files_are_one_line(tmp_path: Path, body: str, msg: str) -> None:
    p = _write(tmp_path, "tuned.toml", body)
    with pytest.raises(ValueError, match=msg.replace("[", r"\[")):
        gz.load_tuned(p)
    sc = _write(tmp_path, "s.toml", '[scenario]\nstairs = "reference"\nseeds = 1\n')
    r = CliRunner().invoke(cli, ["compare", "stairs", "--scenario", str(sc), "--tuned", str(p)])
    assert r.exit_code == 1 and msg in r.output.strip().splitlines()[-1]


def test_an_unknown_traction_contender_is_a_usage_error(tmp_path: Path) -> None:
    sc = _write(tmp_path, "s.toml", '[scenario]\nstairs = "reference"\nseeds = 1\n')
    tuned = _write(tmp_path, "tuned.toml", TUNED)
    r = CliRunner().invoke(cli, ["compare", "stairs", "--scenario", str(sc), "--tuned",
                                 str(tuned), "--traction", "nope"])
    assert r.exit_code == 2 and "must be one of traction" in r.output


@pytest.mark.parametrize("body, msg", [
    ('[suite]\nname = "x"\n', "needs [[scenario]] tables"),
    ('[[scenario]]\nname = "a"\nstairs = "reference"\n', "split: missing"),
    ('[[scenario]]\nname = "a"\nstairs = "reference"\nsplit = "training"\n'
     '[[scenario]]\nname = "a"\nstairs = "reference"\nsplit = "held-out"\n', "used twice"),
    ('[[scenario]]\nname = "a"\nstairs = "reference"\nsplit = "test"\n', "split: must be one"),
])
def test_bad_suite_files_are_one_line(tmp_path: Path, body: str, msg: str) -> None:
    p = _write(tmp_path, "suite.toml", body)
    with pytest.raises(GeometryError, match=msg.replace("[", r"\[")):
        load_suite(p)
    r = CliRunner().invoke(cli, ["compare", "stairs", "--suite", "held-out", "--suite-file",
                                 str(p)])
    assert r.exit_code == 1 and msg in r.output.strip().splitlines()[-1]
