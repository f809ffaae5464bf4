"""``stickslip demo`` on the stairs: the lockstep fallback on a tiny setting, the table, the
figures from an emulator summary, the per-climb config files, and the option rules."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.config import default_config, load_config
from stickslip_sim.demo import stairs as ds
from stickslip_sim.stairs.compare import load_baseline, run_climb


def _one_line_error(r: object) -> str:
    out = r.output.strip().splitlines()  # type: ignore[attr-defined]
    assert r.exit_code != 0 and out  # type: ignore[attr-defined]
    assert len(out[-1]) < 240
    return out[-1]


def test_the_three_climbs_are_the_paper_tuned_and_shipped_controllers() -> None:
    cfg = default_config()
    cl = {c.name: c for c in ds.climbs_of(cfg, ds.scenario_of(cfg), load_baseline())}
    assert list(cl) == ["velocity_default", "velocity_tuned", "traction"]
    assert (cl["velocity_default"].pid.kp, cl["velocity_default"].pid.ki) == (3.0, 30.0)
    assert (cl["velocity_tuned"].pid.kp, cl["velocity_tuned"].pid.ki) == (0.74, 3.0)
    assert cl["traction"].pid == cfg.velocity and cl["traction"].controller == "traction"
    assert {c.controller for n, c in cl.items() if n != "traction"} == {"velocity"}


def test_the_climb_config_carries_the_gains_and_keeps_the_rest(tmp_path: Path) -> None:
    cfg = default_config()
    pid = ds.climbs_of(cfg, ds.scenario_of(cfg), load_baseline())[0].pid
    p = ds.write_climb_config(tmp_path / "a.toml", None, pid)
    got = load_config(p)
    assert (got.velocity.kp, got.velocity.ki, got.velocity.kd) == (3.0, 30.0, 0.0)
    assert got.traction == cfg.traction and got.velocity.v_ref == cfg.velocity.v_ref
    base = tmp_path / "base.toml"
    base.write_text("# mine\n[velocity]\nv_ref = 0.05\n[loop]\ntrace = 'x.csv'\n")
    q = ds.write_climb_config(tmp_path / "b.toml", base, pid)
    text = q.read_text()
    assert "# mine" in text
    data = tomllib.loads(text)
    assert data["velocity"] == {"v_ref": 0.05, "kp": 3.0, "ki": 30.0, "kd": 0.0}
    assert data["loop"]["trace"] == ""  # the demo passes --trace itself


def _emu_summary(slip: float, work: float, t: float, outcome: str = "top") -> dict:
    drives = {str(n): {"slip_distance": slip * n, "slip_distance_sliding": slip / 2,
                       "contact_work": work * n, "motor_energy": 10.0 * n}
              for n in range(1, 7)}
    return {"drives": drives, "climb": {"outcome": outcome, "time": t,
                                        "passed_finish": outcome == "top"},
            "plant_time_s": t, "stop_reason": outcome, "syncs_answered": round(t * 100)}


def test_bus_figures_are_the_planar_wheels_of_the_emulator_summary() -> None:
    r = ds.bus_run("traction", "traction", _emu_summary(0.01, 0.1, 20.0))
    assert set(r["wheels"]) == {"1", "2", "3"}
    assert r["totals"]["slip_distance"] == pytest.approx(0.06)
    assert r["totals"]["contact_work"] == pytest.approx(0.6)
    assert r["totals"]["slip_sliding"] == pytest.approx(0.015)
    assert r["top"] and r["top_reached"] and r["time"] == 20.0
    s = ds.bus_run("x", "velocity", _emu_summary(0.01, 0.1, 26.0, "stuck"))
    assert not s["top"] and s["outcome"] == "stuck"


def test_reductions_and_table() -> None:
    runs = {"velocity_default": ds.bus_run("d", "velocity", _emu_summary(0.04, 1.0, 21.0)),
            "velocity_tuned": ds.bus_run("t", "velocity", _emu_summary(0.02, 0.5, 20.0)),
            "traction": ds.bus_run("tr", "traction", _emu_summary(0.01, 0.25, 22.0))}
    red = ds.reductions(runs)
    assert red["vs_default"]["totals"]["slip_distance"] == pytest.approx(75.0)
    assert red["vs_tuned"]["totals"]["contact_work"] == pytest.approx(50.0)
    assert red["vs_tuned"]["time_change"] == pytest.approx(10.0)
    assert red["vs_default"]["both_top"]
    text = ds.table(runs, runs)
    assert "bus  lockstep" in text and "vs paper gains (bus)" in text
    assert "vs tuned gains (lockstep)" in text and "+75.0%" in text


def test_stairs_demo_lockstep_fallback_on_a_tiny_setting(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    r = CliRunner().invoke(cli, ["demo", "--interface", "lockstep", "--max-time", "0.2",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "bus: lockstep" in r.output and "Table 3 on the stairs" in r.output
    assert "vs paper gains (lockstep)" in r.output
    for name in ("fig12_snapshots.png", "fig13.png", "fig15.png", "traction_climb.gif",
                 "summary.json"):
        assert (out / name).stat().st_size > 0, name
    s = json.loads((out / "summary.json").read_text())
    assert s["bus"] is None and s["reductions"]["bus"] is None
    assert set(s["lockstep"]) == set(ds.CLIMBS)
    for n in ds.CLIMBS:
        assert (out / n / "lockstep_trace.csv").stat().st_size > 0
        assert s["lockstep"][n]["outcome"] == "timeout" and s["lockstep"][n]["ticks"] == 20
    # the demo's lockstep figures are the compare-stairs library's for the same climb
    cfg = default_config()
    scn = ds.scenario_of(cfg, 0.2)
    spec = ds.lockstep_specs(ds.climbs_of(cfg, scn, load_baseline()), scn, cfg.traction)[2]
    ref = run_climb(spec)
    assert s["lockstep"]["traction"]["totals"] == pytest.approx(ref["totals"])
    for w, figs in ref["wheels"].items():
        assert s["lockstep"]["traction"]["wheels"][w] == pytest.approx(figs)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["demo", "--duration", "5"], "--duration"),  # a climb ends at the finish line
        (["demo", "--plant", "wheel", "--max-time", "1"], "--max-time"),
        (["demo", "--plant", "moon"], "--plant"),
    ],
)
def test_demo_option_rules_are_one_line_errors(args: list[str], needle: str) -> None:
    assert needle in _one_line_error(CliRunner().invoke(cli, args))
