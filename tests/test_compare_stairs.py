"""Table 3 on the stairs, the baseline search, the sweep and its executors, Figs. 13/15.

Every climb here is tiny: a finish line 5 cm ahead of the rear axle (``ShortScenario``, or the
class property patched for the CLI) or a ``--max-time`` of a fraction of a second, so each
run is well under a second of wall time. The serial, process-pool and Dask (local in-process
cluster) executors must give identical results.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.config import default_config
from stickslip_fw.core.params import PIDParams
from stickslip_sim.stairs import compare as cmp
from stickslip_sim.stairs import sweep as sw
from stickslip_sim.stairs.scenario import StairsScenario

FINISH = 0.05  # [m] rear-axle x of the tiny finish line (~1 s of climb at 60 mm/s)


@dataclass(frozen=True)
class ShortScenario(StairsScenario):
    """The reference scenario with the finish line moved to ``finish`` [m]."""

    finish: float = FINISH

    @property
    def finish_x(self) -> float:
        return self.finish


@pytest.fixture
def short_finish(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every StairsScenario (also those the CLI builds) ends FINISH m from the start."""
    monkeypatch.setattr(StairsScenario, "finish_x", property(lambda self: FINISH))


def _run(*args: object) -> Any:
    return CliRunner().invoke(cli, [str(a) for a in args])


def _specs() -> list[cmp.ClimbSpec]:
    cfg = default_config()
    s = ShortScenario()
    return [cmp.ClimbSpec("velocity", s, cfg.traction, cmp.load_baseline(), "v"),
            cmp.ClimbSpec("traction", replace(s, friction=replace(s.friction, mu_s=0.9)),
                          cfg.traction, cfg.velocity, "t")]


# ------------------------------------------------------------------------------ library


def test_run_climb_is_a_plain_dict() -> None:
    r = cmp.run_climb(_specs()[0])
    assert r["outcome"] == "top" and r["top"] and 0.3 < r["time"] < 3.0
    assert set(r["wheels"]) == {"1", "2", "3"}
    assert set(r["totals"]) == set(cmp.METRICS)
    json.dumps(r)  # JSON-able
    for k in cmp.METRICS:
        assert r["totals"][k] == pytest.approx(sum(w[k] for w in r["wheels"].values()))


def test_executors_give_identical_results() -> None:
    specs = _specs()
    with cmp.make_executor("serial") as ex:
        serial = cmp.run_many(specs, ex)
    with cmp.make_executor("process", 2) as ex:
        pool = cmp.run_many(specs, ex)
    assert serial == pool
    assert [r["label"] for r in serial] == ["v", "t"]


def test_dask_executor_local_cluster_identical() -> None:
    distributed = pytest.importorskip("distributed")
    # in-process workers, but a TCP scheduler: the CLI's dask://HOST:PORT is what is tested
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address.removeprefix("tcp://")
        with cmp.make_executor(f"dask://{address}") as ex:
            got = cmp.run_many(_specs(), ex)
    with cmp.make_executor("serial") as ex:
        assert got == cmp.run_many(_specs(), ex)


@pytest.mark.parametrize("spec, msg", [("threads", "must be 'process'"),
                                       ("dask://", "expected dask://HOST:PORT"),
                                       ("dask://localhost", "expected dask://HOST:PORT")])
def test_make_executor_refuses(spec: str, msg: str) -> None:
    with pytest.raises(ValueError, match=msg), cmp.make_executor(spec):
        pass


def test_make_executor_refuses_zero_workers() -> None:
    with pytest.raises(ValueError, match="workers"), cmp.make_executor("process", 0):
        pass


def test_reduction() -> None:
    assert cmp.reduction(0.6, 1.0) == pytest.approx(40.0)
    assert cmp.reduction(1.5, 1.0) == pytest.approx(-50.0)
    assert cmp.reduction(1.0, 0.0) is None


