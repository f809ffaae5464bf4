"""``stickslip soak``: daemon + emulator + logger for a long run, beside a bare reference loop.

Lateness on a shared VM is dominated by the machine, so the soak runs, in the same run and
with the same real-time settings as the daemon (SCHED_FIFO priority, CPU affinity, mlockall,
the same period and spin), a bare cyclictest-like loop that does nothing but sleep to its
absolute deadline and spin (:func:`reference_loop`, half a period out of phase with the
daemon, so they never compete for the same instant). The daemon's lateness percentiles are
reported as a ratio to the reference loop's: that ratio says what the daemon adds.

Reported: RSS per process (after warm-up, at the end, growth), overruns and lateness
percentiles per minute (from CTRL_STATUS in the bus log), frames sent against frames logged,
kernel receive drops on the bus port, drive watchdog trips (feedback status bit 2) with the
SYNC gap before each and whether the reference loop stalled at the same time (then the
machine, not the controller, caused it).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from stickslip_sim.harness.launch import (
    Child,
    Transport,
    cpu_hogs,
    daemon_cmd,
    emulator_cmd,
    logger_cmd,
    stop_all,
)

__all__ = ["reference_loop", "soak"]

UDP_PORT = 43113


def _pct(a: np.ndarray) -> dict[str, float]:
    if a.size == 0:
        return {"median": 0.0, "p99": 0.0, "p99.9": 0.0, "max": 0.0, "n": 0}
    return {"median": round(float(np.median(a)), 1), "p99": round(float(np.percentile(a, 99)), 1),
            "p99.9": round(float(np.percentile(a, 99.9)), 1), "max": round(float(a.max()), 1),
            "n": int(a.size)}


# ------------------------------------------------------------------------- reference loop


def reference_loop(out: str, duration: float, period: float, spin_us: int, priority: int,
                   cpus: list[int], mlock: bool, phase: float, interface: str | None = None,
                   channel: str | None = None, warmup: float = 0.0) -> None:
    """The bare loop: sleep to ``t0 + phase + k * period`` then spin; record the lateness.

    Same RT set-up as the daemon (stickslip_fw.runtime.rt.apply_rt). ``t0`` is the arrival of
    the daemon's first SYNC (heard on ``interface``/``channel``, receive only; the bus is
    closed before the loop starts), so the two loops share the CPU half a period apart and
    never compete for the same instant. Writes JSON to ``out``: overall and per-minute
    lateness [us], and the wall times of stalls > 5 ms.
    """
    import gc

    from stickslip_fw.runtime.rt import RtConfig, apply_rt
    from stickslip_fw.runtime.scheduler import PeriodicScheduler
    from stickslip_fw.runtime.stop import install_stop_handlers

    stop = [False]
    install_stop_handlers(lambda _name: stop.__setitem__(0, True))
    rep = apply_rt(RtConfig(priority=priority, cpus=tuple(cpus), mlockall=mlock,
                            gc_freeze=False))
    gc.collect()
    gc.freeze()
    gc.disable()
    period_ns = round(period * 1e9)
    t_first = time.monotonic_ns()
    if interface is not None:
        from stickslip_fw.runtime.bus import open_bus

        bus = open_bus(interface, channel)
        try:
            end = time.monotonic() + 30.0
            while time.monotonic() < end and not stop[0]:
                m = bus.recv(0.5)
                if m is not None and m.arbitration_id == 0x080 and len(m.data) == 1:
                    break
        finally:
            t_first = time.monotonic_ns()
            bus.shutdown()
    n = int(duration / period) + 10
    late = np.zeros(n, dtype=np.int64)  # as the daemon's: lateness within the period
    total = np.zeros(n, dtype=np.int64)  # including skipped periods (a stall)
    wall = np.zeros(n, dtype=np.float64)
    sched = PeriodicScheduler(period_ns, spin_ns=spin_us * 1000)
    # the daemon's deadlines are ~ t_first - its SYNC latency; ours are half a period later
    start = t_first + round(phase * 1e9)
    while start < time.monotonic_ns() + period_ns:
        start += period_ns
    sched.start(start)
    k = 0
    while not stop[0] and k < n:
        tick = sched.wait_next()
        late[k] = tick.lateness_ns
        total[k] = tick.lateness_ns + tick.skipped * period_ns
        wall[k] = time.time()
        k += 1
    late_us = late[:k] / 1e3
    minutes = {}
    if k:
        m_idx = ((wall[:k] - wall[0]) // 60).astype(int)
        for m in sorted(set(m_idx.tolist())):
            minutes[str(m)] = _pct(late_us[m_idx == m])
    tot_us = total[:k] / 1e3
    stalls = [[float(wall[i]), float(tot_us[i])] for i in np.nonzero(tot_us > 5000)[0]]
    w0 = int(warmup / period)
    Path(out).write_text(json.dumps({
        "ticks": k, "overruns": sched.overruns, "skipped": sched.skipped,
        "lateness_us": _pct(late_us), "lateness_after_warmup_us": _pct(late_us[w0:]),
        "per_minute": minutes, "stalls": stalls,
        "rt": {s.name: s.applied for s in rep.steps if s.requested},
    }))


def start_reference(t: Transport, cfg: Any, duration: float, rt: bool, out: Path,
                    warmup: float = 0.0) -> subprocess.Popen[bytes]:
    """The reference loop as a process with the daemon's RT settings (see reference_loop).

    Start it before the daemon: it waits for the daemon's first SYNC to set its phase."""
    r = cfg.rt
    code = ("import sys, json; from stickslip_sim.harness.soak import reference_loop; "
            "a = json.loads(sys.argv[1]); reference_loop(**a)")
    args = {"out": str(out), "duration": duration, "period": cfg.loop.period,
            "spin_us": cfg.loop.spin_us, "priority": r.priority if rt else 0,
            "cpus": list(r.cpus) if rt else [], "mlock": bool(r.mlockall and rt),
            "phase": cfg.loop.period / 2, "interface": t.interface, "channel": t.channel,
            "warmup": warmup}
    return subprocess.Popen([sys.executable, "-c", code, json.dumps(args)],
                            start_new_session=True)


