"""Benchmarks behind ``stickslip bench``: controller tick cost, lockstep speed, bus load."""

from __future__ import annotations

import gc
import math
import statistics
import time
from typing import Any

import numpy as np
from stickslip_fw.core.params import DEFAULT_PERIOD
from stickslip_fw.profiles.registry import DEFAULT_PROFILE

# CAN 2.0A frame at the bit level (ISO 11898-1): bits covered by stuffing are
# SOF 1 + ID 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 8n + CRC 15 = 34 + 8n;
# then CRC delimiter 1 + ACK 2 + EOF 7 + intermission 3 = 13 bits, unstuffed.
_STUFFED_HEADER_BITS = 34
_TRAILER_BITS = 13


def can_frame_bits(dlc: int, worst_case_stuffing: bool = True) -> int:
    """Bits on the wire for a standard-id data frame of ``dlc`` bytes."""
    n = _STUFFED_HEADER_BITS + 8 * dlc
    stuff = (n - 1) // 4 if worst_case_stuffing else 0
    return n + stuff + _TRAILER_BITS


def _percentiles_us(ns: np.ndarray) -> dict[str, float]:
    us = ns / 1000.0
    return {"median": round(float(np.median(us)), 2), "p99": round(float(np.percentile(us, 99)), 2),
            "p99.9": round(float(np.percentile(us, 99.9)), 2), "max": round(float(us.max()), 2),
            "mean": round(float(us.mean()), 2)}


def bench_controller(ticks: int = 20000, warmup: int = 1000, lockstep_runs: int = 3,
                     lockstep_duration: float = 20.0, freeze_gc: bool = True,
                     profile: str = DEFAULT_PROFILE) -> dict[str, Any]:
    """Per-tick cost of one full 6-wheel tick and lockstep speed.

    A tick = encode SYNC, decode 6 feedback frames, 6 controller steps (paper
    default: 2 PID front wheels, 4 traction wheels), encode 6 commands + 6
    telemetry + 1 status. Feedback frames are prebuilt (a drive's work, not
    the controller's). Lockstep speed = simulated seconds per wall second of
    ``stickslip sim wheel`` (one wheel, plant at 1 ms, frames over the
    in-process bus). ``profile`` ``cia402``: TPDO1 in (statusword, position), RPDO1 out, and
    the lockstep run on the CiA 402 drives (booted by SDO first, not timed).
    """
    from stickslip_fw.config import default_config
    from stickslip_fw.node import ControllerNode, WheelSetup

    from stickslip_sim.drives.protocol import drive_protocol
    from stickslip_sim.harness.lockstep import WheelScenario, run_wheel

    cfg = default_config()
    proto = drive_protocol(profile)
    adapter, prof = proto.master(cfg.drives, cfg.loop.period)
    setups = [WheelSetup(n, "velocity" if n in (1, 4) else "traction") for n in range(1, 7)]
    cpr = cfg.drives.counts_per_rev  # [counts/rev]
    node = ControllerNode(setups, adapter, counts_per_rev=cpr, profile=prof)
    total = ticks + warmup
    fb = []
    for k in range(total):
        t = k * 0.01
        row = []
        for n in range(1, 7):
            theta = 1.0 * t + 0.02 * math.sin(2 * math.pi * 3 * t + n)
            count = round(theta / (2 * math.pi) * cpr)
            row.append(proto.feedback_frame(adapter, n, count, k))
        fb.append(row)
    cost = np.zeros(total, dtype=np.int64)
    clock = time.perf_counter_ns
    if freeze_gc:
        gc.collect()
        gc.freeze()
        gc.disable()
    try:
        for k in range(total):
            msgs = fb[k]
            t0 = clock()
            node.start_tick()
            for m in msgs:
                node.handle(m)
            node.finish_tick()
            cost[k] = clock() - t0
    finally:
        if freeze_gc:
            gc.enable()
            gc.unfreeze()
    tick = _percentiles_us(cost[warmup:])
    speeds = []
    for _ in range(lockstep_runs):
        w0 = time.perf_counter()
        run_wheel("traction", WheelScenario(duration=lockstep_duration),
                  profile=profile)
        speeds.append(lockstep_duration / (time.perf_counter() - w0))
    return {
        "benchmark": "controller",
        "profile": profile,
        "tick_us": tick,
        "ticks_measured": ticks,
        "gc_frozen": freeze_gc,
        "frames_per_tick": {"decoded": 6, "encoded": 14},
        "target_median_us": 100.0,
        "meets_median_target": tick["median"] <= 100.0,
        "lockstep": {
            "x_real_time_median": round(statistics.median(speeds), 1),
            "x_real_time_runs": [round(s, 1) for s in speeds],
            "sim_seconds_per_run": lockstep_duration,
            "target_x": 200.0,
            "meets_target": statistics.median(speeds) >= 200.0,
        },
    }


