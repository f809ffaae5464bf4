"""The fault matrix behind ``stickslip faults``: each fault, what must happen, what did.

Most rows run the real :class:`~stickslip_fw.runtime.daemon.Daemon` (unchanged) on a
:class:`~stickslip_sim.harness.faults.world.SimWorld` (simulated clock, six emulated drives), with a
seeded :class:`~stickslip_sim.harness.faults.bus.FaultBus` between them for bus faults: exact,
reproducible, fast. The rows that need real processes (the daemon killed with SIGKILL and
restarted, the emulator restarted, a SIGSTOP stall of the daemon) run the daemon, the emulator
and a logger as processes on udp_multicast inside a private network namespace; where no
namespace can be made they are reported as skipped (not failed).

Figures per row: ticks from the fault to its detection (a rejection counted, a stale or
safe flag), ticks to the safe state (a wheel's safe flag / HOLD, or the latched safe stop),
the largest commanded torque step per tick in the second after the fault ended, the plant
slip during the fault (sum over the wheels), drive watchdog trips, frames lost from the log.
"""

from __future__ import annotations

import errno
import itertools
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stickslip_fw.config import ConfigError, RobotConfig, config_from_dict
from stickslip_fw.profiles.registry import DEFAULT_PROFILE, PROFILES
from stickslip_fw.runtime.daemon import Daemon
from stickslip_fw.wire.drive_status import STATUS_TIMEOUT
from stickslip_fw.wire.frames import MODE_HOLD, CanAdapter, Command, Telemetry

from stickslip_sim.harness.faults import processes as faults_proc
from stickslip_sim.harness.faults.bus import FaultBus, FaultSpec
from stickslip_sim.harness.faults.rows import RECOVERY_TICKS, SLEW_STEP, Row
from stickslip_sim.harness.faults.world import Foreign, SimWorld

__all__ = ["ROWS", "Row", "run_matrix"]

FB_IDS = tuple(range(0x181, 0x187))
CMD_IDS = tuple(range(0x201, 0x207))
SYNC_IDS = (0x080,)
T0, T1 = 0.5, 1.0  # default fault window [s]


@dataclass
class SimResult:
    world: SimWorld
    daemon: Daemon
    summary: dict[str, Any]
    bus: Any
    rejects: list[tuple[int, str]] = field(default_factory=list)  # (tick, reason)
    ticks: list[dict[str, Any]] = field(default_factory=list)  # per tick: time, torque, flags
    t0: float = 0.0  # fault window [s]
    t1: float = 0.0


def _cfg(extra: dict[str, Any] | None = None) -> RobotConfig:
    data: dict[str, Any] = {"bus": {"interface": "virtual"},
                            "rt": {"priority": 0, "cpus": [], "mlockall": False,
                                   "gc_freeze": False},
                            "loop": {"spin_us": 0}}
    for k, v in (extra or {}).items():
        data.setdefault(k, {}).update(v)
    return config_from_dict(data, "faults.toml")


def _sim(duration: float, *, spec: FaultSpec | None = None, cfg: dict[str, Any] | None = None,
         setup: Callable[[SimWorld], None] | None = None,
         daemon_hook: Callable[[Daemon], None] | None = None,
         trace: Path | None = None) -> SimResult:
    c = _cfg(cfg)
    world = SimWorld(c)
    if setup is not None:
        setup(world)
    bus: Any = world.bus()
    if spec is not None:
        bus = FaultBus(bus, spec, clock=lambda: world.t)
    d = Daemon(c, bus, world.clock, world.sleep, rt=False, wall=world.wall, trace=trace,
               force=True, rate_limit_ticks=10_000)
    rejects: list[tuple[int, str]] = []  # (tick, reason) of every rejection
    d.node.rejects.listeners.append(lambda tick, reason: rejects.append((tick, reason)))
    sent: list[tuple[float, str, Any]] = []  # what the daemon sent, before any tx fault
    orig_send = d._send

    def send(msg: Any) -> bool:
        sent.append((world.t, "daemon", msg))
        return orig_send(msg)

    d._send = send  # type: ignore[method-assign]
    if daemon_hook is not None:
        daemon_hook(d)
    try:
        summary = d.run(duration)
    finally:
        bus.shutdown()
    res = SimResult(world, d, summary, bus, rejects)
    res.ticks = _ticks(sent, d.adapter)
    return res