def stop_reference(p: subprocess.Popen[bytes], out: Path) -> dict[str, Any]:
    """SIGTERM the reference loop (it writes its JSON on the way out); its results."""
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
    try:
        p.wait(20)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
    result: dict[str, Any] = json.loads(out.read_text())
    return result


# ------------------------------------------------------------------------- helpers


def _rss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _analyse_log(log_path: Path, t_start: float, warmup: float = 0.0) -> dict[str, Any]:
    """Per-minute lateness/overruns from CTRL_STATUS; SYNC gaps; drive watchdog trips."""
    from stickslip_fw.buslog.logio import iter_log
    from stickslip_fw.wire.frames import CanAdapter

    a = CanAdapter()
    st_id, sync_id = a.status.frame_id, a.sync.frame_id
    fb_ids = {fc.frame_id: n for n, fc in a.feedback.items()}
    lat: list[tuple[float, int, int]] = []
    syncs: list[float] = []
    trips: list[dict[str, Any]] = []
    in_hold: dict[int, bool] = {}
    frames = 0
    first_sync = None
    for m in iter_log(log_path):
        frames += 1
        fid = m.arbitration_id
        if fid == st_id and len(m.data) == a.status.length:
            la, _c, ov, _d, _ctr = a.status.unpack(m.data)
            lat.append((m.timestamp, la, ov))
        elif fid == sync_id and len(m.data) == 1:
            syncs.append(m.timestamp)
            if first_sync is None:
                first_sync = m.timestamp
        elif fid in fb_ids and len(m.data) == 8:
            n = fb_ids[fid]
            status = a.feedback[n].unpack(m.data)[2]
            hold = bool(status & 4)
            # the first 20 SYNCs: the drives come out of their start-up watchdog
            if hold and not in_hold.get(n) and first_sync is not None and len(syncs) > 20:
                t = m.timestamp
                recent = [s for s in syncs if t - 0.2 <= s <= t]
                gaps = np.diff(recent) if len(recent) > 1 else np.array([0.0])
                trips.append({"t": t, "drive": n, "max_sync_gap_ms": round(float(gaps.max()) *
                                                                            1e3, 2)})
            in_hold[n] = hold
    minutes: dict[str, Any] = {}
    if lat:
        t0 = lat[0][0]
        arr = np.array([(t, la, ov) for t, la, ov in lat])
        idx = ((arr[:, 0] - t0) // 60).astype(int)
        prev_ov = 0.0
        for mi in sorted(set(idx.tolist())):
            sel = arr[idx == mi]
            ov_end = float(sel[-1, 2])
            minutes[str(mi)] = {"lateness_us": _pct(sel[:, 1]),
                                "overruns": int((ov_end - prev_ov) % 65536)}
            prev_ov = ov_end
    gaps = np.diff(np.array(syncs)) * 1e3 if len(syncs) > 1 else np.array([0.0])
    after = np.array([la for t, la, _ in lat if lat and t - lat[0][0] >= warmup], dtype=float)
    return {"frames_logged": frames, "lateness_after_warmup_us": _pct(after),
            "per_minute": minutes, "watchdog_trips": trips,
            "sync_gap_ms": _pct(gaps), "syncs_logged": len(syncs)}


# ------------------------------------------------------------------------- the soak


def rig_cpus(loop_cpus: tuple[int, ...] | list[int]) -> list[int]:
    """The CPUs for the rig's other processes (emulator, logger): every CPU this process may
    use except the control loop's; [] if that leaves none (or the loop is not pinned)."""
    if not loop_cpus:
        return []
    return [c for c in sorted(os.sched_getaffinity(0)) if c not in set(loop_cpus)]


def soak(t: Transport, duration: float, workdir: Path, *, config: Path | None = None,
         rt: bool = True, load: int = 0, warmup: float = 30.0, emu_priority: int = 70,
         isolate: bool = True, progress: Any = None) -> dict[str, Any]:
    """Run the soak; see ``stickslip soak --help``.

    ``isolate``: with RT settings, start the emulator and the logger on the CPUs other than
    the daemon's (``taskset``), so the daemon's CPU holds only the daemon and the reference
    loop, as on a robot whose drives are other hardware. Off, they go where the kernel puts
    them (the emulator's SCHED_FIFO 70 threads then share the daemon's CPU at times)."""
    from stickslip_fw.config import default_config, load_config

    cfg = load_config(config) if config is not None else default_config()
    others = rig_cpus(cfg.rt.cpus) if (rt and isolate) else []
    taskset = shutil.which("taskset") if others else None
    prefix = ["taskset", "-c", ",".join(map(str, others))] if taskset else None
    workdir.mkdir(parents=True, exist_ok=True)
    bus = {"interface": t.interface, "channel": t.channel, "config": config}
    log_path = workdir / "soak.blf"
    run_json, emu_json, ref_json = (workdir / "run.json", workdir / "emulate.json",
                                    workdir / "reference.json")
    from stickslip_fw.buslog.record import udp_drops

    drops0 = udp_drops(port=UDP_PORT) or 0
    hogs = cpu_hogs(load)
    children: list[Child] = []
    ref: subprocess.Popen[bytes] | None = None
    rss: dict[str, list[tuple[float, int | None]]] = {}
    try:
        logger = Child("log", logger_cmd(log_path, **bus, force=True), workdir, prefix=prefix)
        emu = Child("emulate", emulator_cmd(**bus, stats_json=emu_json, force=True,
                                            rt_priority=emu_priority if rt else 0),
                    workdir, prefix=prefix)
        children += [logger, emu]
        time.sleep(1.0)
        placed = {c.name: sorted(os.sched_getaffinity(c.proc.pid)) for c in (logger, emu)
                  if c.alive()}
        ref = start_reference(t, cfg, duration, rt, ref_json, warmup)
        daemon = Child("run", daemon_cmd(**bus, duration=duration, stats_json=run_json,
                                         force=True, no_rt=not rt), workdir)
        children.append(daemon)
        procs = {"daemon": daemon.proc.pid, "emulator": emu.proc.pid,
                 "logger": logger.proc.pid, "reference": ref.pid}
        t0 = time.monotonic()
        t_wall0 = time.time()
        next_sample = 0.0
        while daemon.alive() and time.monotonic() - t0 < duration + 60:
            el = time.monotonic() - t0
            if el >= next_sample:
                for name, pid in procs.items():
                    rss.setdefault(name, []).append((round(el, 1), _rss_kb(pid)))
                next_sample += 5.0
                if progress is not None:
                    progress(el)
            time.sleep(0.5)
        rc = daemon.wait()
        ref.send_signal(signal.SIGTERM)  # same window as the daemon (it stops by itself too)
        ref.wait(20)
        if rc != 0:
            raise RuntimeError(f"daemon exited {rc}: {daemon.stderr_tail()}")
        time.sleep(0.5)
        for c in (emu, logger):
            if c.stop() != 0:
                raise RuntimeError(f"{c.name} failed: {c.stderr_tail()}")
        drops1 = udp_drops(port=UDP_PORT) or 0
    finally:
        for c in children:
            if c.alive():
                c.proc.kill()
                c.wait()
        if ref is not None and ref.poll() is None:
            ref.kill()
            ref.wait()
        stop_all(hogs)
    d = json.loads(run_json.read_text())
    e = json.loads(emu_json.read_text())
    refd = json.loads(ref_json.read_text())
    logd = _analyse_log(log_path, t_wall0, warmup)

    def rss_report(samples: list[tuple[float, int | None]]) -> dict[str, Any]:
        vals = [(t, v) for t, v in samples if v is not None]
        after = [v for t, v in vals if t >= warmup]
        if not after:
            return {"after_warmup_kb": None, "end_kb": None, "growth_kb": None}
        return {"after_warmup_kb": after[0], "end_kb": after[-1], "growth_kb": after[-1] - after[0],
                "max_kb": max(after)}

    # a watchdog trip is the machine's doing if the bare reference loop stalled then too
    stalls = refd.get("stalls", [])
    for tr in logd["watchdog_trips"]:
        near = [s for s in stalls if abs(s[0] - tr["t"]) <= 0.3]
        tr["reference_loop_stall_us"] = max((s[1] for s in near), default=0.0)
        tr["cause"] = "machine (the reference loop stalled too)" if near else "controller"
    ctrl_trips = sum(1 for tr in logd["watchdog_trips"] if tr["cause"] == "controller")
    dl, rl = logd["lateness_after_warmup_us"], refd["lateness_after_warmup_us"]

    def ratio(a: float, b: float) -> float | None:
        return round(a / b, 3) if b > 0 else None

    per_minute = {}
    for m, v in logd["per_minute"].items():
        per_minute[m] = {"daemon_lateness_us": v["lateness_us"], "overruns": v["overruns"],
                         "reference_lateness_us": refd["per_minute"].get(m)}
    sent = d["frames_sent"] + e["frames_sent"]
    return {
        "soak": {"duration_s": duration, "transport": t.interface, "rt": rt, "cpu_hogs": load,
                 "warmup_s": warmup, "workdir": str(workdir),
                 "daemon_cpus": list(cfg.rt.cpus) if rt else [],
                 "cpus_allowed": {"emulator": placed.get("emulate"), "logger": placed.get("log")}},
        "rss": {name: rss_report(v) for name, v in rss.items()},
        "daemon": {"ticks": d["ticks"], "overruns": d["overruns"], "skipped": d["skipped"],
                   "lateness_us": d["lateness_us"], "lateness_after_warmup_us": dl,
                   "compute_us": d["compute_us"], "rt": d.get("rt"),
                   "stale_ticks": d["stale_ticks"], "rejected": {k: v for k, v in
                                                                 d["rejected"].items() if v}},
        "reference_loop": {"ticks": refd["ticks"], "overruns": refd["overruns"],
                           "lateness_us": refd["lateness_us"], "lateness_after_warmup_us": rl,
                           "rt": refd.get("rt"), "stalls_over_5ms":
                           len(stalls)},
        # after warm-up, both: CTRL_STATUS lateness (1 us resolution) vs the reference loop
        "ratio_daemon_to_reference": {"p99.9": ratio(dl["p99.9"], rl["p99.9"]),
                                      "max": ratio(dl["max"], rl["max"])},
        "per_minute": per_minute,
        "frames": {"sent": sent, "logged": logd["frames_logged"],
                   "lost": sent - logd["frames_logged"]},
        "kernel_receive_drops": drops1 - drops0,
        "sync_gap_ms": logd["sync_gap_ms"],
        "watchdog_trips": {"total": len(logd["watchdog_trips"]), "caused_by_controller":
                           ctrl_trips, "episodes": logd["watchdog_trips"]},
        "emulator": {"syncs_answered": e["syncs_answered"], "catch_ups": e["catch_ups"],
                     "max_steps_behind": e["max_steps_behind"]},
    }


def _main_pid() -> int:  # pragma: no cover - debugging aid
    return os.getpid()
