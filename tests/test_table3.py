"""Regression: Table 3 of the shipped parameter set on the reference robot and stairs.

The figures below are what `stickslip compare stairs` gives today (lockstep, one side of the
robot, planar wheels 1-3). The pins are a tolerance of 5 % on each total: the run is
deterministic, so a change beyond that is a change of the plant, the controllers or the
shipped parameters, and the docs (docs/stairs-results.md) must be updated with it. The goal
of issue 7 is checked as well: against the paper-style baseline at least -40.5 % slip and
-48.4 % contact work; against the tuned baseline less slip and less work; everyone at the
top; traction control no more than 10 % later.
"""

from __future__ import annotations

import pytest
from stickslip_fw.config import default_config
from stickslip_sim.stairs.compare import SerialExecutor, compare_stairs, load_baseline
from stickslip_sim.stairs.scenario import StairsScenario

PINNED = {  # run -> (total slip [m], total contact work [J], arrival [s]); the default
    # plant (0.5 ms, eq. 17's 20 N s/mm: docs/robot.md's seed study)
    "velocity_default": (0.260, 6.89, 21.43),
    "velocity_tuned": (0.137, 2.78, 20.92),
    "traction": (0.0770, 2.20, 20.69),
}
TOL = 0.05


@pytest.fixture(scope="module")
def table3():
    cfg = default_config()
    return compare_stairs(StairsScenario(), cfg.traction, cfg.velocity, load_baseline(),
                          SerialExecutor(), literal=True)


@pytest.mark.parametrize("run", sorted(PINNED))
def test_pinned_figures(table3, run):
    r = table3["runs"][run]
    slip, work, arrival = PINNED[run]
    assert r["top"], r["outcome"]
    assert r["totals"]["slip_distance"] == pytest.approx(slip, rel=TOL)
    assert r["totals"]["contact_work"] == pytest.approx(work, rel=TOL)
    assert r["time"] == pytest.approx(arrival, abs=0.2)


def test_the_goal(table3):
    red = table3["reductions"]
    assert red["vs_default"]["both_top"] and red["vs_tuned"]["both_top"]
    assert red["vs_default"]["totals"]["slip_distance"] >= 40.5
    assert red["vs_default"]["totals"]["contact_work"] >= 48.4
    assert red["vs_tuned"]["totals"]["slip_distance"] > 0.0
    assert red["vs_tuned"]["totals"]["contact_work"] > 0.0
    assert table3["better_baseline"] == "velocity_tuned"
    for k in ("vs_default", "vs_tuned"):
        assert red[k]["time_change"] <= 10.0


def test_the_literal_algorithm_loses_on_the_robot(table3):
    """Table 2 as printed: the rear wheel breaks away and spins; the climb does not finish, or
    finishes later than the goal allows (the run is chaotic: at the old 1 ms step it reached
    the top at 25.3 s after the rear wheel spun 10 m; at the default 0.5 ms step and 20 N s/mm
    it is stuck at 15.5 s after 8.2 m)."""
    lit = table3["runs"]["traction_literal"]
    better = table3["runs"]["velocity_tuned"]
    assert not lit["top"] or lit["time"] > 1.1 * better["time"]
    assert lit["totals"]["slip_distance"] > 10 * better["totals"]["slip_distance"]
    # the traction wheels (2, 3) spin: at 0.5 ms and 20 N s/mm 3.8 m and 4.1 m of 8.2 m
    tw = lit["wheels"]["2"]["slip_distance"] + lit["wheels"]["3"]["slip_distance"]
    assert tw > 0.9 * lit["totals"]["slip_distance"]
