"""Figures shipped in the docs, checked by the reproducibility rule (docs/testing.md,
tests/repro.py) *across machines*: the fault matrix's table in docs/reliability.md, the held-out
reports in docs/bench (``make hil``: the suite is run again) and the README's held-out figures."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from repro import TIE, printed, printed_text

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "docs" / "bench"
#: the held-out reports of docs/bench and the plant step each was run at [s]
HELD_OUT: dict[str, float | None] = {"suite-heldout.json": None,
                                     "suite-heldout-dt0.25ms.json": 0.00025}
#: the scenarios re-run from the reports at a shorter plant step (slower: a sample of them,
#: two low steps, one won and one lost, and a building flight both contenders top)
SAMPLE = ("h02-l57", "h12-b139", "h04-l34")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]


def _fault_table() -> dict[str, list[str]]:
    """docs/reliability.md's native fault matrix: fault -> its cells after the fault's."""
    sec = (ROOT / "docs" / "reliability.md").read_text().split("## The fault matrix", 1)[1]
    sec = sec.split("\n### ", 1)[0]
    rows = [_cells(ln) for ln in sec.splitlines() if ln.startswith("| ")]
    assert rows and rows[0][0] == "fault", rows[:1]
    return {r[0]: r[1:] for r in rows[1:]}


def test_the_fault_matrix_in_the_docs_reproduces(tmp_path: Path) -> None:
    """Across machines: docs/reliability.md's table of the 36 simulated rows (full durations)
    is `stickslip faults --no-processes` again: PASS, the words and counts of ``observed``,
    the tick and trip counts equal; torques and slips as printed (the code rounds them: one
    unit). The 4 process rows are real-time runs on this host: only their PASS is claimed
    (``make hil``, test_reliability.py::test_fault_matrix_process_rows)."""
    from stickslip_sim.harness.faults import matrix as faults

    doc = _fault_table()
    res = faults.run_matrix(tmp_path, 1.0, process_rows=False)
    assert {r["fault"] for r in res} == {k for k in doc if not k.endswith("(processes)")}
    ints = ("ticks_to_detect", "ticks_to_safe", None, None, "watchdog_trips", "frames_lost")
    for r in res:
        path, _expected, observed, result, *figs = doc[r["fault"]]
        what = f"fault matrix {r['fault']!r}"
        assert (r["path"], "PASS" if r["pass"] else "FAIL") == (path, result), what
        printed_text(r["observed"], observed, what)
        f = r["figures"]
        keys = ("ticks_to_detect", "ticks_to_safe", "max_torque_step_recovery",
                "slip_during_fault_m", "watchdog_trips", "frames_lost")
        for key, g, text in zip(ints, [f.get(k) for k in keys], figs, strict=True):
            if text == "-" or g is None:
                assert (text, g) == ("-", None), (what, key, g, text)  # discrete: no figure
            elif key is not None:
                assert g == int(text), (what, key, g, text)  # discrete: a count
            else:
                printed(g, text, f"{what} figures", units=TIE)


def _report_lines(rep: dict[str, Any]) -> list[str]:
    from stickslip_sim.stairs.generalize import suite_markdown

    return suite_markdown(rep).splitlines()


def _held_out(dt: float | None, names: tuple[str, ...] | None,
              monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """The shipped tuned contenders on the held-out suite (``names``: those scenarios) at
    plant step ``dt`` (None: the default, else as docs/bench/suite_step_convergence.py does
    it), as `compare stairs --suite held-out --json` without the PID upper bound."""
    from dataclasses import replace

    from stickslip_sim.stairs import suite as su
    from stickslip_sim.stairs.compare import make_executor
    from stickslip_sim.stairs.generalize import load_tuned, run_suite
    from stickslip_sim.stairs.geometry import DATA

    if dt is not None:
        orig = su.Scenario.stairs_scenario

        def at_dt(self: su.Scenario, seed: int = 0) -> Any:
            return replace(orig(self, seed), plant_dt=dt)

        monkeypatch.setattr(su.Scenario, "stairs_scenario", at_dt)
    scenarios = [s for s in su.load_suite(split="held-out") if names is None or s.name in names]
    tuned = load_tuned(DATA / "tuned.toml")
    with make_executor("process") as ex:
        return run_suite(scenarios, tuned["velocity_pid"], tuned["traction_selfcal"], ex)


@pytest.mark.hil  # the held-out suite again: 16 + 3 scenarios x 5 seeds x 2 contenders
@pytest.mark.parametrize("report", sorted(HELD_OUT))
def test_a_held_out_report_reproduces(report: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Across machines: the shipped held-out report, run again with the shipped contenders,
    gives the same outcome of every seed and the same report table (`compare stairs --suite
    held-out` Markdown: counts, won, reductions, p-values) as printed (the code rounds: one
    unit). The default-step report is run whole (its headline too), the 0.25 ms one on
    the scenarios of ``SAMPLE``; the PID upper bound (60 tuning climbs a scenario) is not
    re-run."""
    ship = json.loads((BENCH / report).read_text())
    dt = HELD_OUT[report]
    names = None if dt is None else SAMPLE
    got = _held_out(dt, names, monkeypatch)
    assert got["contenders"] == ship["contenders"]  # the same contenders (tuned.toml)
    rows = [r for r in ship["per_scenario"] if names is None or r["name"] in names]
    assert [r["name"] for r in got["per_scenario"]] == [r["name"] for r in rows]
    for g, w in zip(got["per_scenario"], rows, strict=True):
        for side in ("baseline", "traction"):
            assert g[side]["outcomes"] == w[side]["outcomes"], (report, g["name"], side)
    want = dict(ship, per_scenario=rows)
    gl, wl = _report_lines(got), _report_lines(want)
    n = len(rows) + 2  # the table's rows (and, whole, its headline)
    for a, b in zip(gl[:n], wl[:n], strict=True):
        printed_text(a, b, f"{report} table")
    if names is None:
        printed_text(gl[-1], wl[-1], f"{report} headline")


