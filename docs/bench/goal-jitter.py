"""The demo's three climbs (Table 3: velocity at the paper's and the tuned gains, traction) in
lockstep without and with sampling jitter, per seed: outcome, arrival, total slip and work.

    .venv/bin/python docs/bench/goal-jitter.py SEEDS JITTER_S > docs/bench/goal-jitter.json

(`docs/stairs-results.md`: the traction climb's second mode under jitter.)
"""

import json
import sys
from dataclasses import replace

from stickslip_sim.demo import stairs as ds
from stickslip_sim.stairs.compare import load_baseline
from stickslip_sim.stairs.scenario import run_stairs


def main() -> None:
    seeds, jitter = int(sys.argv[1]), float(sys.argv[2])
    cfg = ds.load_robot_config(None)
    scn = ds.scenario_of(cfg)
    out: dict[str, list[dict[str, object]]] = {}
    for sp in ds.lockstep_specs(ds.climbs_of(cfg, scn, load_baseline()), scn, cfg.traction):
        rows = []
        for k in [None, *range(seeds)]:
            s = sp.scenario if k is None else replace(sp.scenario, jitter=jitter, seed=k)
            r = run_stairs(sp.controller, s, sp.traction, sp.pid, sp.pid)
            t = r.totals()
            rows.append({"seed": k, "jitter_s": 0.0 if k is None else jitter,
                         "outcome": r.outcome, "time_s": round(r.time, 3),
                         "slip_m": round(t["slip_distance"], 5),
                         "work_J": round(t["contact_work"], 4)})
        out[sp.label] = rows
    sys.stdout.write(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