def test_compare_stairs_layout_and_reductions() -> None:
    cfg = default_config()
    scn = ShortScenario()
    with cmp.make_executor("serial") as ex:
        res = cmp.compare_stairs(scn, cfg.traction, cfg.velocity, cmp.load_baseline(), ex)
    runs = res["runs"]
    assert set(runs) == {"velocity_default", "velocity_tuned", "traction", "traction_literal"}
    assert all(r["top"] for r in runs.values())
    assert res["params"]["velocity_default"]["kp"] == 3.0
    assert res["params"]["velocity_default"]["ki"] == 30.0
    better = res["better_baseline"]
    assert runs[better]["totals"]["slip_distance"] == min(
        runs[k]["totals"]["slip_distance"] for k in ("velocity_default", "velocity_tuned"))
    for key in ("vs_default", "vs_tuned"):
        base = runs["velocity_" + key[3:]]
        want = 100 * (1 - runs["traction"]["totals"]["contact_work"]
                      / base["totals"]["contact_work"])
        assert res["reductions"][key]["totals"]["contact_work"] == pytest.approx(want)
        assert res["reductions"][key]["both_top"]
    assert res["reductions"]["vs_better"] == res["reductions"][
        "vs_" + better.removeprefix("velocity_")]


def test_baseline_file_loads_and_differs_from_default() -> None:
    p = cmp.load_baseline()
    assert isinstance(p, PIDParams)
    assert (p.kp, p.ki) != (3.0, 30.0)
    assert p.v_ref == PIDParams().v_ref


def test_load_baseline_errors(tmp_path: Path) -> None:
    f = tmp_path / "b.toml"
    f.write_text("[traction]\nk_i = 1.0\n")
    with pytest.raises(ValueError, match="no \\[velocity\\]"):
        cmp.load_baseline(f)
    f.write_text("[velocity]\nkp = -1.0\n")
    with pytest.raises(ValueError, match="kp"):
        cmp.load_baseline(f)


def test_search_baseline_and_write(tmp_path: Path) -> None:
    scn = ShortScenario()
    with cmp.make_executor("serial") as ex:
        s = cmp.search_baseline(scn, ex, kp=(0.3, 3.0), ki=(3.0,), refine=1)
    tried = {(e["kp"], e["ki"]) for e in s.tried}
    assert {(0.3, 3.0), (3.0, 3.0)} <= tried and len(tried) > 2  # coarse + refinement
    costs = [e["cost"] for e in s.tried if e["cost"] is not None]
    assert s.cost == pytest.approx(min(costs))
    best = min((e for e in s.tried if e["cost"] is not None), key=lambda e: e["cost"])
    assert (s.best.kp, s.best.ki) == (best["kp"], best["ki"])
    assert s.cost == pytest.approx(best["slip"] + cmp.SLIP_WORK_WEIGHT * best["work"])
    out = tmp_path / "baseline.toml"
    cmp.write_baseline(out, s)
    assert cmp.load_baseline(out) == s.best
    assert out.read_text().startswith("# ")


def test_search_baseline_no_top_is_an_error() -> None:
    scn = replace(StairsScenario(), max_time=0.2)
    with cmp.make_executor("serial") as ex, pytest.raises(ValueError, match="reached the top"):
        cmp.search_baseline(scn, ex, kp=(1.0,), ki=(3.0,), refine=1)


# ------------------------------------------------------------------------------ sweep


def test_grid_points() -> None:
    small = sw.grid_points("small")
    assert 8 <= len(small) <= 16
    assert len(set(small)) == len(small)
    assert sw.REFERENCE in small
    assert all(p.mu_k < p.mu_s for p in small)
    assert len(sw.grid_points("full")) > len(small)
    pts = sw.grid_points([{"mu_s": (0.5, 0.7), "mu_k": (0.5, 0.6)}])
    assert pts == [replace(sw.REFERENCE, mu_s=0.7, mu_k=0.5),
                   replace(sw.REFERENCE, mu_s=0.7, mu_k=0.6)]
    with pytest.raises(ValueError, match="grid"):
        sw.grid_points("huge")
    with pytest.raises(ValueError, match="unknown factor"):
        sw.grid_points([{"gravity": (1.0,)}])