def test_the_readme_held_out_figures_are_the_reports() -> None:
    """Across machines: the README's held-out figures as printed, from the shipped reports
    (which test_a_held_out_report_reproduces runs again)."""
    rep = json.loads((BENCH / "suite-heldout.json").read_text())
    text = " ".join((ROOT / "README.md").read_text().split())
    m = re.search(r"The test: (\d+) held-out scenarios x (\d+) seeds", text)
    assert m is not None and (int(m[1]), int(m[2])) == (rep["scenarios"], rep["seeds"])
    m = re.search(r"It slips (\d+) % less \(median slip reduction ([-+]?\d+) %, Wilcoxon p = "
                  r"([\d.]+(?:e-\d+)?)\) and dissipates (\d+) % less \(median work reduction "
                  r"([-+]?\d+) %, p = ([\d.]+(?:e-\d+)?)\)", text)
    assert m is not None
    printed(rep["median_slip_reduction_pct"], m[1], "README median slip")
    printed(rep["median_slip_reduction_pct"], m[2], "README median slip reduction")
    printed(rep["p_value_slip"], m[3], "README p slip")
    printed(rep["median_work_reduction_pct"], m[4], "README median work")
    printed(rep["median_work_reduction_pct"], m[5], "README median work reduction")
    printed(rep["p_value_work"], m[6], "README p work")
    m = re.search(r"wins both figures at (\d+) of the (\d+) scenarios the PID climbs, is stuck "
                  r"on (\d+) seeds? where the PID climbs, and climbs (\d+) building flights",
                  text)
    assert m is not None
    won = round(rep["won_both_fraction"] * rep["judged_scenarios"])
    assert [int(x) for x in m.groups()] == [won, rep["judged_scenarios"],
                                            rep["stuck_where_baseline_climbs"],
                                            len(rep["only_traction_climbs"])]
    m = re.search(r"Of the (\d+) building flights the re-designed building robot tops (\d+) "
                  r"under the PID and (\d+) under traction control, so (\d+) scenarios are judged",
                  text)
    assert m is not None
    rows = [r for r in rep["per_scenario"] if "-b" in r["name"]]
    assert [int(x) for x in m.groups()] == [  # discrete: which flights each side tops
        len(rows), sum(r["baseline"]["top_fraction"] > 0 for r in rows),
        sum(r["traction"]["top_fraction"] > 0 for r in rows), rep["judged_scenarios"]]