def bench_bus(bitrate: int = 1_000_000, period: float = DEFAULT_PERIOD,
              heartbeat_period: float = 0.1,
              wheels: int = 6, profile: str = DEFAULT_PROFILE) -> dict[str, Any]:
    """CAN bus load of the SYNC protocol of a drive ``profile``, from its DBC's frame lengths.

    Per tick: SYNC, one feedback frame (native DRIVE_FEEDBACK / cia402 TPDO1) and one command
    (DRIVE_COMMAND / RPDO1) per drive, six CTRL_TELEMETRY and CTRL_STATUS; every 10th tick
    CTRL_REJECTS; heartbeats of the drives (and, cia402, of the controller) every
    ``heartbeat_period``; cia402: the periodic SDO read-back of the boot's configuration.
    Boot traffic (NMT, SDO) happens before the loop and is not counted.
    """
    from stickslip_fw.config import default_config
    from stickslip_fw.node import REJECTS_EVERY

    from stickslip_sim.drives.protocol import drive_protocol

    cfg = default_config()
    proto = drive_protocol(profile)
    adapter, prof = proto.master(cfg.drives, cfg.loop.period)
    c = adapter.codec
    nodes = prof.nodes[:wheels]
    hb = period / heartbeat_period
    frames_of = proto.bus_frames
    fb, cmd, beat = frames_of.feedback, frames_of.command, frames_of.heartbeat
    rates = [("SYNC", 1.0)]
    rates += [(f"{fam}_{n}", r) for fam, r in ((fb, 1.0), (cmd, 1.0), ("CTRL_TELEMETRY", 1.0),
                                              (beat, hb)) for n in nodes]
    rates += [("CTRL_STATUS", 1.0), ("CTRL_REJECTS", 1.0 / REJECTS_EVERY)]
    if frames_of.controller_heartbeat is not None:
        rates.append((frames_of.controller_heartbeat, hb))
    if frames_of.readback is not None:  # one drive's request and answer at a time
        req, ans, rate = frames_of.readback
        rates += [(f"{req}_{nodes[0]}", rate), (f"{ans}_{nodes[0]}", rate)]
    per_tick = [(name, c.message(name).length, rate) for name, rate in rates]
    frames = []
    bits_worst = bits_none = 0.0
    for name, dlc, rate in per_tick:
        w, b = can_frame_bits(dlc, True), can_frame_bits(dlc, False)
        bits_worst += w * rate
        bits_none += b * rate
        frames.append({"frame": name, "dlc": dlc, "per_tick": rate, "bits_worst_case": w})
    load_worst = bits_worst / period / bitrate
    load_none = bits_none / period / bitrate
    # the essential control path alone (no telemetry / status / heartbeats)
    ctrl = can_frame_bits(c.message("SYNC").length) + sum(
        can_frame_bits(c.message(f"{fb}_{n}").length)
        + can_frame_bits(c.message(f"{cmd}_{n}").length) for n in nodes)
    return {
        "benchmark": "bus",
        "profile": profile,
        "bitrate": bitrate,
        "period_s": period,
        "wheels": len(nodes),
        "frames_per_second": round(sum(r for _, _, r in per_tick) / period, 1),
        "bits_per_tick_worst_case": round(bits_worst, 1),
        "load_worst_case_stuffing": round(load_worst, 4),
        "load_no_stuffing": round(load_none, 4),
        "load_control_path_only_worst_case": round(ctrl / period / bitrate, 4),
        "target_load": 0.25,
        "meets_target": load_worst <= 0.25,
        "frames": frames,
    }