def test_point_specs_apply_every_factor() -> None:
    cfg = default_config()
    p = sw.SweepPoint(mu_s=0.9, mu_k=0.6, rise=0.04, v_ref=0.08, J=0.03, payload=2.0)
    base = StairsScenario()
    v, t = sw.point_specs(p, base, cfg.traction, cfg.velocity, cmp.load_baseline())
    for s in (v, t):
        assert (s.scenario.friction.mu_s, s.scenario.friction.mu_k) == (0.9, 0.6)
        assert s.scenario.stairs.rise == 0.04
        assert s.scenario.geometry.J == 0.03
        assert s.scenario.geometry.chassis_mass == pytest.approx(base.geometry.chassis_mass + 2)
        assert s.pid.v_ref == 0.08 and s.traction.v_ref == 0.08
    assert (v.controller, t.controller) == ("velocity", "traction")
    assert (v.pid.kp, v.pid.ki) == (cmp.load_baseline().kp, cmp.load_baseline().ki)
    assert t.pid.kp == cfg.velocity.kp


def test_point_row_wins() -> None:
    def run(top: bool, slip: float, work: float) -> dict[str, Any]:
        return {"outcome": "top" if top else "stuck", "top": top, "time": 20.0,
                "totals": {"slip_distance": slip, "slip_sliding": slip / 2,
                           "contact_work": work, "motor_energy": 10.0}}

    p = sw.REFERENCE
    assert sw.point_row(p, run(True, 0.2, 3.0), run(True, 0.1, 2.0))["wins"]
    assert not sw.point_row(p, run(True, 0.2, 3.0), run(True, 0.1, 3.5))["wins"]
    r = sw.point_row(p, run(True, 0.2, 3.0), run(False, 0.1, 2.0))
    assert not r["wins"] and not r["both_top"]
    assert r["reduction_slip_distance"] == pytest.approx(50.0)


# ------------------------------------------------------------------------------ CLI


def test_compare_stairs_cli_table_and_json() -> None:
    r = _run("compare", "stairs", "--max-time", "0.3", "--executor", "serial")
    assert r.exit_code == 0, r.output
    assert "Table 3" in r.output and "vs tuned gains" in r.output and "timeout" in r.output
    r = _run("compare", "stairs", "--max-time", "0.3", "--executor", "serial", "--json",
             "--no-literal")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert set(d["runs"]) == {"velocity_default", "velocity_tuned", "traction"}
    assert d["params"]["velocity_tuned"]["kp"] == cmp.load_baseline().kp
    assert d["reductions"]["vs_better"]["time_change"] is None  # nobody arrived


def test_compare_stairs_cli_config(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[velocity]\nkp = 0.5\nki = 2.0\n[traction]\nvariant = \"literal\"\n")
    r = _run("compare", "stairs", "--max-time", "0.2", "--executor", "serial", "--json",
             "--config", cfg)
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["params"]["front_pid"]["kp"] == 0.5
    assert d["params"]["traction"]["variant"] == "literal"


