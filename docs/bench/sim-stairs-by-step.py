"""The building climbs exactly as `stickslip sim stairs --stairs building --controller C
--jitter 1 --seed S --dt DT` runs them (the config's traction and velocity parameters as
given, so v_ref / radius with the config's radius of 0.06 m; `bench contact --stairs` instead
sets the velocity PID's radius to the robot's wheel), per plant step over jitter seeds, on the
core path (the frames path's climb to the last bit), on a pool of WORKERS processes:

    .venv/bin/python docs/bench/sim-stairs-by-step.py SEEDS WORKERS DT_MS... > out.json

Prints bench contact --stairs's JSON (rows, summary) and its table on stderr."""

from __future__ import annotations

import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any


def climb(job: tuple[str, float, int]) -> dict[str, Any]:
    from stickslip_fw.config import default_config
    from stickslip_sim.stairs.catalog import resolve_stairs
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    ctrl, dt, seed = job
    ns = resolve_stairs("building")
    scn = StairsScenario(
        geometry=ns.robot(),
        stairs=ns.stairs,
        friction=replace(StairsScenario().friction, mu_s=ns.mu_s, mu_k=ns.mu_k),
        plant_dt=dt,
        jitter=1e-3,
        seed=seed,
    )
    robot = default_config()
    r = run_stairs(ctrl, scn, robot.traction, robot.velocity, path="core")  # type: ignore[arg-type]
    tot = r.totals()
    return {
        "stairs": "building (sim stairs)",
        "controller": ctrl,
        "dt": dt,
        "c": scn.law.c / 1000.0,
        "seed": seed,
        "jitter": 1e-3,
        "outcome": r.outcome,
        "time": r.time,
        "x_end": float(r.rows[-1][r.columns.index("body_x")]),
        "slip": tot["slip_distance"],
        "work": tot["contact_work"],
        "residual": r.energy["residual"],
        "motor_work": r.energy["motor_work"],
        "law_passed": r.law_check()["passed"],
    }


def main(argv: list[str]) -> None:
    from stickslip_sim.stairs.convergence import study_markdown, study_summary

    seeds, workers = int(argv[0]), int(argv[1])
    dts = [float(a) * 1e-3 for a in argv[2:]]
    jobs = [(c, dt, s) for c in ("traction", "velocity") for dt in dts for s in range(seeds)]
    with ProcessPoolExecutor(workers) as ex:
        rows = list(ex.map(climb, jobs))
    summary = study_summary(rows)
    sys.stdout.write(
        json.dumps(
            {"bench": "sim-stairs-by-step", "argv": argv, "summary": summary, "rows": rows},
            indent=1,
        )
        + "\n"
    )
    sys.stderr.write(study_markdown(summary))


if __name__ == "__main__":
    main(sys.argv[1:])
