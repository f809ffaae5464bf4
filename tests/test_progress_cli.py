"""Long commands show progress on stderr, and ``--json`` stdout stays JSON.

The root ``--progress`` forces the bars where stderr is not a terminal (as here);
``--no-progress`` silences them on one. The climbs of ``design baseline`` and ``compare stairs
--sweep`` are replaced by a fake (the real ones take a minute): what is tested is the
command's progress plumbing, each batch of climbs, and the clean stdout."""

from __future__ import annotations

import io
import json
import sys
from typing import Any

import pytest
from click.testing import CliRunner
from stickslip_cli.common import Progress
from stickslip_cli.main import cli
from stickslip_sim.stairs import compare


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def fake_climbs(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """``run_climb`` without the simulation: every climb reaches the top; cost grows with kp."""
    labels: list[str] = []

    def fake(spec: Any) -> dict[str, Any]:
        labels.append(spec.label)
        kp = spec.pid.kp
        w = {k: 0.1 * kp for k in compare.METRICS}
        return {"label": spec.label, "controller": spec.controller, "outcome": "top",
                "top": True, "time": 10.0 + kp, "wheels": {"1": w, "2": w, "3": w},
                "totals": {k: 0.3 * kp + (0.1 if spec.controller == "velocity" else 0.0)
                           for k in compare.METRICS}, "ticks": 1000}

    monkeypatch.setattr(compare, "run_climb", fake)
    return labels


def _invoke(*args: str) -> Any:
    return CliRunner().invoke(cli, list(args))


def test_design_baseline_progress_over_every_round(fake_climbs: list[str]) -> None:
    r = _invoke("--progress", "design", "baseline", "--executor", "serial", "--kp", "1,3",
                "--ki", "1,3", "--refine", "1", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)  # stdout: the JSON only
    assert out["best"]["kp"] <= 1.0  # the fake's cost grows with kp
    n_refine = len(fake_climbs) - 4
    assert n_refine > 0
    err = r.stderr
    assert "design baseline [climbs]" in err and "4/4" in err
    # the refinement round gets a bar of its own (main's bar closed after the coarse grid)
    assert "design baseline [climbs], round 2" in err and f"{n_refine}/{n_refine}" in err
    assert "design baseline" not in r.stdout


def test_compare_sweep_progress_and_clean_json(fake_climbs: list[str]) -> None:
    r = _invoke("--progress", "compare", "stairs", "--sweep", "--grid", "small",
                "--executor", "serial", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    n = out["meta"]["climbs"]
    assert n == len(fake_climbs) > 2
    assert "sweep small [climbs]" in r.stderr and f"{n}/{n}" in r.stderr
    assert "[climbs]" not in r.stdout


def test_faults_progress_and_clean_json() -> None:
    r = _invoke("--progress", "faults", "--only", "no fault", "--no-processes", "--json",
                "--scale", "0.1")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)
    assert [x["fault"] for x in rows] == ["no fault (baseline)"] and rows[0]["pass"]
    assert "fault matrix [rows]" in r.stderr and "1/1" in r.stderr


def test_no_progress_silences_a_terminal(monkeypatch: pytest.MonkeyPatch,
                                         fake_climbs: list[str]) -> None:
    args = ("design", "baseline", "--executor", "serial", "--kp", "1", "--ki", "1",
            "--refine", "0", "--json")
    r = CliRunner().invoke(cli, ["--no-progress", *args])
    assert r.exit_code == 0 and r.stderr == "", r.output
    r = CliRunner().invoke(cli, list(args), env={"STICKSLIP_PROGRESS": "1"})
    assert r.exit_code == 0 and "design baseline [climbs]" in r.stderr
    r = CliRunner().invoke(cli, list(args))  # not a terminal, nothing asked: no bar
    assert r.exit_code == 0 and r.stderr == ""


def test_progress_starts_a_new_round_at_zero(monkeypatch: pytest.MonkeyPatch) -> None:
    tty = _Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    p = Progress("search [climbs]")
    for i in range(5):
        p(i, 4)  # the coarse grid; 4/4 closes the bar
    p(5, 4)  # past the end: nothing
    for i in range(3):
        p(i, 2)  # a refinement batch
    out = tty.getvalue()
    assert "4/4" in out and "5/4" not in out
    assert "search [climbs], round 2" in out and "2/2" in out


def test_demo_figures_report_each_step(monkeypatch: pytest.MonkeyPatch, tmp_path: Any) -> None:
    """The demo's lockstep climbs and pictures (45 s on main, silent) count their steps."""
    from concurrent.futures import Future

    from stickslip_sim.demo import stairs as ds
    from stickslip_sim.figures import robot as rf
    from stickslip_sim.figures import stairs as sf

    class _Now:
        def __init__(self, *a: Any, **k: Any) -> None:
            pass

        def __enter__(self) -> _Now:
            return self

        def __exit__(self, *a: Any) -> None:
            pass

        def submit(self, fn: Any, *a: Any) -> Future[Any]:
            f: Future[Any] = Future()
            f.set_result(fn(*a))
            return f

    cols = ("t", "wheel")
    monkeypatch.setattr(ds, "ProcessPoolExecutor", _Now)
    monkeypatch.setattr(ds, "lockstep_climb", lambda s: (
        {"outcome": "top", "time": 1.0}, cols, [(0.0, 1)]))
    monkeypatch.setattr(ds, "lockstep_specs", lambda climbs, scn, tr: [
        type("S", (), {"label": c.name})() for c in climbs])
    import stickslip_fw.runtime.trace as trace

    monkeypatch.setattr(trace, "write_trace", lambda *a: None)
    monkeypatch.setattr(sf, "trace_from_rows", lambda *a: type("T", (), {"truth": True})())
    for name in ("plot_fig13", "plot_fig15"):
        monkeypatch.setattr(sf, name, lambda *a, **k: None)
    monkeypatch.setattr(rf, "snapshots", lambda *a, **k: None)
    monkeypatch.setattr(rf, "animate", lambda *a: 12)
    from stickslip_fw.core.params import PIDParams

    cfg = ds.load_robot_config(None)
    scn = ds.scenario_of(cfg)
    climbs = ds.climbs_of(cfg, scn, PIDParams())
    calls: list[tuple[int, int]] = []
    runs, written = ds.lockstep_and_figures(climbs, scn, cfg.traction, tmp_path, None,
                                            gif=True, log=lambda s: None,
                                            progress=lambda d, t: calls.append((d, t)))
    total = len(climbs) + 4  # climbs, Fig. 12, 13, 15, the animation (no bus logs)
    assert calls == [(i, total) for i in range(total + 1)]
    assert len(written) == 4 and set(runs) == {c.name for c in climbs}
