"""The core lockstep path's speed per plant step, as `stickslip bench sim` measures it (x real
time per core: simulated time over the process's CPU time), for steps other than the default:

    .venv/bin/python docs/bench/core-speed-by-step.py [RUNS] [DT_MS ...] > out.jsonl

Default: 3 runs of bench sim's climb (the reference traction climb, the shipped controllers)
at 0.5, 0.25 and 0.125 ms; the steps alternate within each round, so every step sees the same
load on the machine. One JSON line per climb, then one summary line per step (the median and
the best over the runs)."""

from __future__ import annotations

import json
import statistics
import sys
import time
from dataclasses import replace


def main(argv: list[str]) -> None:
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    runs = int(argv[0]) if argv else 3
    dts = [float(a) * 1e-3 for a in argv[1:]] or [5e-4, 2.5e-4, 1.25e-4]
    scn = StairsScenario()
    run_stairs("traction", replace(scn, max_time=0.05), path="core")  # warm-up
    xs: dict[float, list[float]] = {dt: [] for dt in dts}
    for k in range(runs):
        for dt in dts:
            c0 = time.process_time()
            r = run_stairs("traction", replace(scn, plant_dt=dt), path="core")
            cpu = time.process_time() - c0
            xs[dt].append(r.time / cpu)
            sys.stdout.write(
                json.dumps(
                    {
                        "round": k + 1,
                        "plant_dt_ms": dt * 1e3,
                        "outcome": r.outcome,
                        "sim_time_s": r.time,
                        "cpu_s": cpu,
                        "slip": r.totals()["slip_distance"],
                        "core_x_realtime": r.time / cpu,
                    }
                )
                + "\n"
            )
    for dt in dts:
        sys.stdout.write(
            json.dumps(
                {
                    "plant_dt_ms": dt * 1e3,
                    "runs": runs,
                    "core_x_realtime_median": statistics.median(xs[dt]),
                    "core_x_realtime_best": max(xs[dt]),
                    "target_core_x_realtime": 80.0,
                }
            )
            + "\n"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
