"""``stickslip bench loop``: the real-time loop measured across processes.

For each configuration (RT settings off/on x idle/N CPU hogs) it starts, on one
bus, the drive emulator, a bus logger and the daemon as separate processes,
runs the daemon for ``duration`` seconds, and reports:

- tick lateness and compute time per tick (the daemon's own TickTimingStats),
- overruns,
- SYNC-to-last-command latency *on the bus*: from the logger's receive
  timestamps, the time from each SYNC to the last of the six torque commands
  answering it.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from stickslip_sim.harness.launch import Transport, cpu_hogs, run_system, stop_all


def _pct(us: np.ndarray) -> dict[str, float]:
    if us.size == 0:
        return {"median": float("nan"), "p99": float("nan"), "p99.9": float("nan"),
                "max": float("nan"), "n": 0}
    return {"median": round(float(np.median(us)), 1), "p99": round(float(np.percentile(us, 99)), 1),
            "p99.9": round(float(np.percentile(us, 99.9)), 1), "max": round(float(us.max()), 1),
            "n": int(us.size)}


def bus_latency(log_path: Path, n_commands: int = 6) -> dict[str, Any]:
    """SYNC -> last DRIVE_COMMAND latency [us] per tick from a bus log's timestamps.

    A tick counts if all ``n_commands`` commands carrying its SYNC counter were seen
    before the next SYNC; ticks missing a command are reported as ``incomplete``.
    """
    from stickslip_fw.buslog.logio import iter_log
    from stickslip_fw.wire.frames import CanAdapter

    a = CanAdapter()
    sync_id = a.sync.frame_id
    cmd_ids = {fc.frame_id: fc for fc in a.command.values()}
    lat = []
    incomplete = 0
    frames = 0
    cur_sync: tuple[int, float] | None = None
    seen: list[float] = []

    def close() -> None:
        nonlocal incomplete
        if cur_sync is None:
            return
        if len(seen) >= n_commands:
            lat.append((max(seen) - cur_sync[1]) * 1e6)
        else:
            incomplete += 1

    for m in iter_log(log_path):
        frames += 1
        if m.arbitration_id == sync_id and len(m.data) == a.sync.length:
            close()
            cur_sync = (a.sync.unpack(m.data)[0], m.timestamp)
            seen = []
        elif m.arbitration_id in cmd_ids and cur_sync is not None:
            try:
                counter = cmd_ids[m.arbitration_id].unpack(m.data)[3]
            except ValueError:
                continue
            if counter == cur_sync[0]:
                seen.append(m.timestamp)
    close()
    return {"sync_to_last_command_us": _pct(np.array(lat)), "incomplete_ticks": incomplete,
            "frames_logged": frames}


def run_one(t: Transport, duration: float, rt: bool, hogs: int, workdir: Path,
            config: Path | None = None, profile: str | None = None) -> dict[str, Any]:
    """One configuration; returns the daemon summary plus the bus-side latency."""
    tag = f"rt{'on' if rt else 'off'}_load{hogs}"
    d = workdir / tag
    d.mkdir(parents=True, exist_ok=True)
    log_path = d / "bus.log"
    # the emulator stands in for hardware drives: real-time too when RT is measured
    emu_prefix = ["chrt", "-f", "70"] if rt and shutil.which("chrt") else None
    from stickslip_fw.config import default_config, load_config

    from stickslip_sim.harness.soak import start_reference, stop_reference

    cfg = load_config(config) if config is not None else default_config()
    load = cpu_hogs(hogs)
    # the bare reference loop beside the daemon, same RT settings, same run (see soak)
    ref_out = d / "reference.json"
    ref = start_reference(t, cfg, duration, rt, ref_out, warmup=1.0)
    try:
        summary, _ = run_system(t, d, duration, log_path, config,
                                daemon_opts={"no_rt": not rt, "profile": profile},
                                emu_prefix=emu_prefix, emu_opts={"profile": profile})
    finally:
        refd: dict[str, Any] | None
        try:
            refd = stop_reference(ref, ref_out)
        except (OSError, ValueError):
            refd = None
        stop_all(load)
    lat = bus_latency(log_path)
    ref_lat = refd["lateness_us"] if refd else None

    def ratio(key: str) -> float | None:
        if not ref_lat or not ref_lat.get(key):
            return None
        r: float = summary["lateness_us"][key] / ref_lat[key]
        return round(r, 3)
    return {
        "config": tag, "rt": rt, "cpu_hogs": hogs, "duration_s": duration,
        "ticks": summary["ticks"], "overruns": summary["overruns"],
        "lateness_us": summary["lateness_us"], "compute_us": summary["compute_us"],
        "sync_to_command_host_us": summary.get("sync_to_command_us"),
        **lat,
        "stale_ticks": summary.get("stale_ticks"), "send_errors": summary.get("send_errors"),
        "rt_applied": summary.get("rt"),
        "reference_lateness_us": ref_lat,
        "ratio_daemon_to_reference": {"p99.9": ratio("p99.9"), "max": ratio("max")},
    }


def bench_loop(t: Transport, duration: float, load: int, rt_modes: tuple[bool, ...] = (False, True),
               config: Path | None = None, keep: Path | None = None,
               progress: Callable[[str], None] | None = None,
               count: Callable[[int, int], None] | None = None,
               profile: str | None = None) -> dict[str, Any]:
    """All configurations: RT off/on x idle / ``load`` hogs; ``profile`` overrides the
    config's drive profile for daemon and emulator.

    ``progress(label)`` before each configuration, ``count(done, total)`` after each one
    (e.g. the CLI's progress bar).
    """
    loads = (0, load) if load > 0 else (0,)
    work = keep if keep is not None else Path(tempfile.mkdtemp(prefix="stickslip-bench-"))
    runs = []
    total = len(rt_modes) * len(loads)
    try:
        for rt in rt_modes:
            for n in loads:
                if progress is not None:
                    progress(f"RT {'on' if rt else 'off'}, {n} CPU hogs, {duration:g} s")
                runs.append(run_one(t, duration, rt, n, work, config, profile))
                if count is not None:
                    count(len(runs), total)
    finally:
        if keep is None:
            shutil.rmtree(work, ignore_errors=True)
    target = next((r for r in runs if r["rt"] and r["cpu_hogs"] == load), None)
    verdict = None
    if target is not None:
        lat = target["lateness_us"]
        bus = target["sync_to_last_command_us"]
        verdict = {
            "config": target["config"],
            "p99_lateness_le_50us": lat["p99"] <= 50.0,
            "max_lateness_le_1ms": lat["max"] <= 1000.0,
            "zero_overruns": target["overruns"] == 0,
            "sync_to_command_p99_le_1ms": bus["p99"] <= 1000.0,
        }
    return {"benchmark": "loop", "profile": profile or "config", "transport": t.interface,
            "channel": t.channel,
            "reason": t.reason, "runs": runs, "targets": verdict}
