"""The core lockstep path of this checkout beside another checkout's (today's main), per plant
step, alternating climb by climb in one run:

    .venv/bin/python docs/bench/core-vs-main.py /work/main/.venv/bin/python .venv/bin/python \
        [ROUNDS] [DT_MS ...] > out.jsonl

Each interpreter runs its own checkout's code in one long-lived process (one warm-up climb
first): per round and step, one climb on each side (`bench sim`'s climb: the reference traction
climb, shipped controllers, core path), the sides' order flipped every round so both see the
same load. One JSON line per climb (x real time per core: simulated time over the process's CPU
time, and a hash of the trace rows and figures: the two sides must give the same climb), then
one summary line per step: the medians and bests over the rounds, this side's median over
main's, whether the climbs were identical, the load average (1 min) at the start and the end.
Defaults: 3 rounds at 0.5 and 0.25 ms."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys

WORKER = r"""
import hashlib, json, sys, time
from dataclasses import replace
import stickslip_sim
from stickslip_sim.stairs.scenario import StairsScenario, run_stairs
scn = StairsScenario()
run_stairs("traction", replace(scn, max_time=0.05), path="core")  # warm-up
print(json.dumps({"tree": stickslip_sim.__file__}), flush=True)
for line in sys.stdin:
    dt = float(line) * 1e-3
    c0 = time.process_time()
    r = run_stairs("traction", replace(scn, plant_dt=dt), path="core")
    cpu = time.process_time() - c0
    fig = r.summary()
    fig.pop("frames", None)
    h = hashlib.sha256((repr(r.rows) + repr(fig)).encode()).hexdigest()[:16]
    print(json.dumps({"cpu_s": cpu, "sim_time_s": r.time, "core_x_realtime": r.time / cpu,
                      "outcome": r.outcome, "hash": h}), flush=True)
"""


def _commit(tree_file: str) -> str:
    d = os.path.dirname(tree_file)
    r = subprocess.run(["git", "-C", d, "rev-parse", "--short", "HEAD"], capture_output=True,
                       text=True)
    return r.stdout.strip() or "?"


def main(argv: list[str]) -> None:
    if len(argv) < 2:
        sys.exit("usage: core-vs-main.py MAIN_PYTHON THIS_PYTHON [ROUNDS] [DT_MS ...]")
    pys = {"main": argv[0], "this": argv[1]}
    rounds = int(argv[2]) if len(argv) > 2 else 3
    dts = [a for a in argv[3:]] or ["0.5", "0.25"]
    load0 = os.getloadavg()[0]
    procs: dict[str, subprocess.Popen[str]] = {}
    trees: dict[str, str] = {}
    for side, py in pys.items():
        p = subprocess.Popen([py, "-c", WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             text=True)
        procs[side] = p
        assert p.stdout is not None
        trees[side] = json.loads(p.stdout.readline())["tree"]
    out: dict[tuple[str, str], list[dict[str, object]]] = {}
    try:
        for k in range(rounds):
            order = ["main", "this"] if k % 2 == 0 else ["this", "main"]
            for dt in dts:
                for side in order:
                    p = procs[side]
                    assert p.stdin is not None and p.stdout is not None
                    p.stdin.write(dt + "\n")
                    p.stdin.flush()
                    rec = {"which": side, "round": k + 1, "plant_dt_ms": float(dt),
                           **json.loads(p.stdout.readline())}
                    out.setdefault((side, dt), []).append(rec)
                    sys.stdout.write(json.dumps(rec) + "\n")
                    sys.stdout.flush()
    finally:
        for p in procs.values():
            if p.stdin is not None:
                p.stdin.close()
            p.wait()
    load1 = os.getloadavg()[0]
    for dt in dts:
        m = [float(r["core_x_realtime"]) for r in out[("main", dt)]]  # type: ignore[arg-type]
        t = [float(r["core_x_realtime"]) for r in out[("this", dt)]]  # type: ignore[arg-type]
        hashes = {str(r["hash"]) for side in pys for r in out[(side, dt)]}
        sys.stdout.write(json.dumps({
            "plant_dt_ms": float(dt), "rounds": rounds,
            "main": {"commit": _commit(trees["main"]), "median": statistics.median(m),
                     "best": max(m), "runs": m},
            "this": {"commit": _commit(trees["this"]), "median": statistics.median(t),
                     "best": max(t), "runs": t},
            "ratio_of_medians": statistics.median(t) / statistics.median(m),
            "identical": len(hashes) == 1, "target_core_x_realtime": 80.0,
            "load_average_1min": [load0, load1]}) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