def _ticks(log: list[tuple[float, str, Any]], adapter: CanAdapter) -> list[dict[str, Any]]:
    """Per controller tick (from the frames the daemon sent): torques, flags, modes."""
    out: dict[int, dict[str, Any]] = {}
    order: list[int] = []
    k = -1
    last_ctr = None
    for t, sender, m in log:
        if sender != "daemon":
            continue
        try:
            f = adapter.from_message(m)
        except Exception:
            continue
        if isinstance(f, Command) and f.enable:
            if f.counter != last_ctr:
                k += 1
                last_ctr = f.counter
                out[k] = {"t": t, "torque": {}, "stale": set(), "safe": set(), "hold": set()}
                order.append(k)
            out[k]["torque"][f.node] = f.torque
            if f.mode == MODE_HOLD:
                out[k]["hold"].add(f.node)
        elif isinstance(f, Telemetry) and k >= 0:
            if f.stale:
                out[k]["stale"].add(f.node)
            if f.safe:
                out[k]["safe"].add(f.node)
    return [out[i] for i in order]


def _figures(r: SimResult, t0: float, t1: float) -> dict[str, Any]:
    times = [tk["t"] for tk in r.ticks]
    k0 = next((i for i, t in enumerate(times) if t >= t0 - 1e-9), len(times))
    k1 = next((i for i, t in enumerate(times) if t >= t1 - 1e-9), len(times))
    # rejections are recorded by node tick number; map the tick number of t0 likewise
    tick0 = r.daemon.node.tick - (len(times) - 1 - k0) if times else 0
    det = [k - tick0 + k0 for k, _ in r.rejects if k >= tick0]
    det += [i for i, tk in enumerate(r.ticks) if i >= k0 and (tk["stale"] or tk["safe"])]
    safe = [i for i, tk in enumerate(r.ticks) if i >= k0 and (tk["safe"] or tk["hold"])]
    step = 0.0
    after = r.ticks[max(k1 - 1, 0): k1 + RECOVERY_TICKS]
    for a, b in itertools.pairwise(after):
        for n, tq in b["torque"].items():
            if n in a["torque"] and n not in b["hold"] and n not in a["hold"]:
                step = max(step, abs(tq - a["torque"][n]))
    slip0 = slip1 = None
    trips = 0
    prev: dict[int, bool] = {}
    for t, slip, status in r.world.snapshots:
        if slip0 is None and t >= t0:
            slip0 = slip
        if slip1 is None and t >= t1:
            slip1 = slip
        for n, st in status.items():
            on = bool(st & STATUS_TIMEOUT)  # a drive entering its watchdog hold
            if on and not prev.get(n, False) and t > 0.05:
                trips += 1
            prev[n] = on
    # injected copies of sent frames are on the bus (and in the log) too
    sent = r.summary["frames_sent"] + (r.bus.counts().get("tx_duplicated", 0)
                                       if hasattr(r.bus, "counts") else 0)
    logged = sum(1 for _, s, _ in r.world.log if s == "daemon")
    torques = [tq for tk in r.ticks for tq in tk["torque"].values()]
    return {
        "ticks_to_detect": (min(det) - k0) if det else None,
        "ticks_to_safe": (min(safe) - k0) if safe else None,
        "max_torque_step_recovery": round(step, 4),
        "slip_during_fault_m": None if slip0 is None or slip1 is None else round(slip1 - slip0,
                                                                                  6),
        "watchdog_trips": trips,
        "frames_lost": sent - logged,
        "max_abs_torque": round(max((abs(x) for x in torques), default=0.0), 4),
        "all_finite": all(math.isfinite(x) for x in torques),
    }


def _common_ok(r: SimResult, f: dict[str, Any], duration: float) -> list[str]:
    """What every row requires: the loop ran every tick on its period, torques finite and
    within the controller's limit."""
    bad = []
    s = r.summary
    ticks = round(duration / r.daemon.cfg.loop.period)
    if s["ticks"] + s["skipped"] < ticks - 1:  # a stall skips deadlines (no catch-up burst)
        bad.append(f"ticks {s['ticks']} + skipped {s['skipped']} < {ticks - 1}")
    if not f["all_finite"]:
        bad.append("non-finite torque")
    if f["max_abs_torque"] > r.daemon.cfg.traction.tau_max + 1e-9:
        bad.append(f"torque {f['max_abs_torque']} above tau_max")
    if s["rejected"].get("internal"):
        bad.append(f"{s['rejected']['internal']} internal errors")
    return bad


