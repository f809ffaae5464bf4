"""The held-out suite at another plant step (docs/stairs-results.md, "Is it converged").

``python docs/bench/suite_step_convergence.py DT OUT.json``: the shipped tuned contenders
(data/tuned.toml) on the held-out scenarios with the plant step DT [s] instead of the
default (0.5 ms); the report (as ``compare stairs --suite held-out --json``) to OUT.json,
its headline on stdout.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from typing import Any

from stickslip_sim.stairs import suite as su
from stickslip_sim.stairs.compare import make_executor
from stickslip_sim.stairs.generalize import load_tuned, run_suite
from stickslip_sim.stairs.geometry import DATA


def main(dt: float, out: str) -> None:
    orig = su.Scenario.stairs_scenario

    def at_dt(self: su.Scenario, seed: int = 0) -> Any:
        return replace(orig(self, seed), plant_dt=dt)

    su.Scenario.stairs_scenario = at_dt  # type: ignore[method-assign]
    tuned = load_tuned(DATA / "tuned.toml")
    with make_executor("process") as ex:
        rep = run_suite(su.load_suite(split="held-out"), tuned["velocity_pid"],
                        tuned["traction_selfcal"], ex)
    with open(out, "w", encoding="utf-8") as f:
        json.dump(rep, f, indent=1)
    keys = ("won_both_fraction", "median_slip_reduction_pct", "median_work_reduction_pct",
            "stuck_where_baseline_climbs", "p_value_slip", "p_value_work", "pairs",
            "only_traction_climbs", "neither_climbs")
    sys.stdout.write(json.dumps({k: rep[k] for k in keys}) + "\n")


if __name__ == "__main__":
    main(float(sys.argv[1]), sys.argv[2])