def test_compare_stairs_cli_plot(tmp_path: Path, short_finish: None) -> None:
    r = _run("compare", "stairs", "--executor", "serial", "--no-literal", "--plot", tmp_path / "f")
    assert r.exit_code == 0, r.output
    names = {p.name for p in (tmp_path / "f").iterdir()}
    assert {"fig13.png", "fig15.png", "trace_velocity.csv", "trace_traction.csv"} <= names
    assert (tmp_path / "f" / "fig13.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_compare_stairs_sweep_cli(tmp_path: Path, short_finish: None,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sw.GRIDS, "small", ({"mu_s": (0.7, 0.9), "mu_k": (0.4, 0.5)},))
    out = tmp_path / "sweep"
    r = _run("compare", "stairs", "--sweep", "--executor", "serial", "--out", out)
    assert r.exit_code == 0, r.output
    assert "wins at" in r.output
    with open(out / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    assert {"mu_s", "mu_k", "velocity_outcome", "traction_outcome", "reduction_slip_distance",
            "wins"} <= set(rows[0])
    d = json.loads((out / "sweep.json").read_text())
    assert d["summary"]["points"] == 4 and len(d["rows"]) == 4
    assert d["meta"]["reference"] == dataclasses.asdict(sw.REFERENCE)
    assert all(r["velocity_outcome"] == "top" for r in d["rows"])
    for name in ("heatmap_slip_distance_mu_s_mu_k.png", "heatmap_contact_work_mu_s_mu_k.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    # the JSON on stdout carries the same rows
    r = _run("compare", "stairs", "--sweep", "--executor", "process", "--workers", "2", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["rows"] == d["rows"]


@pytest.mark.parametrize("args, msg", [
    (["--executor", "threads"], "--executor"),
    (["--executor", "dask://nohost"], "--executor"),
    (["--out", "x"], "--out is for --sweep"),
    (["--sweep", "--plot", "x"], "--plot is not for --sweep"),
    (["--sweep", "--mu-s", "0.8"], "factors of the sweep"),
    (["--grid", "huge"], "--grid"),
    (["--mu-s", "-1"], "mu_s"),
    (["--workers", "0"], "--workers"),
])
def test_compare_stairs_cli_errors(args: list[str], msg: str) -> None:
    r = _run("compare", "stairs", "--max-time", "0.1", *args)
    assert r.exit_code != 0
    assert msg in r.output
    assert len([ln for ln in r.output.splitlines() if ln.startswith("Error")]) == 1


def test_compare_stairs_cli_unreachable_dask(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(cmp, "DASK_CONNECT_TIMEOUT", 1.0)
    r = _run("compare", "stairs", "--max-time", "0.1", "--executor", "dask://127.0.0.1:9")
    assert r.exit_code == 1
    assert r.output.startswith("Error: executor dask://127.0.0.1:9")


def test_design_baseline_cli(tmp_path: Path, short_finish: None) -> None:
    out = tmp_path / "b.toml"
    r = _run("design", "baseline", "--kp", "0.3,3", "--ki", "3", "--refine", "0",
             "--executor", "serial", "--write", out, "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert len(d["tried"]) == 2 and d["written"] == str(out)
    assert cmp.load_baseline(out).kp == d["best"]["kp"]


@pytest.mark.parametrize("args, msg", [
    (["--kp", "a,b"], "--kp"), (["--ki", "-1"], "--ki"),
    (["--write", "/nonexistent/dir/b.toml"], "does not exist"),
    (["--max-time", "0.2", "--kp", "1", "--ki", "3", "--refine", "0", "--executor", "serial"],
     "reached the top"),
])
def test_design_baseline_cli_errors(args: list[str], msg: str) -> None:
    r = _run("design", "baseline", *args)
    assert r.exit_code != 0 and msg in r.output
    assert len([ln for ln in r.output.splitlines() if ln.startswith("Error")]) == 1


def test_bench_sim_sweep(short_finish: None) -> None:
    r = _run("bench", "sim", "--runs", "1", "--sweep", "2")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert {"x_real_time_median", "wall_s", "sim_time_s", "runs"} <= set(d)  # kept keys
    # both lockstep paths, per core, and their equality
    assert d["identical"] is True
    assert d["frames_x_realtime"] > 0 and d["core_x_realtime"] > 0
    assert set(d["paths"]) == {"frames", "core"}
    assert d["paths"]["frames"]["x_real_time_cpu_median"] == d["frames_x_realtime"]
    assert d["paths"]["core"]["sim_time_s"] == d["sim_time_s"]
    assert d["target_core_x_realtime"] == 80.0 and isinstance(d["core_meets_target"], bool)
    s = d["sweep"]
    assert s["climbs"] == 2 and s["one_process"]["workers"] == 1 and s["path"] == "core"
    assert s["pool"]["climbs_per_minute"] > 0 and s["speedup"] > 0
    assert s["one_process"]["outcomes"] == ["top"]


def test_bench_sim_at_another_plant_step(short_finish: None) -> None:
    """--dt times the climb at that plant step (both paths, still the same climb)."""
    from stickslip_sim.stairs.contact import PLANT_DT

    r = _run("bench", "sim", "--runs", "1", "--dt", "0.25")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["plant_dt_s"] == 2.5e-4 != PLANT_DT and d["identical"] is True
    assert json.loads(_run("bench", "sim", "--runs", "1").output)["plant_dt_s"] == PLANT_DT
    bad = _run("bench", "sim", "--dt", "0")
    assert bad.exit_code != 0 and "--dt" in bad.output


# ------------------------------------------------------------------------------ figures


def _trace(tmp_path: Path, controller: str) -> Path:
    out = tmp_path / f"{controller}.csv"
    r = _run("sim", "stairs", "--controller", controller, "--max-time", "0.5", "--out", out)
    assert r.exit_code == 0, r.output
    return out


def test_plot_stairs_from_traces(tmp_path: Path) -> None:
    v, t = _trace(tmp_path, "velocity"), _trace(tmp_path, "traction")
    r = _run("plot-stairs", v, t, "--label", "velocity", "--label", "traction",
             "--fig13", tmp_path / "f13.png", "--fig15", tmp_path / "f15.svg")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "f13.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (tmp_path / "f15.svg").read_bytes()[:2000]


def test_plot_fig13_fig15_with_other_runs(tmp_path: Path) -> None:
    """`stickslip plot A --with B --fig13 --fig15`: the same figures as plot-stairs."""
    v, t = _trace(tmp_path, "velocity"), _trace(tmp_path, "traction")
    r = _run("plot", v, "--with", t, "--fig13", tmp_path / "f13.pdf", "--fig15",
             tmp_path / "f15.png")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "f13.pdf").read_bytes()[:4] == b"%PDF"
    assert (tmp_path / "f15.png").read_bytes()[:4] == b"\x89PNG"
    # --with alone is refused in one line, nothing written
    r = _run("plot", v, "--with", t, "--out", tmp_path / "x.png")
    assert r.exit_code == 2 and "only with --fig13 or --fig15" in r.output
    assert not (tmp_path / "x.png").exists()
    # Fig. 13 needs plant truth: a bus log is refused in one line
    log = tmp_path / "run.asc"
    _bus_log(log)
    r = _run("plot", log, "--fig13", tmp_path / "g13.png")
    assert r.exit_code == 1 and "Fig. 13 needs plant truth" in r.output
    assert "Traceback" not in r.output and not (tmp_path / "g13.png").exists()


def test_fig13_draws_the_plants_own_integrals(tmp_path: Path) -> None:
    """Fig. 13's slip distance and dissipated work end at the run's own figures (the plant's
    1 ms integrals, carried in the trace), and the dissipated power is never negative; the
    old estimate from the 10 ms samples (traction x slip velocity) is kept as the fallback."""
    import numpy as np
    from stickslip_sim.figures import stairs as sf

    out = tmp_path / "v.csv"
    r = _run("sim", "stairs", "--controller", "velocity", "--max-time", "3", "--out", out,
             "--json")
    assert r.exit_code == 0, r.output
    run = json.loads(r.output)
    wheels = run["wheels"]
    # per wheel: dissipation only (the penetrations' storage excluded), summing to the energy
    # balance's contact terms (to 1e-4: the per-tick figure takes the penetration at the
    # positions MuJoCo's last step started from, the balance at the state after it)
    assert sum(w["contact_work"] for w in wheels.values()) == pytest.approx(
        run["energy"]["contact_tangential"] + run["energy"]["contact_normal"], rel=1e-4)
    tr = sf.load_source(out)
    assert tr.truth and set(tr.wheels) == {1, 2, 3}
    for w in (1, 2, 3):
        d = tr.wheels[w]
        slip, p, e = sf._dissipation(d)
        assert d["contact_work"][0] == pytest.approx(0.0, abs=1e-3)  # accounts start at t = 0
        # the run's figures are taken after the last tick's plant steps, 10 ms after its row
        assert slip[-1] + d["slip_distance"][0] == pytest.approx(
            wheels[str(w)]["slip_distance"], rel=0.01)
        assert e[-1] + d["contact_work"][0] == pytest.approx(
            wheels[str(w)]["contact_work"], rel=0.01)
        # never negative beyond the storage's one-step lag (it was -5 % of the work with the
        # penetrations' storage counted, and -2.7 W peaks from the 10 ms samples)
        assert p.min() >= -1e-3 * p.max()
        assert -float(np.sum(np.minimum(p[1:], 0.0) * np.diff(d["t"]))) <= 1e-3 * e[-1]
        # the power is the work's mean rate over each 10 ms sample interval
        assert float(np.sum(p[1:] * np.diff(d["t"]))) == pytest.approx(e[-1], rel=1e-9)
    fallback = {k: v for k, v in tr.wheels[1].items() if k not in ("slip_distance",
                                                                   "contact_work")}
    _, _, e_est = sf._dissipation(fallback)
    f, v = fallback["traction"], fallback["slip_velocity"]
    assert e_est[-1] == pytest.approx(float(np.sum(f * v) * 0.01), rel=1e-6, abs=1e-12)


def _bus_log(path: Path, ticks: int = 30, truth: bool = False) -> None:
    """A bus log of ``ticks`` SYNCs with telemetry of drives 1-3; with ``truth`` the
    emulator's PLANT_TRUTH after each SYNC: drive n slips n mm and dissipates n mJ per tick
    (slip velocity 0.1 n m/s)."""
    from stickslip_fw.buslog import record
    from stickslip_fw.wire.frames import CanAdapter, Sync

    ad = CanAdapter()
    with record.Recorder(path) as rec:
        for k in range(ticks):
            t = 5.0 + 0.01 * k
            rec.on_message_received(ad.to_message(Sync(k), t))
            if truth:
                for node in (1, 2, 3):
                    rec.on_message_received(ad.truth_message(
                        node, 0.1 * node, 1e-3 * node * k, 1e-3 * node * k, t + 0.0004))
            for node, kind in ((1, 1), (2, 0), (3, 0)):
                rec.on_message_received(ad.telemetry_message(
                    node, 1.0, 0.0, 0.1 * k + node, 3 if kind == 0 else 0, kind,
                    (False,) * 5, k, t + 0.002))


def test_plot_stairs_fig15_from_bus_log(tmp_path: Path) -> None:
    from stickslip_sim.figures import stairs as sf

    log = tmp_path / "run.asc"
    _bus_log(log)
    tr = sf.load_source(log)
    assert set(tr.wheels) == {1, 2, 3} and not tr.truth
    assert tr.wheels[2]["torque"][5] == pytest.approx(0.5 + 2, abs=1e-3)
    r = _run("plot-stairs", log, "--fig15", tmp_path / "f15.pdf")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "f15.pdf").read_bytes()[:4] == b"%PDF"
    r = _run("plot-stairs", log, "--fig13", tmp_path / "f13.png")
    assert r.exit_code == 1 and "Fig. 13 needs plant truth" in r.output
    assert not (tmp_path / "f13.png").exists()


def test_fig13_from_a_bus_log_with_the_emulators_plant_truth(tmp_path: Path) -> None:
    """PLANT_TRUTH frames in a bus log: each telemetry row takes its SYNC's truth; Fig. 13
    is drawn from the log (CLI), its work and power from the frames' running integrals."""
    import numpy as np
    from stickslip_sim.figures import stairs as sf

    log = tmp_path / "hil.blf"
    _bus_log(log, ticks=40, truth=True)
    tr = sf.load_source(log)
    assert tr.truth and set(tr.wheels) == {1, 2, 3}
    for n in (1, 2, 3):
        d = tr.wheels[n]
        assert d["slip_velocity"] == pytest.approx(np.full(40, 0.1 * n), abs=1e-4)
        assert d["contact_work"] == pytest.approx(1e-3 * n * np.arange(40), abs=1e-4)
        _, p, e = sf._dissipation(d)
        assert e[-1] == pytest.approx(1e-3 * n * 39, abs=2e-4)
        assert p[1:] == pytest.approx(np.full(39, 0.1 * n), abs=0.02)  # 1 mJ per 10 ms
    r = _run("plot", log, "--fig13", tmp_path / "f13.png", "--fig15", tmp_path / "f15.png")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "f13.png").read_bytes()[:4] == b"\x89PNG"


def test_plot_stairs_errors(tmp_path: Path) -> None:
    log = tmp_path / "run.asc"
    _bus_log(log)
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    cases = [
        ([log], "nothing to draw"),
        ([log, "--fig15", tmp_path / "x.jpg2"], "unsupported figure format"),
        ([log, log, "--fig15", tmp_path / "x.png"], "same label"),
        ([log, "--label", "a", "--label", "b", "--fig15", tmp_path / "x.png"], "--label given"),
        ([log, "--fig15", tmp_path / "no" / "x.png"], "does not exist"),
        ([bad, "--fig15", tmp_path / "x.png"], "bad.csv"),
    ]
    for args, msg in cases:
        r = _run("plot-stairs", *args)
        assert r.exit_code != 0, args
        assert msg in r.output, (args, r.output)



def test_compare_stairs_sweep_cli_dask_equals_serial(short_finish: None,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    distributed = pytest.importorskip("distributed")
    monkeypatch.setitem(sw.GRIDS, "small", ({"mu_s": (0.9,)},))  # 1 point = 2 climbs
    serial = _run("compare", "stairs", "--sweep", "--executor", "serial", "--json")
    assert serial.exit_code == 0, serial.output
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address.removeprefix("tcp://")
        r = _run("compare", "stairs", "--sweep", "--executor", f"dask://{address}", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["rows"] == json.loads(serial.output)["rows"]
    assert json.loads(r.output)["meta"]["executor"] == f"dask://{address}"


def test_sweep_heatmap_key_names_the_grey_and_the_hatched_cells(tmp_path: Path) -> None:
    from stickslip_sim.figures.stairs import grey_key, plot_sweep_heatmaps

    both = grey_key(True, True, "mu_s", "mu_k")
    assert both[0].startswith("grey: a climb did not reach the top")
    assert both[1] == "hatched: not run (not in the grid: mu_k >= mu_s, no stick-slip band)"
    assert grey_key(False, True, "rise", "J") == ["hatched: not run (not in the grid)"]
    assert grey_key(False, False, "rise", "J") == []
    # a 2 x 2 friction slice: one point stuck, one left out (mu_k >= mu_s)
    ref = sw.REFERENCE
    rows = []
    for mu_s, mu_k, top in ((0.6, 0.5, True), (0.7, 0.5, True), (0.7, 0.6, False)):
        rows.append({**dataclasses.asdict(dataclasses.replace(ref, mu_s=mu_s, mu_k=mu_k)),
                     "reduction_slip_distance": 10.0 if top else None,
                     "reduction_contact_work": 5.0 if top else None, "both_top": top,
                     "wins": top, "velocity_outcome": "top",
                     "traction_outcome": "top" if top else "stuck"})
    written = plot_sweep_heatmaps(rows, tmp_path, ref)
    assert [p.name for p in written] == ["heatmap_slip_distance_mu_s_mu_k.png",
                                         "heatmap_contact_work_mu_s_mu_k.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in written)