def _result(r: SimResult, f: dict[str, Any], duration: float, checks: list[tuple[bool, str]],
            observed: str) -> dict[str, Any]:
    bad = _common_ok(r, f, duration) + [why for ok, why in checks if not ok]
    rej = {k: v for k, v in r.summary["rejected"].items() if v}
    return {"pass": not bad, "observed": observed + ("; FAILED: " + "; ".join(bad) if bad else ""),
            "figures": f, "rejected": rej}


def _rej(r: SimResult, *reasons: str) -> int:
    return sum(r.summary["rejected"].get(x, 0) for x in reasons)


# --------------------------------------------------------------------------- row builders


def _bus_row(name: str, path: str, expected: str, spec_kw: dict[str, Any],
             check: Callable[[SimResult, dict[str, Any]], tuple[list[tuple[bool, str]], str]],
             cfg: dict[str, Any] | None = None) -> Row:
    def run(scale: float) -> dict[str, Any]:
        dur = max(2.0 * scale, 1.6)
        t0, t1 = T0, T0 + (T1 - T0) * max(scale, 0.6)
        spec = FaultSpec(**{"window": (t0, t1), **spec_kw})
        r = _sim(dur, spec=spec, cfg=cfg)
        r.t0, r.t1 = t0, t1
        f = _figures(r, t0, t1)
        checks, obs = check(r, f)
        return _result(r, f, dur, checks, obs)

    return Row(name, path, expected, run)


def _world_row(name: str, path: str, expected: str, setup: Callable[[SimWorld, float, float],
                                                                      None],
               check: Callable[[SimResult, dict[str, Any]], tuple[list[tuple[bool, str]], str]],
               cfg: dict[str, Any] | None = None, t_window: tuple[float, float] | None = None,
               ) -> Row:
    def run(scale: float) -> dict[str, Any]:
        t0, t1 = t_window if t_window is not None else (T0, T0 + (T1 - T0) * max(scale, 0.6))
        dur = max(2.0 * scale, t1 + 1.1)
        r = _sim(dur, cfg=cfg, setup=lambda w: setup(w, t0, t1))
        r.t0, r.t1 = t0, t1
        f = _figures(r, t0, t1)
        checks, obs = check(r, f)
        return _result(r, f, dur, checks, obs)

    return Row(name, path, expected, run)


def _stale_sum(r: SimResult) -> int:
    return sum(r.summary["stale_ticks"].values())


def _safe_sum(r: SimResult) -> int:
    return sum(r.summary["safe_ticks"].values())


