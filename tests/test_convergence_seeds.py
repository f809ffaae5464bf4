"""The convergence study's seeds criterion (``study_summary``'s ``converged_by_seeds``): a
median off by more than 2 % still counts as converged when the seeds cannot tell the steps
apart (Mann-Whitney U), and not when they can."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from stickslip_sim.stairs.convergence import STUDY_ALPHA, STUDY_TOL, study_markdown, study_summary

ROOT = Path(__file__).resolve().parents[1]


def _rows(dt: float, slips: list[float], outcome: str = "top") -> list[dict[str, Any]]:
    return [{"stairs": "s", "controller": "traction", "dt": dt, "c": 20.0, "seed": k,
             "outcome": outcome, "time": 50.0 + s, "x_end": 1.6, "slip": s, "work": 30.0 * s,
             "residual": 0.0, "motor_work": 100.0, "law_passed": True}
            for k, s in enumerate(slips)]


def _cell(summary: list[dict[str, Any]], dt: float) -> dict[str, Any]:
    return next(o for o in summary if o["dt"] == dt)


def test_a_median_off_within_the_seeds_scatter_is_converged_by_seeds() -> None:
    # the same scattered seeds, shuffled and shifted by 4 %: the medians differ by more than
    # 2 %, the seeds' ranks interleave
    fine = [1.0, 1.6, 1.2, 2.0, 1.4, 1.8]
    coarse = [1.04 * s for s in (1.8, 1.0, 2.0, 1.2, 1.6, 1.4)]
    s = study_summary(_rows(5e-4, coarse) + _rows(2.5e-4, fine) + _rows(1.25e-4, fine))
    o = _cell(s, 5e-4)
    assert o["deviation"]["slip_vs_1/2"] > STUDY_TOL and o["converged"] is False
    assert min(o["p_values"].values()) >= STUDY_ALPHA
    assert o["converged_by_seeds"] is True
    assert _cell(s, 1.25e-4)["converged_by_seeds"] is None  # nothing finer to compare with


def test_a_bias_the_seeds_show_is_not_converged_by_seeds() -> None:
    fine = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]
    biased = [0.7 * s for s in fine]  # every seed lower: ranks apart
    s = study_summary(_rows(5e-4, biased) + _rows(2.5e-4, fine))
    o = _cell(s, 5e-4)
    assert o["p_values"]["slip_vs_1/2"] < STUDY_ALPHA
    assert o["converged_by_seeds"] is False and o["converged"] is False


def test_within_two_percent_is_converged_by_seeds_whatever_the_p() -> None:
    fine = [1.0, 1.001, 1.002, 1.003, 1.004]
    s = study_summary(_rows(5e-4, [1.01 * v for v in fine]) + _rows(2.5e-4, fine))
    o = _cell(s, 5e-4)
    assert o["p_values"]["slip_vs_1/2"] < STUDY_ALPHA  # a real, tiny bias
    assert o["converged"] is True and o["converged_by_seeds"] is True


def test_another_top_fraction_is_never_converged() -> None:
    fine = [1.0, 1.6, 1.2, 2.0]
    rows = _rows(5e-4, fine[:2]) + _rows(5e-4, fine[2:], "stuck") + _rows(2.5e-4, fine)
    o = _cell(study_summary(rows), 5e-4)
    assert o["converged_by_seeds"] is False


def test_the_shipped_12_seed_study_says_what_docs_robot_md_says() -> None:
    """docs/robot.md: over 12 seeds the building traction climb's 0.5 ms differs from 0.125
    and 0.0625 ms (slip p = 0.009 / 0.005), 0.25 ms does not (0.98 / 0.89)."""
    d = json.loads((ROOT / "docs/bench/convergence-solid-redesign-traction12.json").read_text())
    s = study_summary(d["rows"])
    half, quarter = _cell(s, 5e-4), _cell(s, 2.5e-4)
    assert round(half["p_values"]["slip_vs_1/4"], 3) == 0.009
    assert round(quarter["p_values"]["slip_vs_1/2"], 2) == 0.98
    assert round(quarter["p_values"]["slip_vs_1/4"], 2) == 0.89
    assert half["converged_by_seeds"] is False and quarter["converged_by_seeds"] is True
    assert half["converged"] is False and quarter["converged"] is False  # the 2 % rule alone
    table = study_markdown(s)
    assert "least p (seeds)" in table.splitlines()[0]
    assert "| 0.25 | 12/12 |" in table and table.count("| no | 0.001 | no |") == 1
