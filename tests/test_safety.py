"""Safety behaviours with real processes: the daemon and the emulator as separate OS processes
on udp_multicast inside a private network namespace that the test creates (``unshare -n`` as
root, ``unshare -rn`` unprivileged; lo up, 224.0.0.0/4 routed to lo), watched by a logger in the
driver process.

Scenarios (one driver run each, see ``DRIVER``):

* ``SIGTERM`` / ``SIGINT`` to the daemon: zero torque + disable to all six drives, trace
  flushed, exit 0;
* stale feedback: the emulator stops answering for one drive (``--silence``), that wheel goes to
  its safe action (HOLD, ``flag_safe``) after ``stale_limit`` and recovers when feedback returns;
* junk on the bus (error frames, malformed frames, unknown and extended ids): counted, the loop
  keeps its period, no crash;
* SIGKILL of the daemon: the emulator's command timeout engages within ``command_timeout`` +
  one tick (feedback status bit 2, heartbeat TIMEOUT_HOLD) and the wheels do not roll.

The exact per-tick logic of each behaviour is unit-tested on a fake clock in test_daemon.py;
these tests show the same behaviour across processes, on the wall clock.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest
from hil_env import HostLoad, timing_claim
from stickslip_fw.runtime.netns import can_make_netns, enter_private_netns_cmd


def no_private_netns() -> str | None:
    """Why these tests cannot run here, or None.

    The same namespace trick as the HIL tests (stickslip_fw.runtime.netns): ``unshare -n`` as root,
    ``unshare -rn`` (a user namespace too) for anyone else where the kernel allows unprivileged
    user namespaces; can_make_netns() tries exactly the command :func:`drive` then runs. Being
    root is not a condition.
    """
    if can_make_netns():
        return None
    return ("cannot create a private network namespace for udp_multicast here (needs unshare "
            "and ip, and root or unprivileged user namespaces)")


# The signal tests assert only what host timing cannot change and run in `make test`; the
# others judge periods and windows on the wall clock and run in `make hil` (marked hil).
pytestmark = [
    pytest.mark.skipif(no_private_netns() is not None, reason=str(no_private_netns())),
]

PERIOD = 0.01
STALE_LIMIT = 0.05
COMMAND_TIMEOUT = 0.05
HEARTBEAT = 0.1

CONFIG = f"""
[bus]
interface = "udp_multicast"
[loop]
period = {PERIOD}
stale_limit = {STALE_LIMIT}
[emulator]
command_timeout = {COMMAND_TIMEOUT}
heartbeat_period = {HEARTBEAT}
[traction]
variant = "literal"
k_i = 4.0
alpha_max = 1.0
[velocity]
kp = 3.0
ki = 30.0
"""

DRIVER = textwrap.dedent(
    r'''
    import json, os, signal, subprocess, sys, threading, time
    import can
    from stickslip_fw.runtime.bus import in_private_netns, open_bus
    from stickslip_fw.wire.frames import CanAdapter, Sync

    scenario, work = sys.argv[1], sys.argv[2]
    assert in_private_netns(), "driver must run in a private network namespace"
    cfg = os.path.join(work, "robot.toml")
    A = CanAdapter()
    SYNC_ID = A.sync.frame_id

    class Logger(threading.Thread):
        def __init__(self):
            super().__init__(daemon=True)
            self.bus = open_bus("udp_multicast", None)
            # (receive time, message); udp_multicast stamps frames with the kernel's receive
            # time (CLOCK_REALTIME, SO_TIMESTAMPNS), so this thread's own scheduling does
            # not blur the intervals the test measures
            self.frames = []
            self.halt = False
        def run(self):
            while not self.halt:
                m = self.bus.recv(0.05)
                if m is not None:
                    self.frames.append((m.timestamp, m))
        def count(self, fid):
            return sum(1 for _, m in self.frames if m.arbitration_id == fid)
        def close(self):
            self.halt = True
            self.join(2)
            self.bus.shutdown()

    def start(mod, *args):
        if mod == "cmd_emulate":  # SCHED_FIFO: prompt answers even when the machine is busy
            args = ("--rt-priority", "70", *args)
        return subprocess.Popen(
            [sys.executable, "-m", "stickslip_cli", mod.removeprefix("cmd_"), "--config", cfg,
             *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def wait_for(pred, timeout, what):
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise SystemExit(f"timeout waiting for {what}")
            time.sleep(0.005)

    def finish(p, sig=signal.SIGTERM):
        if p.poll() is None:
            p.send_signal(sig)
        out, err = p.communicate(timeout=15)
        try:
            summary = json.loads(out)
        except ValueError:
            summary = None
        return {"rc": p.returncode, "summary": summary, "stderr": err[-3000:]}

    def decoded(frames, t_from=float("-inf")):
        out = []
        for t, m in frames:
            if t < t_from:
                continue
            try:
                f = A.from_message(m)
            except Exception:
                continue
            d = {k: getattr(f, k) for k in f.__slots__}
            d["type"] = type(f).__name__
            d["t"] = t
            out.append(d)
        return out

    log = Logger()
    log.start()
    hb1 = A.heartbeat[1].frame_id
    res = {"scenario": scenario}

    if scenario in ("SIGTERM", "SIGINT"):
        emu = start("cmd_emulate")
        wait_for(lambda: log.count(hb1) >= 1, 20, "emulator heartbeats")
        trace = os.path.join(work, "trace.csv")
        run = start("cmd_run", "--trace", trace)  # with the [rt] settings when permitted
        wait_for(lambda: log.count(SYNC_ID) >= 30, 20, "30 SYNCs from the daemon")
        t_sig = time.time()
        res["daemon"] = finish(run, getattr(signal, scenario))
        time.sleep(0.15)
        res["emulator"] = finish(emu)
        res["t_sig"] = t_sig
        res["after"] = decoded(log.frames, t_sig)
        with open(trace) as f:
            res["trace"] = f.read()

    elif scenario == "stale":
        run = start("cmd_run", "--no-rt")
        wait_for(lambda: log.count(SYNC_ID) >= 5, 20, "SYNCs from the daemon")
        emu = start("cmd_emulate", "--silence", "3@0.6-1.0")
        wait_for(lambda: log.count(hb1) >= 1, 20, "emulator heartbeats")
        time.sleep(1.5)
        res["emulator"] = finish(emu)
        res["daemon"] = finish(run)
        res["frames"] = decoded(log.frames)

    elif scenario == "junk":
        emu = start("cmd_emulate")
        wait_for(lambda: log.count(hb1) >= 1, 20, "emulator heartbeats")
        run = start("cmd_run")  # with the [rt] settings when permitted
        wait_for(lambda: log.count(SYNC_ID) >= 20, 20, "SYNCs from the daemon")
        inj = open_bus("udp_multicast", None)
        fb4 = A.feedback[4].frame_id
        n = 20
        t_junk = time.time()
        for _ in range(n):
            for m in (
                can.Message(arbitration_id=0, is_error_frame=True, data=bytes(8), check=False),
                can.Message(arbitration_id=fb4, data=b"\x01\x02\x03", is_extended_id=False),
                can.Message(arbitration_id=0x123, data=b"\x00", is_extended_id=False),
                can.Message(arbitration_id=0x1ABCDEF, data=b"\x00", is_extended_id=True),
                can.Message(arbitration_id=A.tune_req.frame_id, data=bytes(3),
                            is_extended_id=False),
            ):
                inj.send(m)
            time.sleep(0.007)
        t_end = time.time()
        time.sleep(0.2)
        inj.shutdown()
        res["daemon"] = finish(run)
        res["emulator"] = finish(emu)
        res["injected"] = n
        res["sync_times"] = [t for t, m in log.frames if m.arbitration_id == SYNC_ID
                             and t_junk - 0.1 <= t <= t_end + 0.1]

    elif scenario == "SIGKILL":
        emu = start("cmd_emulate")
        wait_for(lambda: log.count(hb1) >= 1, 20, "emulator heartbeats")
        run = start("cmd_run", "--no-rt")
        wait_for(lambda: log.count(SYNC_ID) >= 60, 20, "60 SYNCs from the daemon")
        t_kill = time.time()
        run.kill()
        run.wait()
        # The test plays SYNC master from now on, so the drives keep answering.
        master = open_bus("udp_multicast", None)
        # counters far from the dead daemon's, so every answer names its SYNC
        last = [A.from_message(m).counter for _, m in log.frames if m.arbitration_id == SYNC_ID]
        c0 = last[-1] + 128
        nxt = time.monotonic()
        for k in range(40):
            nxt += 0.01
            time.sleep(max(0.0, nxt - time.monotonic()))
            master.send(A.to_message(Sync((c0 + k) & 0xFF)))
        time.sleep(0.05)
        master.shutdown()
        res["emulator"] = finish(emu)
        res["daemon_rc"] = run.returncode
        res["t_kill"] = t_kill
        res["frames"] = decoded(log.frames)

    log.close()
    print(json.dumps(res))
    '''
)


def drive(scenario: str, tmp_path: Path) -> dict[str, Any]:
    (tmp_path / "robot.toml").write_text(CONFIG)
    cmd = enter_private_netns_cmd([sys.executable, "-c", DRIVER, scenario, str(tmp_path)])
    load = HostLoad()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    load.stop()
    assert p.returncode == 0, f"driver failed:\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}"
    res: dict[str, Any] = json.loads(p.stdout.strip().splitlines()[-1])
    res["host_load"] = load  # the host's load over the scenario (timing_claim)
    return res


def by_tick(frames: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    """The log in SYNC-started groups (the order frames were seen in)."""
    out: list[list[dict[str, Any]]] = []
    for f in frames:
        if f["type"] == "Sync":
            out.append([])
        if out:
            out[-1].append(f)
    return out


# --------------------------------------------------------------------------- signals


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_signal_disables_every_drive_flushes_the_trace_and_exits_0(sig: str,
                                                                   tmp_path: Path) -> None:
    r = drive(sig, tmp_path)
    d = r["daemon"]
    assert d["rc"] == 0, d["stderr"]
    s = d["summary"]
    assert s["stop_reason"] == sig and s["ticks"] >= 30
    after = r["after"]
    cmds = [f for f in after if f["type"] == "Command"]
    for node in range(1, 7):
        mine = [f for f in cmds if f["node"] == node]
        first_off = next(i for i, f in enumerate(mine) if not f["enable"])
        off = mine[first_off:]
        assert off and all(f["torque"] == 0.0 and not f["enable"] for f in off), mine
    # two rounds of disable, each before a SYNC (more, bounded, only while a drive on a
    # starved host has not answered yet)
    sd = s["shutdown"]
    assert sd["commands_sent"] == 6 * sd["syncs_sent"] and 2 <= sd["syncs_sent"] <= 6
    # the drives took the disable: their answers to the last SYNC report "not enabled"
    assert s["shutdown"]["disabled_confirmed"] == [1, 2, 3, 4, 5, 6]
    last_sync = max(i for i, f in enumerate(after) if f["type"] == "Sync")
    fb = [f for f in after[last_sync:] if f["type"] == "Feedback"]
    assert sorted(f["node"] for f in fb) == [1, 2, 3, 4, 5, 6]
    assert all(not f["status"] & 1 for f in fb)
    # the trace is complete: header + one full row per wheel per tick
    lines = r["trace"].split("\n")
    assert lines[0] == "t,wheel,omega,alpha_hat,state,torque" and lines[-1] == ""
    rows = lines[1:-1]
    assert len(rows) == 6 * s["ticks"] == s["trace_rows"]
    assert all(len(row.split(",")) == 6 for row in rows)
    assert r["emulator"]["rc"] == 0


# --------------------------------------------------------------------------- stale feedback


@pytest.mark.hil
def test_stale_drive_goes_to_its_safe_action_and_recovers(tmp_path: Path) -> None:
    r = drive("stale", tmp_path)
    assert r["daemon"]["rc"] == 0 and r["emulator"]["rc"] == 0, r["daemon"]["stderr"]
    # the emulator went silent for drive 3 (its 0.4 s window; how many SYNCs fall in it is the
    # host's timing, judged at the end)
    silenced = r["emulator"]["summary"]["silenced"]
    assert silenced > 0
    ticks = by_tick(r["frames"])

    def view(tick: list[dict[str, Any]], node: int) -> dict[str, Any] | None:
        fb = any(f["type"] == "Feedback" and f["node"] == node for f in tick)
        tel = next((f for f in tick if f["type"] == "Telemetry" and f["node"] == node), None)
        cmd = next((f for f in tick if f["type"] == "Command" and f["node"] == node
                    and f["enable"]), None)
        if tel is None or cmd is None:
            return None
        return {"fb": fb, "stale": tel["stale"], "safe": tel["safe"], "mode": cmd["mode"],
                "torque": cmd["torque"]}

    views = [{n: view(t, n) for n in range(1, 7)} for t in ticks]
    views = [v for v in views if all(v.values())]  # complete ticks (not the shutdown)
    rows = [v[3] for v in views]
    answered = [v["fb"] for v in rows]
    # the emulator's answers for drive 3 start, stop (the silence window), and come back
    first = answered.index(True)
    gap_start = answered.index(False, first)
    gap_end = answered.index(True, gap_start)
    gap = rows[gap_start:gap_end]
    assert all(v["stale"] for v in gap)
    # after stale_limit: the safe action, HOLD, flagged in telemetry
    n_ok = round(STALE_LIMIT / PERIOD)
    timing_claim(r["host_load"], "the silence outlasted stale_limit by 10 ticks",
                 len(gap) >= n_ok + 10, f"{len(gap)} silent ticks")
    assert not any(v["safe"] for v in gap[:n_ok])
    assert all(v["mode"] == 0 for v in gap[:n_ok])  # briefly stale: torque mode, last command
    assert all(v["safe"] and v["mode"] == 1 and v["torque"] == 0.0 for v in gap[n_ok + 1:])
    # recovery when feedback returns (a late answer on a loaded host is one stale tick)
    back = rows[gap_end:gap_end + 20]
    assert not back[0]["safe"] and back[0]["mode"] == 0
    timing_claim(r["host_load"], "20 ticks in time after the feedback came back",
                 all(not v["stale"] and not v["safe"] and v["mode"] == 0 for v in back),
                 back)
    # the other drives are not affected (an answer later than the collect deadline on a
    # loaded machine makes a single stale tick, never the safe action)
    for node in (1, 2, 4, 5, 6):
        others = [v[node] for v in views[gap_start:gap_end]]
        stale = sum(o["stale"] for o in others)
        timing_claim(r["host_load"], f"drive {node} answered in time but for 2 ticks",
                     stale <= 2, f"{stale} stale ticks")
        assert not any(o["safe"] for o in others), node
    s = r["daemon"]["summary"]
    assert s["safe_ticks"]["3"] >= len(gap) - n_ok - 1
    # the 0.4 s window at the 10 ms period: 40 SYNCs, 30-50 on a host that keeps its timing
    timing_claim(r["host_load"], "the 0.4 s silence spanned 30-50 SYNCs",
                 silenced >= 30 and 30 <= len(gap) <= 50,
                 f"{silenced} SYNCs silenced, {len(gap)} silent ticks")


# --------------------------------------------------------------------------- junk frames


@pytest.mark.hil
def test_error_frames_malformed_frames_and_unknown_ids_are_counted(tmp_path: Path) -> None:
    r = drive("junk", tmp_path)
    d = r["daemon"]
    assert d["rc"] == 0, d["stderr"]
    s = d["summary"]
    n = r["injected"]
    assert s["error_frames"] == n
    assert s["dropped_malformed"] == 2 * n  # short feedback, short tuning request
    assert s["dropped_unknown"] == 2 * n  # 0x123, an extended id
    assert s["recv_errors"] == 0 and s["send_errors"] == 0
    # the loop kept its period while the junk arrived
    t = r["sync_times"]
    gaps = [b - a for a, b in itertools.pairwise(t)]
    assert len(t) >= 15
    kept = (s["skipped"] == 0 and sum(gaps) / len(gaps) == pytest.approx(PERIOD, rel=0.05)
            and max(gaps) < 2 * PERIOD)
    timing_claim(r["host_load"], "the loop kept its period while the junk arrived", kept,
                 f"{s['skipped']} skipped, SYNC gaps mean {sum(gaps) / len(gaps) * 1e3:.2f} "
                 f"max {max(gaps) * 1e3:.2f} ms")
    assert r["emulator"]["rc"] == 0


# --------------------------------------------------------------------------- SIGKILL


@pytest.mark.hil
def test_sigkill_of_the_daemon_engages_the_drives_command_timeout(tmp_path: Path) -> None:
    r = drive("SIGKILL", tmp_path)
    assert r["daemon_rc"] == -9
    assert r["emulator"]["rc"] == 0
    frames = r["frames"]
    t_kill = r["t_kill"]
    last_cmd = max(f["t"] for f in frames if f["type"] == "Command")
    load = r["host_load"]
    timing_claim(load, "no command logged 5 ms after the kill", last_cmd <= t_kill + 0.005,
                 f"{(last_cmd - t_kill) * 1e3:.1f} ms")
    # After the kill the test is SYNC master (40 SYNCs, distinct counters).
    syncs = {f["counter"]: f["t"] for f in frames if f["type"] == "Sync" and f["t"] > last_cmd}
    dt = 0.001  # the plant step: the watchdog runs in plant time
    tol = 0.0005
    for node in range(1, 7):
        last = max(f["t"] for f in frames if f["type"] == "Command" and f["node"] == node)
        deadline = last + COMMAND_TIMEOUT
        fb = [f for f in frames if f["type"] == "Feedback" and f["node"] == node
              and f["t"] > last and f["sync"] in syncs]
        k = next(i for i, f in enumerate(fb) if f["status"] & 4)
        # the test becomes SYNC master after the kill (reap, open a bus, read counters): on a
        # starved host its first SYNC can come after command_timeout, and the first answer
        # shows the hold already, so when it engaged is not visible from the bus
        t_first = syncs[fb[0]["sync"]]
        timing_claim(load, "the test's first SYNC came before command_timeout ran out",
                     t_first <= deadline - dt - tol,
                     (node, round(t_first - last, 4)))
        assert k >= 1, "engaged before the first SYNC after the kill?"
        t_prev, t_k = syncs[fb[k - 1]["sync"]], syncs[fb[k]["sync"]]
        info = (node, round(t_prev - last, 4), round(t_k - last, 4), round(fb[k]["t"] - last, 4))
        # not early: at the answer that first shows it, command_timeout had elapsed
        assert fb[k]["t"] >= deadline - dt - tol, info
        # not late: the SYNC before it came before the timeout could have engaged
        assert t_prev <= deadline + dt + tol, info
        # so it is visible within command_timeout + one tick (the actual SYNC spacing)
        timing_claim(load, "the hold visible within command_timeout + one tick + 3 ms",
                     fb[k]["t"] - last <= COMMAND_TIMEOUT + (t_k - t_prev) + dt + 0.003
                     and t_k - t_prev < 2 * PERIOD, info)
        assert all(f["status"] & 4 for f in fb[k:])
        engaged = fb[k]
        hb = next(f for f in frames if f["type"] == "Heartbeat" and f["node"] == node
                  and f["t"] > last and f["state"] == 128)
        timing_claim(load, "the heartbeat shows the hold within command_timeout + heartbeat",
                     hb["t"] - last <= COMMAND_TIMEOUT + HEARTBEAT + dt + 0.003, info)
        # the wheel does not roll: omega from the drive's own samples ~ 0 once held
        held = [f for f in fb if f["t"] >= engaged["t"] + 0.1]
        assert len(held) >= 10
        assert omega_between(held[0], held[-1]) < 0.02, node
        assert max(abs(b["count"] - a["count"]) for a, b in itertools.pairwise(held)) <= 2
    # ...while before the kill the front wheels turned at about v_ref / r = 1 rad/s
    fb1 = [f for f in frames if f["type"] == "Feedback" and f["node"] == 1 and f["t"] < t_kill]
    assert 0.5 < omega_between(fb1[-11], fb1[-1]) < 1.5


def omega_between(a: dict[str, Any], b: dict[str, Any]) -> float:
    """|omega| [rad/s] between two feedback samples, from counts and the drive's clock."""
    dt_us = (b["sample_time_us"] - a["sample_time_us"]) % (1 << 20)
    return abs(b["count"] - a["count"]) / 160_000 * 2 * math.pi / (dt_us * 1e-6)