def _baseline(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
    rej = sum(r.summary["rejected"].values())
    return ([(_stale_sum(r) == 0, "stale ticks"), (rej == 0, "rejections"),
             (f["watchdog_trips"] == 0, "watchdog trips"), (r.summary["overruns"] == 0,
                                                             "overruns")],
            f"{r.summary['ticks']} ticks, 0 stale, {rej} rejected, "
            f"{f['watchdog_trips']} watchdog trips")


def _holds_last(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
    return ([(_stale_sum(r) > 0, "no stale tick counted"),
             (f["watchdog_trips"] == 0, "drive watchdog tripped")],
            f"{_stale_sum(r)} stale ticks, {_safe_sum(r)} safe ticks, "
            f"{f['watchdog_trips']} watchdog trips")


def _goes_safe(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
    limit = math.floor(r.daemon.cfg.loop.stale_limit / r.daemon.cfg.loop.period + 1e-9)
    return ([(f["ticks_to_safe"] is not None and f["ticks_to_safe"] <= limit + 2,
              "safe action not reached within stale_limit"),
             (f["max_torque_step_recovery"] <= SLEW_STEP, "torque jump on recovery")],
            f"safe after {f['ticks_to_safe']} ticks, {_safe_sum(r)} safe ticks, recovery "
            f"step {f['max_torque_step_recovery']} Nm")


def _counted(*reasons: str, stale_ok: bool = True) -> Callable[
        [SimResult, dict[str, Any]], tuple[list[tuple[bool, str]], str]]:
    def check(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
        n = _rej(r, *reasons)
        checks = [(n > 0, f"no {'/'.join(reasons)} counted"),
                  (f["watchdog_trips"] == 0, "drive watchdog tripped")]
        if not stale_ok:
            checks.append((_safe_sum(r) == 0, "a wheel went to its safe action"))
        return checks, (f"{n} {'/'.join(reasons)} rejected, {_stale_sum(r)} stale, "
                        f"{_safe_sum(r)} safe ticks")
    return check


def _drive_held(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
    mism = sum(r.summary["drive_mismatch_ticks"].values())
    return ([(f["watchdog_trips"] > 0, "drives did not hold (no watchdog trip)"),
             (mism > 0, "daemon did not flag the drives' watchdog hold"),
             (f["max_torque_step_recovery"] <= SLEW_STEP, "torque jump on recovery")],
            f"{f['watchdog_trips']} drive watchdog holds, flagged {mism} wheel-ticks, "
            f"send errors {r.summary['send_errors']}, recv errors {r.summary['recv_errors']}, "
            f"recovery step {f['max_torque_step_recovery']} Nm")


def _unaffected(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
    return ([(f["watchdog_trips"] == 0, "watchdog tripped"),
             (_stale_sum(r) == 0, "stale ticks"), (_safe_sum(r) == 0, "safe action")],
            f"{f['watchdog_trips']} watchdog trips, {_stale_sum(r)} stale, {_safe_sum(r)} safe "
            f"ticks")


def _drive_limited(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
    lim = max(d.params.torque_limit for d in r.world.drives.values())
    rej = sum(d.rejected_commands for d in r.world.drives.values()) + r.world.emu.dropped
    return ([(r.world.max_drive_torque <= lim + 1e-9, "a drive applied more than its limit"),
             (f["watchdog_trips"] == 0, "watchdog tripped")],
            f"{rej} commands rejected by the drives, largest torque applied "
            f"{r.world.max_drive_torque:.3g} Nm (drive limit {lim:g} Nm), "
            f"{f['watchdog_trips']} watchdog trips")


def _bounded(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
    return ([], f"{sum(r.summary['rejected'].values())} rejected, {_stale_sum(r)} stale, "
                f"max abs torque {f['max_abs_torque']} Nm, all finite")


def _stall(seconds: float) -> Row:
    def setup(w: SimWorld, t0: float, t1: float) -> None:
        w.stalls.append((t0, seconds))

    def check(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
        return ([(r.summary["gaps"] >= 1, "gap not detected"),
                 (f["watchdog_trips"] > 0, "drives did not hold during the stall"),
                 (f["max_torque_step_recovery"] <= SLEW_STEP, "torque jump on resume")],
                f"gap detected, {r.summary['skipped']} deadlines skipped, {f['watchdog_trips']} "
                f"drive holds, resume step {f['max_torque_step_recovery']} Nm")

    return _world_row(f"daemon stall {seconds:g} s (SIGSTOP/SIGCONT, simulated)", "process",
                      "drives hold (watchdog); on resume the gap is detected, encoders re-primed, "
                      "torque slews back (no jump), no catch-up burst", setup, check,
                      t_window=(T0, T0 + seconds))


def _foreign_row(kind: str, hz: float, reaction: str) -> Row:
    def setup(w: SimWorld, t0: float, t1: float) -> None:
        w.foreign.append(Foreign(kind, hz, t0, t1))

    def check(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
        n = _rej(r, "foreign_sync", "foreign_command")
        checks = [(n > 0, "foreign frames not detected"),
                  (f["ticks_to_detect"] is not None and f["ticks_to_detect"] <= 2,
                   "detected late")]
        if kind == "sync":
            fb = sum(1 for t, s, m in r.world.log if s == "drives" and 0x181 <= m.arbitration_id
                     <= 0x186 and r.t0 <= t < r.t1)
            # at most one answer per drive per quarter period, not one per foreign SYNC
            limit = 6 * 4 * (r.t1 - r.t0) / r.daemon.cfg.loop.period + 6
            checks.append((fb <= limit, f"drives amplified the SYNCs ({fb} answers)"))
        if reaction == "safe_stop":
            checks.append((r.summary["safe_stop"] is not None, "no safe stop"))
        return checks, (f"{n} foreign frames detected after {f['ticks_to_detect']} ticks; "
                        f"drives ignored {r.world.syncs_ignored} SYNCs; safe stop: "
                        f"{'yes' if r.summary['safe_stop'] else 'no'}")

    exp = "detected within 2 ticks and counted; " + (
        "safe stop latched (every wheel HOLD)" if reaction == "safe_stop" else
        "reaction warn (loop goes on)") + (
        "; drives answer at most one SYNC per quarter period (no 6x amplification); wheels "
        "whose answers are lost go to their safe action" if kind == "sync" else "")
    return _world_row(f"foreign {'SYNC' if kind == 'sync' else 'DRIVE_COMMAND'} sender {hz:g} Hz"
                      f" (reaction {reaction})", "sync" if kind == "sync" else "command", exp,
                      setup, check, cfg={"integrity": {"foreign_controller": reaction}})


def _second_controller_rows() -> list[Row]:
    """Issue 24: a second native controller (another ``stickslip run``: its SYNC and drive
    commands at the loop rate) under the shipped ``[integrity]`` (safe_stop)."""
    def setup(w: SimWorld, t0: float, t1: float) -> None:
        w.foreign.append(Foreign("sync", 100.0, t0, t1 + 1.0))
        w.foreign.append(Foreign("command", 100.0, t0, t1 + 1.0))

    def check(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
        s = r.summary
        named = [p for p in s["problems"] if "another controller" in p]
        return ([(s["safe_stop"] is not None, "no safe stop under the default policy"),
                 (bool(named), "not a problem (exit 0)"),
                 (f["ticks_to_detect"] is not None and f["ticks_to_detect"] <= 2,
                  "detected late")],
                f"detected after {f['ticks_to_detect']} ticks; safe stop: {s['safe_stop']}; "
                f"problems: {named}")

    return [_world_row("second native controller: another controller's SYNC and DRIVE_COMMAND "
                       "at 100 Hz, [integrity] as shipped", "sync",
                       "detected within 2 ticks; the default policy latches the safe stop "
                       "(every wheel HOLD); named in the problems (non-zero exit)", setup,
                       check)]


def _tuning_row(kind: str) -> Row:
    def setup(w: SimWorld, t0: float, t1: float) -> None:
        if kind == "tune_set":
            w.foreign.append(Foreign(kind, 10_000.0, t0, t1))
        else:
            w.foreign.append(Foreign("tune_tau_max", 20.0, t0, t1))
            w.foreign.append(Foreign("tune_get_bad_wheel", 20.0, t0, t1))

    def check(r: SimResult, f: dict[str, Any]) -> tuple[list[tuple[bool, str]], str]:
        s = r.summary
        if kind == "tune_set":
            n = _rej(r, "tune_rate_limited")
            return ([(n > 0, "not rate-limited"), (_safe_sum(r) == 0, "wheels went safe"),
                     (_stale_sum(r) == 0, "feedback lost"), (s["overruns"] == 0, "overruns")],
                    f"{n} requests dropped by the rate limit, {s['tune_requests']} answered, "
                    f"{_stale_sum(r)} stale ticks, {s['overruns']} overruns")
        tm = r.daemon.node.setups()[1].traction.tau_max
        return ([(tm == 10.0, f"tau_max changed to {tm}"), (s["tune_changes"] == 0,
                                                            "a change was accepted")],
                f"{s['tune_requests']} requests answered (refused), tau_max still {tm:g}, "
                "daemon alive")

    if kind == "tune_set":
        return _world_row("tuning flood 10 kHz SET (tuning enabled)", "tuning",
                          "rate-limited (10/s), the rest dropped and counted; no wheel stale or "
                          "safe; loop period kept", setup, check, cfg={"tuning": {"enabled": True}})
    return _world_row("out-of-range tuning (tau_max = 100 Nm; wheel byte 200)", "tuning",
                      "refused (INVALID_VALUE / BAD_WHEEL answered), nothing changes, daemon "
                      "runs on", setup, check, cfg={"tuning": {"enabled": True}})


def _silence_row() -> Row:
    def setup(w: SimWorld, t0: float, t1: float) -> None:
        w.silence.append((3, t0, t1))

    return _world_row("drive 3 stops answering", "drive",
                      "wheel 3 stale, safe action (HOLD) after stale_limit, recovers without a "
                      "torque jump when it answers again", setup, _goes_safe)


def _frozen_row() -> Row:
    def setup(w: SimWorld, t0: float, t1: float) -> None:
        w.freeze.append((2, t0, t1))

    return _world_row("drive 2 frozen encoder count", "drive",
                      "torque stays within the limits (tau_max, the drive's own limit); no "
                      "exception", setup, _bounded)


def _config_row() -> Row:
    def run(scale: float) -> dict[str, Any]:
        try:
            config_from_dict({"loop": {"period": "fast"}}, "robot.toml")
        except ConfigError as exc:
            msg = str(exc)
            ok = "\n" not in msg and "period" in msg
            return {"pass": ok, "observed": f"refused: {msg}", "figures": {}, "rejected": {}}
        return {"pass": False, "observed": "accepted", "figures": {}, "rejected": {}}

    return Row("config with a wrong type ([loop] period = \"fast\")", "config",
               "refused before anything starts, one line naming the key", run)


class _FullDisk:
    """A raw writer (``os.write``'s signature) that fills the disk after ``limit`` bytes: a
    short write up to the limit, then ENOSPC (as a real full file system does)."""

    def __init__(self, limit: int) -> None:
        self.limit, self.n = limit, 0

    def __call__(self, fd: int, data: Any) -> int:
        room = self.limit - self.n
        if room <= 0:
            raise OSError(errno.ENOSPC, "No space left on device (injected)")
        n = os.write(fd, data[:room])
        self.n += n
        return n


def _disk_row(workdir: Path) -> Row:
    def run(scale: float) -> dict[str, Any]:
        dur = max(2.0 * scale, 1.2)
        trace = workdir / "faults-trace.csv"

        def hook(d: Daemon) -> None:
            orig = d._open_trace

            def open_full() -> None:
                orig()
                assert d._trace_file is not None
                d._trace_file.raw_write = _FullDisk(20_000)

            d._open_trace = open_full  # type: ignore[method-assign]

        r = _sim(dur, daemon_hook=hook, trace=trace)
        f = _figures(r, 0.0, dur)
        s = r.summary
        rows = len(trace.read_text().splitlines()) - 1 if trace.exists() else -1
        checks = [(s["trace_errors"] >= 1 and not s["trace_complete"], "ENOSPC not reported"),
                  (rows > 0, "the partial trace was lost"),
                  (rows == s["trace_rows"], "the summary's trace_rows is not what landed")]
        res = _result(r, f, dur, checks, f"loop ran {s['ticks']} ticks; trace stopped after "
                      f"{s['trace_rows']} rows, kept ({rows} rows on disk), "
                      f"trace_complete={s['trace_complete']}")
        return res

    return Row("full disk under the trace (ENOSPC)", "disk",
               "tracing stops with an error logged, the loop keeps its period, the partial "
               "trace is kept", run)


def rows(workdir: Path) -> list[Row]:
    fb, cmd, sync = list(FB_IDS), list(CMD_IDS), list(SYNC_IDS)
    table = [
        _bus_row("no fault (baseline)", "-", "no stale tick, no rejection, no watchdog trip",
                 {"drop": 0.0}, _baseline),
        _bus_row("feedback: 20 % dropped", "feedback",
                 "a lost answer = a stale tick (last command held); no safe action, no watchdog",
                 {"ids": fb, "drop": 0.2}, _holds_last),
        _bus_row("feedback: all dropped", "feedback",
                 "every wheel safe (HOLD) after stale_limit; recovers without a torque jump",
                 {"ids": fb, "drop": 1.0}, _goes_safe),
        _bus_row("feedback: delayed 8 ms (past the collect deadline)", "feedback",
                 "answers rejected as late (counted); wheels go safe after stale_limit; recover",
                 {"ids": fb, "delay": 0.008}, _goes_safe),
        _bus_row("feedback: 30 % duplicated", "feedback",
                 "identical duplicates counted and ignored; control unaffected",
                 {"ids": fb, "duplicate": 0.3}, _counted("duplicate_feedback", stale_ok=False)),
        _bus_row("feedback: 30 % reordered", "feedback",
                 "answers used in any order; one held back past the collect deadline is late "
                 "(a stale tick); no safe action, no watchdog trip",
                 {"ids": fb, "reorder": 0.3},
                 lambda r, f: ([(_safe_sum(r) == 0, "safe action"),
                                (f["watchdog_trips"] == 0, "watchdog tripped")],
                               f"{_stale_sum(r)} stale ticks, {_safe_sum(r)} safe, "
                               f"{f['watchdog_trips']} watchdog trips")),
        _bus_row("feedback: 5 % bit flips", "feedback",
                 "no exception, torques finite and within tau_max; bad echoes rejected",
                 {"ids": fb, "bitflip": 0.05}, _bounded),
        _bus_row("feedback: 10 % DLC truncated", "feedback",
                 "malformed frames counted; the wheel holds its last command that tick",
                 {"ids": fb, "truncate": 0.1}, _counted("malformed")),
        _bus_row("error frames injected (50 % of frames)", "all",
                 "error frames counted, control unaffected",
                 {"error_frames": 0.5}, _counted("error_frame", stale_ok=False)),
        _bus_row("commands: 20 % dropped", "command",
                 "the drive keeps the previous command; no watchdog trip",
                 {"direction": "tx", "ids": cmd, "drop": 0.2},
                 lambda r, f: ([(f["watchdog_trips"] == 0, "watchdog tripped")],
                               f"{r.bus.counts()['dropped']} commands dropped, "
                               f"{f['watchdog_trips']} watchdog trips")),
        _bus_row("commands: all dropped", "command",
                 "drives hold (watchdog, within command_timeout); the daemon flags it from the "
                 "status bits; recovery without a torque jump",
                 {"direction": "tx", "ids": cmd, "drop": 1.0}, _drive_held),
        _bus_row("commands: delayed 5 ms", "command",
                 "a drive takes its command at the next SYNC, which a 5 ms delay still meets: "
                 "no watchdog trip, no stale or safe tick",
                 {"direction": "tx", "ids": cmd, "delay": 0.005}, _unaffected),
        _bus_row("commands: 30 % duplicated", "command",
                 "the same command twice is the same command: no watchdog trip, no stale or "
                 "safe tick", {"direction": "tx", "ids": cmd, "duplicate": 0.3}, _unaffected),
        _bus_row("commands: 30 % reordered", "command",
                 "each drive has its own id, so order does not matter; one held back past the "
                 "next SYNC applies a tick late: no watchdog trip, no safe tick",
                 {"direction": "tx", "ids": cmd, "reorder": 0.3},
                 lambda r, f: ([(f["watchdog_trips"] == 0, "watchdog tripped"),
                                (_safe_sum(r) == 0, "safe action")],
                               f"{r.bus.counts().get('reordered', 0)} commands reordered, "
                               f"{f['watchdog_trips']} watchdog trips, {_safe_sum(r)} safe "
                               f"ticks")),
        _bus_row("commands: 5 % bit flips", "command",
                 "a flipped command is applied as what it encodes, but never beyond the drive's "
                 "own torque limit; an invalid one (a bad mode) is rejected and does not feed "
                 "the watchdog; no watchdog trip",
                 {"direction": "tx", "ids": cmd, "bitflip": 0.05}, _drive_limited),
        _bus_row("commands: 10 % DLC truncated", "command",
                 "the drive drops a short command and keeps the previous one: no watchdog "
                 "trip, no stale or safe tick",
                 {"direction": "tx", "ids": cmd, "truncate": 0.1},
                 lambda r, f: ([(r.world.emu.dropped > 0, "no command dropped by the drives"),
                                *_unaffected(r, f)[0]],
                               f"{r.world.emu.dropped} short commands dropped by the drives, "
                               f"{f['watchdog_trips']} watchdog trips, {_stale_sum(r)} stale, "
                               f"{_safe_sum(r)} safe ticks")),
        _bus_row("SYNC: delayed 3 ms", "sync",
                 "the answers come 3 ms later, inside the collect phase: no stale or safe "
                 "tick, no watchdog trip", {"direction": "tx", "ids": sync, "delay": 0.003},
                 _unaffected),
        _bus_row("SYNC: 30 % duplicated", "sync",
                 "a drive answers one SYNC per quarter period: the copy is ignored, no 2x "
                 "answers; control unaffected",
                 {"direction": "tx", "ids": sync, "duplicate": 0.3},
                 lambda r, f: ([(r.world.syncs_ignored > 0, "no duplicate SYNC ignored"),
                                *_unaffected(r, f)[0]],
                               f"drives ignored {r.world.syncs_ignored} duplicate SYNCs, "
                               f"{_stale_sum(r)} stale, {_safe_sum(r)} safe ticks, "
                               f"{f['watchdog_trips']} watchdog trips")),
        _bus_row("SYNC: 30 % reordered", "sync",
                 "a SYNC held back behind the tick's commands is answered late: stale ticks "
                 "(last command held), no safe action, no watchdog trip",
                 {"direction": "tx", "ids": sync, "reorder": 0.3}, _holds_last),
        _bus_row("SYNC: 10 % DLC truncated", "sync",
                 "the drives drop a short SYNC: no answers that tick = a stale tick; no safe "
                 "action, no watchdog trip",
                 {"direction": "tx", "ids": sync, "truncate": 0.1}, _holds_last),
        _bus_row("SYNC: 20 % dropped", "sync",
                 "no answers that tick = one stale tick; no safe action, no watchdog trip",
                 {"direction": "tx", "ids": sync, "drop": 0.2}, _holds_last),
        _bus_row("SYNC: 20 % bit flips", "sync",
                 "answers echo a wrong counter: rejected (early/late), stale; no exception",
                 {"direction": "tx", "ids": sync, "bitflip": 0.2},
                 _counted("early_feedback", "late_feedback")),
        _bus_row("combination: 10 % drop + 10 % duplicate + 10 % reorder + 1 % bit flip, "
                 "both ways", "all", "loop keeps its period; torques finite, within limits",
                 {"direction": "both", "drop": 0.1, "duplicate": 0.1, "reorder": 0.1,
                  "bitflip": 0.01}, _bounded),
        _bus_row("ENOBUFS on send for 0.5 s", "command",
                 "send errors counted, loop goes on; drives hold (watchdog); recovery without "
                 "a torque jump", {"enobufs": (T0, T1)}, _drive_held),
        _bus_row("bus-off for 0.5 s and back", "all",
                 "send/receive errors counted, loop keeps its period; drives hold; recovery "
                 "without a torque jump", {"bus_off": (T0, T1)}, _drive_held),
        _foreign_row("sync", 1000.0, "warn"),
        _foreign_row("command", 100.0, "warn"),
        _foreign_row("command", 100.0, "safe_stop"),
        _silence_row(),
        _frozen_row(),
        _stall(0.2),
        _stall(2.0),
        _tuning_row("tune_set"),
        _tuning_row("tune_tau_max"),
        _config_row(),
        _disk_row(workdir),
        *_second_controller_rows(),
    ]
    return table


ROWS = rows  # the matrix (a function of the work folder, for the trace row)


def _native_rows(workdir: Path, process_rows: bool) -> list[Row]:
    """:func:`rows`, then (``process_rows``) the cross-process rows (:mod:`.processes`: they
    start native drives)."""
    return rows(workdir) + (faults_proc.process_rows(workdir) if process_rows else [])


def _cia402_rows(workdir: Path, process_rows: bool) -> list[Row]:
    """The CiA 402 rows of :mod:`.matrix_cia402` (simulated; its process row too)."""
    from stickslip_sim.harness.faults.matrix_cia402 import cia402_rows

    return cia402_rows()


#: each drive profile's rows (``stickslip faults --profile``): (work folder, with the rows
#: that start real processes) -> rows; one entry per name of the registry
PROFILE_ROWS: dict[str, Callable[[Path, bool], list[Row]]] = {"native": _native_rows,
                                                              "cia402": _cia402_rows}
assert tuple(PROFILE_ROWS) == PROFILES, "every drive profile needs its fault rows"


def select_rows(workdir: Path, only: str | None = None,
                process_rows: bool = True, profile: str = DEFAULT_PROFILE) -> list[Row]:
    """The matrix's rows (``only``: those whose name contains it; ``process_rows``: with the
    rows that start real processes; ``profile``: ``native``, the 41 rows, or ``cia402``, the
    CiA 402 rows of :mod:`.matrix_cia402`), in the order they run. Builds them; runs nothing."""
    build = PROFILE_ROWS.get(profile)
    if build is None:
        raise ValueError(f"profile: unknown {profile!r} (known: {', '.join(PROFILES)})")
    return [r for r in build(workdir, process_rows) if not only or only in r.name]


def list_rows(workdir: Path, only: str | None = None,
              process_rows: bool = True, profile: str = DEFAULT_PROFILE) -> list[dict[str, str]]:
    """``{"fault", "path", "expected"}`` of each row :func:`run_matrix` would run."""
    return [{"fault": r.name, "path": r.path, "expected": r.expected}
            for r in select_rows(workdir, only, process_rows, profile)]


def run_matrix(workdir: Path, scale: float = 1.0, only: str | None = None,
               process_rows: bool = True,
               progress: Callable[[int, int], None] | None = None,
               profile: str = DEFAULT_PROFILE) -> list[dict[str, Any]]:
    """Run every row (``only``: rows whose name contains it); one result dict per row.

    ``progress(done, total)`` after each row (e.g. the CLI's progress bar).
    """
    out = []
    chosen = select_rows(workdir, only, process_rows, profile)
    for i, row in enumerate(chosen):
        if progress is not None:
            progress(i, len(chosen))
        try:
            res = row.run(scale)
        except Exception as exc:  # a row that crashes is a failing row, not a crash
            res = {"pass": False, "observed": f"row crashed: {type(exc).__name__}: {exc}",
                   "figures": {}, "rejected": {}}
        out.append({"fault": row.name, "path": row.path, "expected": row.expected, **res})
    if progress is not None:
        progress(len(chosen), len(chosen))
    return out
