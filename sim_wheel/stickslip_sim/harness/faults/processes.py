"""Fault-matrix rows with real processes (udp_multicast in a private network namespace).

Each row starts a driver (``python -m stickslip_sim.harness.faults.processes SCENARIO OUT``)
inside a fresh private network namespace; the driver runs the bus logger, the drive emulator and the
daemon as processes, applies the fault with a signal, and judges from the bus log:

* ``kill``: the daemon is killed with SIGKILL, then a new daemon is started;
* ``emulator``: the emulator is stopped and a new one started;
* ``stop``: the daemon is stopped with SIGSTOP for 2 s, then SIGCONT.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from stickslip_fw.core.params import DEFAULT_PERIOD
from stickslip_fw.wire.frames import MODE_TORQUE

from stickslip_sim.harness.faults.rows import RECOVERY_TICKS, SLEW_STEP, Row

PERIOD = DEFAULT_PERIOD  # the process rows run the daemon with the default [loop] period


def _events(log: Path) -> dict[str, Any]:
    """SYNCs, commands per tick, feedback status from a bus log."""
    from stickslip_fw.buslog.logio import iter_log
    from stickslip_fw.wire.frames import CanAdapter, Command, Feedback, Heartbeat, Sync

    a = CanAdapter()
    out: dict[str, Any] = {"syncs": [], "cmds": [], "fb": [], "hb": [], "frames": 0}
    for m in iter_log(log):
        out["frames"] += 1
        try:
            f = a.from_message(m)
        except Exception:
            continue
        if isinstance(f, Sync):
            out["syncs"].append(m.timestamp)
        elif isinstance(f, Command):
            out["cmds"].append((m.timestamp, f.node, f.torque, f.enable, f.mode))
        elif isinstance(f, Feedback):
            out["fb"].append((m.timestamp, f.node, f.status, f.count))
        elif isinstance(f, Heartbeat):
            out["hb"].append((m.timestamp, f.node, f.state))
    return out


def _first_hold_after(ev: dict[str, Any], t: float) -> float | None:
    """First sign of a drive's watchdog hold after ``t``: feedback status bit 2 or a
    TIMEOUT_HOLD heartbeat (heartbeats go on without SYNCs; they come every 100 ms)."""
    holds = [ts for ts, _n, st, _c in ev["fb"] if ts > t and st & 4]
    holds += [ts for ts, _n, state in ev["hb"] if ts > t and state == 128]
    return min(holds) if holds else None


def _max_step(ev: dict[str, Any], t_from: float, ticks: int = RECOVERY_TICKS,
              from_last: bool = True) -> float:
    """Largest per-drive command torque step in the first ``ticks`` enabled commands after
    ``t_from``, counting from the last command before it."""
    step = 0.0
    for n in range(1, 7):
        # enabled commands; a HOLD command is torque 0 (the safe action)
        seq = [(ts, tq if mode == MODE_TORQUE else 0.0) for ts, nd, tq, en, mode in ev["cmds"]
               if nd == n and en]
        before = [tq for ts, tq in seq if ts < t_from]
        after = [tq for ts, tq in seq if ts >= t_from][:ticks]
        chain = ([before[-1]] if before and from_last else []) + after
        for x, y in itertools.pairwise(chain):
            step = max(step, abs(y - x))
    return round(step, 4)


def _resume_after_gap(syncs: list[float], t_fault: float, t_back: float) -> float:
    """[s] the first SYNC after the longest gap between SYNCs that ends by ``t_back`` + 0.1 s
    (the stall), or ``t_back`` if there is none: after SIGCONT the daemon may run before the
    process that sent the signal reads its clock."""
    s = [t for t in syncs if t_fault - 0.1 <= t <= t_back + 0.1]
    if len(s) < 2:
        return t_back
    gap, end = max((b - a, b) for a, b in itertools.pairwise(s))
    return end if gap > 2 * PERIOD else t_back


def _wheel_travel(ev: dict[str, Any], t0: float, t1: float) -> float:
    """Largest |count change| of a drive between t0 and t1 [rad]."""
    import math

    from stickslip_fw.core.encoder import COUNTS_PER_REV  # the scenarios' default config

    worst = 0.0
    for n in range(1, 7):
        c = [cnt for ts, nd, _st, cnt in ev["fb"] if nd == n and t0 <= ts <= t1]
        if len(c) >= 2:
            worst = max(worst, abs(c[-1] - c[0]) * 2 * math.pi / COUNTS_PER_REV)
    return round(worst, 4)


def _wait_ticking(channel: str, daemon: Any, ticks: int = 100,
                  timeout: float = 60.0) -> float | None:
    """Block until ``ticks`` SYNC periods of the daemon's commands (6 drives each) are seen on
    the udp_multicast ``channel``; the wait [s], or None if the daemon exited or ``timeout``
    passed first."""
    from stickslip_fw.wire.frames import CanAdapter

    from stickslip_sim.harness.launch import Transport, wait_for_frames

    ids = {fc.frame_id for fc in CanAdapter().command.values()}
    try:
        return round(wait_for_frames(Transport("udp_multicast", channel, "the row's namespace"),
                                     daemon, ids,
                                     count=6 * ticks, timeout=timeout, what="commands"), 3)
    except RuntimeError:
        return None


def drive(scenario: str, out: Path) -> dict[str, Any]:
    """Run one scenario (inside a private namespace); the row result."""
    from stickslip_fw.runtime.bus import DEFAULT_UDP_CHANNEL as UDP_CHANNEL

    from stickslip_sim.harness.launch import Child, daemon_cmd, emulator_cmd, logger_cmd

    bus = {"interface": "udp_multicast", "channel": UDP_CHANNEL}
    log = out / "bus.blf"
    logger = Child("log", logger_cmd(log, **bus, force=True), out)
    emu = Child("emulate", emulator_cmd(**bus, rt_priority=70), out)
    kids = [logger, emu]
    time.sleep(1.0)
    res: dict[str, Any] = {}
    try:
        d1 = Child("run1", daemon_cmd(**bus, duration=5, stats_json=out / "run1.json",
                                      force=True), out)
        kids.append(d1)
        # the fault lands on a ticking daemon: 1 s of its commands seen on the bus (start-up,
        # imports and mlockall take 1-2 s idle and far longer on a loaded host)
        res["ticking_after_s"] = _wait_ticking(UDP_CHANNEL, d1)
        t_fault = time.time()
        if scenario == "kill":
            d1.signal(signal.SIGKILL)
            d1.wait()
            time.sleep(0.5)
            t_back = time.time()
            d2 = Child("run2", daemon_cmd(**bus, duration=1.5, stats_json=out / "run2.json",
                                          force=True), out)
            kids.append(d2)
            rc = d2.wait(30)
            res["rc"] = rc
        elif scenario == "second":
            d2 = Child("run2", daemon_cmd(**bus, duration=1.0, stats_json=out / "run2.json",
                                          force=True, no_rt=True), out)
            kids.append(d2)
            res["rc2"] = d2.wait(30)
            t_back = time.time()
            res["rc"] = d1.wait(30)
        elif scenario == "emulator":
            emu.signal(signal.SIGTERM)
            emu.wait()
            time.sleep(0.5)
            t_back = time.time()
            emu2 = Child("emulate2", emulator_cmd(**bus, rt_priority=70), out)
            kids.append(emu2)
            res["rc"] = d1.wait(30)
        else:  # stop
            os.kill(d1.proc.pid, signal.SIGSTOP)
            time.sleep(2.0)
            os.kill(d1.proc.pid, signal.SIGCONT)
            t_back = time.time()
            res["rc"] = d1.wait(30)
        time.sleep(0.3)
    finally:
        for c in kids:
            if c.alive():
                c.signal(signal.SIGTERM)
        for c in kids:
            c.wait(10)
    ev = _events(log)
    t_last_cmd = max((ts for ts, *_ in ev["cmds"] if ts < t_fault + 0.5 and ts <= t_back),
                     default=0)
    hold = _first_hold_after(ev, t_fault)
    if scenario == "second":  # amplification: feedback frames per SYNC while both ran
        n_sync = sum(1 for ts in ev["syncs"] if t_fault <= ts <= t_back)
        n_fb = sum(1 for ts, *_ in ev["fb"] if t_fault <= ts <= t_back)
        res["answers_per_sync"] = round(n_fb / n_sync, 2) if n_sync else None
    if scenario == "emulator":  # recovery starts when the new drives answer
        t_back = min((ts for ts, *_ in ev["fb"] if ts > t_back), default=t_back)
    if scenario == "stop":  # the daemon's own resume: it may run ticks before we read a clock
        t_back = _resume_after_gap(ev["syncs"], t_fault, t_back)
    res.update({
        "t_fault": t_fault, "t_back": t_back, "frames_logged": ev["frames"],
        "hold_after_s": None if hold is None else round(hold - t_fault, 4),
        # after SIGKILL the drives held; the new daemon starts afresh: its own steps count
        "max_step": _max_step(ev, t_back, from_last=scenario != "kill"),
        "travel_rad": _wheel_travel(ev, t_fault + 0.1, t_back),
        "t_last_cmd": t_last_cmd,
    })
    for name in ("run1.json", "run2.json"):
        p = out / name
        if p.exists():
            res[name[:-5]] = json.loads(p.read_text())
    return res


def _row(scenario: str, name: str, expected: str) -> Row:
    def run(scale: float) -> dict[str, Any]:
        from stickslip_fw.runtime.netns import can_make_netns, enter_private_netns_cmd

        if not can_make_netns():
            return {"pass": True, "skipped": True, "observed": "skipped: no private network "
                    "namespace can be made here", "figures": {}, "rejected": {}}
        import tempfile

        with tempfile.TemporaryDirectory(prefix=f"faults-{scenario}-") as d:
            cmd = enter_private_netns_cmd(
                [sys.executable, "-m", "stickslip_sim.harness.faults.processes", scenario, d])
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
            if p.returncode != 0:
                return {"pass": False, "observed": f"driver failed: {p.stderr[-300:]}",
                        "figures": {}, "rejected": {}}
            r = json.loads((Path(d) / "result.json").read_text())
        return judge(scenario, r)

    return Row(name, "process", expected, run)


def judge(scenario: str, r: dict[str, Any]) -> dict[str, Any]:
    bad = []
    figs = {"ticks_to_detect": None, "ticks_to_safe": None,
            "max_torque_step_recovery": r["max_step"], "slip_during_fault_m": None,
            "watchdog_trips": None, "frames_lost": None, "wheel_travel_rad": r["travel_rad"]}
    hold = r["hold_after_s"]
    if "ticking_after_s" in r and r["ticking_after_s"] is None:
        bad.append("the daemon was not ticking before the fault (no 1 s of commands in 60 s)")
    if scenario in ("kill", "stop"):
        figs["ticks_to_safe"] = None if hold is None else round(hold / PERIOD)
        # the hold is seen in the next TIMEOUT_HOLD heartbeat (every 0.1 s) at the latest
        if hold is None or hold > 0.05 + 0.1 + 2 * PERIOD:
            bad.append(f"drives held after {hold} s (command_timeout 0.05 s + heartbeat)")
        if r["travel_rad"] > 0.05:
            bad.append(f"a wheel moved {r['travel_rad']} rad while held")
        if r.get("rc") != 0:
            bad.append(f"daemon exit {r.get('rc')}")
        if r["max_step"] > (3.31 if scenario == "kill" else SLEW_STEP):
            bad.append(f"torque step {r['max_step']} Nm on recovery")
        if scenario == "stop":
            run1 = r.get("run1", {})
            if not run1.get("gaps"):
                bad.append("gap not detected")
            obs = (f"drives held {hold} s after SIGSTOP; after SIGCONT gap detected "
                   f"({run1.get('skipped')} deadlines skipped), resume step {r['max_step']} Nm")
        else:
            run2 = r.get("run2", {})
            obs = (f"drives held {hold} s after SIGKILL, wheels moved <= {r['travel_rad']} rad; "
                   f"the new daemon ran {run2.get('ticks')} ticks, first step {r['max_step']} "
                   "Nm (start-up from 0)")
            if run2.get("ticks", 0) < 100:
                bad.append("the restarted daemon did not run")
    elif scenario == "second":
        run1 = r.get("run1", {})
        rej = run1.get("rejected", {})
        n = rej.get("foreign_sync", 0) + rej.get("foreign_command", 0)
        figs["ticks_to_detect"] = 1 if n else None
        # the shipped [integrity] (safe_stop): both runs fail, the cause named
        if r.get("rc") != 1 or r.get("rc2") != 1:
            bad.append(f"daemon exits {r.get('rc')} and {r.get('rc2')}, not 1 and 1")
        if not any("another controller" in p for p in run1.get("problems", [])):
            bad.append("the second controller not named in the first daemon's problems")
        if not run1.get("safe_stop"):
            bad.append("no safe stop (default policy)")
        if n < 50:
            bad.append(f"only {n} foreign SYNC/DRIVE_COMMAND frames detected")
        ans = r.get("answers_per_sync")
        if ans is not None and ans > 6.5:
            bad.append(f"drives answered {ans} frames per SYNC")
        obs = (f"first daemon detected {rej.get('foreign_sync', 0)} foreign SYNCs and "
               f"{rej.get('foreign_command', 0)} foreign commands, safe stop latched, ran "
               f"{run1.get('ticks')} ticks; exits {r.get('rc')} and {r.get('rc2')}; feedback "
               f"frames per SYNC during the overlap: {ans}")
    else:
        run1 = r.get("run1", {})
        safe = sum(run1.get("safe_ticks", {}).values())
        figs["ticks_to_detect"] = 1 if sum(run1.get("stale_ticks", {}).values()) else None
        if r.get("rc") != 0:
            bad.append(f"daemon exit {r.get('rc')}")
        if not safe:
            bad.append("no wheel went to its safe action while the drives were gone")
        if r["max_step"] > SLEW_STEP:
            bad.append(f"torque step {r['max_step']} Nm on recovery")
        obs = (f"daemon ran on ({run1.get('ticks')} ticks), {safe} safe wheel-ticks while the "
               f"emulator was down, recovery step {r['max_step']} Nm")
    return {"pass": not bad, "observed": obs + ("; FAILED: " + "; ".join(bad) if bad else ""),
            "figures": figs, "rejected": {}}


def process_rows(workdir: Path) -> list[Row]:
    return [
        _row("kill", "daemon killed with SIGKILL, then restarted (processes)",
             "drives hold within command_timeout (seen by the next heartbeat), wheels do not "
             "roll; the new "
             "daemon takes over (start-up step <= PID first output 3.3 Nm)"),
        _row("second", "a second daemon on the bus for 1 s (processes)",
             "the first daemon detects the foreign SYNCs and commands and latches the safe "
             "stop (the shipped policy); both runs fail (exit 1, the second controller "
             "named); the drives answer at most one SYNC per quarter period (6 frames per "
             "SYNC, no amplification)"),
        _row("emulator", "emulator restarted (processes)",
             "every wheel stale, safe action after stale_limit; the daemon runs on and "
             "recovers without a torque jump when the drives answer again"),
        _row("stop", "daemon stall 2 s with SIGSTOP/SIGCONT (processes)",
             "drives hold (watchdog); after SIGCONT the gap is detected and the torque "
             "resumes without a jump"),
    ]


if __name__ == "__main__":  # the driver, inside a private network namespace
    scen, outdir = sys.argv[1], Path(sys.argv[2])
    result = drive(scen, outdir)
    (outdir / "result.json").write_text(json.dumps(result, default=str))
