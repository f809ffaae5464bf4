"""``stickslip bench sim``: the lockstep speed of one climb on both paths, and the sweep's
throughput (the library; the command prints the JSON). See docs/benchmarks.md."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

__all__ = ["bench_sim", "sweep_throughput"]


def bench_sim(controller: str = "traction", runs: int = 3, sweep_n: int | None = None,
              progress: Callable[[str], Callable[[int, int], None]] | None = None,
              dt: float | None = None) -> dict[str, Any]:
    """Lockstep speed of one climb (firmware + drives + robot at the shipped step, or at plant
    step ``dt`` [s]), x real time, on both lockstep paths (``frames``: every frame through the
    DBC; ``core``: the same node and drives without frames) and whether they gave the same
    climb to the last bit (``identical``); per core: simulated time over CPU time (medians over
    ``runs``, ``*_best`` the fastest); with ``sweep_n``: :func:`sweep_throughput` (``progress``
    for its batches, at the shipped step).
    """
    import os
    import statistics
    from dataclasses import replace

    from stickslip_sim.harness.lockstep import LOCKSTEP_PATHS
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    scn = StairsScenario()
    if dt is not None:
        if not (isinstance(dt, float | int) and dt > 0.0):
            raise ValueError(f"dt: must be > 0 s, got {dt!r}")
        scn = replace(scn, plant_dt=float(dt))
    timed: dict[str, dict[str, list[float]]] = {
        p: {"sim_time_s": [], "wall_s": [], "cpu_s": []} for p in LOCKSTEP_PATHS}
    identical = True
    run_stairs(controller, replace(scn, max_time=0.05), path="core")  # type: ignore[arg-type]  # warm-up: imports, the compiled step
    for _ in range(runs):  # the paths alternate, so both see the same load on the machine
        seen = []
        for path in LOCKSTEP_PATHS:
            t0, c0 = time.perf_counter(), time.process_time()
            r = run_stairs(controller, scn, path=path)  # type: ignore[arg-type]
            timed[path]["wall_s"].append(time.perf_counter() - t0)
            timed[path]["cpu_s"].append(time.process_time() - c0)
            timed[path]["sim_time_s"].append(r.time)
            fig = r.summary()
            fig.pop("frames")  # frames put on the bus: none on the core path
            seen.append((repr(r.rows), repr(fig)))
        identical = identical and seen[0] == seen[1]
    paths: dict[str, dict[str, Any]] = {}
    for name, d in timed.items():
        sims = d["sim_time_s"]
        paths[name] = {
            **d,
            "x_real_time_median": statistics.median(
                s / w for s, w in zip(sims, d["wall_s"], strict=True)),
            "x_real_time_cpu_median": statistics.median(
                s / c for s, c in zip(sims, d["cpu_s"], strict=True)),
            # the least CPU time of the runs: what the code costs on an uncontended core
            "x_real_time_cpu_best": max(
                s / c for s, c in zip(sims, d["cpu_s"], strict=True))}
    fr, co = paths["frames"], paths["core"]
    target = 80.0  # [x real time per core] the scenario suite's (issue 16)
    return {"bench": "sim", "controller": controller, "runs": runs,
               "plant_dt_s": scn.plant_dt,
               # the frames path (single runs' default), keys as before
               "sim_time_s": fr["sim_time_s"], "wall_s": fr["wall_s"], "cpu_s": fr["cpu_s"],
               "x_real_time_median": fr["x_real_time_median"],
               "x_real_time_cpu_median": fr["x_real_time_cpu_median"],
               "target_x_real_time": 20.0,
               # both paths, per core (CPU time), and their equality
               "frames_x_realtime": fr["x_real_time_cpu_median"],
               "core_x_realtime": co["x_real_time_cpu_median"],
               "frames_x_realtime_best": fr["x_real_time_cpu_best"],
               "core_x_realtime_best": co["x_real_time_cpu_best"],
               # per pair of runs (the paths alternate: each pair saw the same load), median
               "core_speedup": statistics.median(
                   f / c for f, c in zip(fr["cpu_s"], co["cpu_s"], strict=True)),
               "identical": identical,
               "target_core_x_realtime": target,
               "core_meets_target": co["x_real_time_cpu_median"] >= target,
               "paths": paths,
               "load_average_1min": os.getloadavg()[0],
               **({"sweep": sweep_throughput(controller, sweep_n, progress)}
                  if sweep_n else {})}



def sweep_throughput(controller: str, n: int,
                     progress: Callable[[str], Callable[[int, int], None]] | None = None,
                     ) -> dict[str, Any]:
    """N climbs through ProcessPoolExecutor(1) and ProcessPoolExecutor(all cores): wall and
    worker CPU time [s], climbs per minute, the speed-up. ``progress(name)``: a
    ``(done, total)`` callback for the batch ``name`` (one_process, pool)."""
    import os

    from stickslip_fw.config import default_config

    from stickslip_sim.stairs.compare import ClimbSpec, make_executor, run_many
    from stickslip_sim.stairs.scenario import StairsScenario

    cfg = default_config()
    ctrl: Any = controller
    specs = [ClimbSpec(ctrl, StairsScenario(), cfg.traction, cfg.velocity, f"bench{i}")
             for i in range(n)]
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    out: dict[str, Any] = {"climbs": n, "cores": cores, "path": specs[0].path}
    for name, workers in (("one_process", 1), ("pool", cores)):
        t0, c0 = time.perf_counter(), os.times()
        with make_executor("process", workers) as ex:
            res = run_many(specs, ex, None if progress is None else progress(name))
        wall, c1 = time.perf_counter() - t0, os.times()  # pool joined: its children counted
        cpu = (c1.children_user + c1.children_system) - (c0.children_user + c0.children_system)
        out[name] = {"workers": workers, "wall_s": wall, "climbs_per_minute": 60.0 * n / wall,
                     "cpu_s_workers": cpu, "outcomes": sorted({r["outcome"] for r in res})}
    out["load_average_1min"] = os.getloadavg()[0]  # other work on the machine shares the cores
    out["speedup"] = out["one_process"]["wall_s"] / out["pool"]["wall_s"]
    return out
