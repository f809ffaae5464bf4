"""The fault matrix's rows for the cia402 profile (``stickslip faults --profile cia402``).

Issue 17's scenarios C1-C5, M1-M4 and the shutdown, each fed with its original input from a
third node on the bus, on a :class:`~stickslip_sim.harness.faults.cia402_world.Cia402World`:
the real :class:`~stickslip_fw.runtime.daemon.Daemon` (unchanged, booting the drives over
SDO) against six emulated CiA 402 drives, on the simulated clock (exact, reproducible).
A row is judged from what the drives do (the torque in force in drive 2 at every SYNC, its
CiA 402 and NMT states, its objects), and from what the daemon counted and reported.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from stickslip_fw.config import ConfigError, config_from_dict
from stickslip_fw.profiles.base import BootError
from stickslip_fw.profiles.cia402 import Cia402Profile
from stickslip_fw.profiles.cia402.guard import sdo_download
from stickslip_fw.runtime.daemon import Daemon
from stickslip_fw.wire.ds402 import State

from stickslip_sim.harness.faults.cia402_world import Cia402World, RawFrame, SyncReply, once
from stickslip_sim.harness.faults.rows import Row

__all__ = ["Run", "cia402_config", "cia402_rows", "run_daemon"]

T0 = 0.5  # [s] the fault (the drives are booted and taking torque by then)
DRIVE = 2  # the drive the third node aims at
_DISABLED = (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON)

Check = list[tuple[bool, str]]


@dataclass
class Run:
    """One run of the daemon in a cia402 world and what it left."""

    world: Cia402World
    daemon: Daemon
    summary: dict[str, Any] | None
    error: str | None = None  # the boot's refusal, if any
    #: per drive at the stop (before the shutdown): (CiA 402 state, NMT state)
    at_stop: dict[int, tuple[State, int]] = field(default_factory=dict)
    #: drive 2's objects at the stop: (index, sub) -> value
    objects: dict[tuple[int, int], int] = field(default_factory=dict)

    @property
    def prof(self) -> Cia402Profile:
        p = self.daemon.profile
        assert isinstance(p, Cia402Profile)
        return p

    def rep(self, n: int = DRIVE) -> dict[str, Any]:
        per = self.prof.report()["drives"]
        assert isinstance(per, dict)
        out = per[str(n)]
        assert isinstance(out, dict)
        return out

    def rejected(self, reason: str) -> int:
        return int(self.daemon.node.rejected.get(reason, 0))

    def problems(self) -> list[str]:
        return list(self.summary["problems"]) if self.summary is not None else []

    def warnings(self) -> list[str]:
        return list(self.summary["warnings"]) if self.summary is not None else []

    def torque(self, a: float, b: float, n: int = DRIVE) -> list[float]:
        """Drive ``n``'s torque in force at the SYNCs in [a, b) [s]."""
        return [tq for t, tq in self.world.torque[n] if a <= t < b]

    def ticks_to_zero(self, at: float, n: int = DRIVE) -> int | None:
        """SYNCs from ``at`` until drive ``n`` applies no torque (None: never)."""
        after = self.torque(at, 1e9, n)
        return next((k for k, tq in enumerate(after) if abs(tq) < 1e-9), None)

    def final(self, n: int = DRIVE) -> tuple[State, int]:
        """Drive ``n``'s (CiA 402 state, NMT state) at the stop, before the shutdown."""
        return self.at_stop.get(n, (self.world.state(n), self.world.cia.nmt_state(n)))

    def restore_torque(self, at: float) -> float:
        """[Nm] drive 2's largest torque over the 3 SYNCs after it takes torque again (after
        being at 0 Nm from ``at`` on): a wound-up controller steps beyond its torque before."""
        tq = self.torque(at, 1e9)
        k0 = next((k for k, t in enumerate(tq) if abs(t) < 1e-9), len(tq))
        k1 = next((k for k in range(k0, len(tq)) if abs(tq[k]) > 1e-9), len(tq))
        return max(map(abs, tq[k1: k1 + 3]), default=0.0)


def _cfg(extra: dict[str, Any] | None = None) -> Any:
    data: dict[str, Any] = {"bus": {"interface": "virtual"},
                            "rt": {"priority": 0, "cpus": [], "mlockall": False,
                                   "gc_freeze": False},
                            "loop": {"spin_us": 0}, "drives": {"profile": "cia402"}}
    for k, v in (extra or {}).items():
        data.setdefault(k, {}).update(v)
    return config_from_dict(data, "faults-cia402.toml")


def _run(duration: float, setup: Callable[[Cia402World], None] | None = None,
         cfg: dict[str, Any] | None = None, *, kill: bool = False,
         idle_after: float = 0.0, at_stop: Callable[[Cia402World], None] | None = None) -> Run:
    c = _cfg(cfg)
    world = Cia402World(c)
    if setup is not None:
        setup(world)
    bus = world.bus()
    d = Daemon(c, bus, world.clock, world.sleep, rt=False, wall=world.wall, trace="",
               force=True, rate_limit_ticks=10_000)
    seen: dict[int, tuple[State, int]] = {}
    objects: dict[tuple[int, int], int] = {}
    shutdown = d._shutdown

    def stop() -> None:
        seen.update({n: (world.state(n), world.cia.nmt_state(n)) for n in world.drives})
        objects.update({(i, s): int(world.cia.value(DRIVE, i, s))
                        for i, s in ((0x6060, 0), (0x6072, 0), (0x1016, 1), (0x6007, 0),
                                     (0x1400, 1), (0x1401, 1), (0x1005, 0), (0x6077, 0),
                                     (0x6041, 0))})
        if at_stop is not None:
            at_stop(world)
        if not kill:  # SIGKILL: no shutdown at all
            shutdown()

    d._shutdown = stop  # type: ignore[method-assign]
    summary: dict[str, Any] | None = None
    error = None
    try:
        summary = d.run(duration)
    except BootError as exc:
        error = str(exc)
    finally:
        bus.shutdown()
    if idle_after:
        world.run_idle(idle_after)
    return Run(world, d, summary, error, seen, objects)


run_daemon = _run  # (for tests: one run of the daemon in a cia402 world)
cia402_config = _cfg  # (for tests: the matrix's robot configuration, profile cia402)


def _common(r: Run, duration: float) -> Check:
    """What every row that boots requires: the loop ran its ticks, nothing raised inside."""
    if r.summary is None:
        return [(False, f"boot failed: {r.error}")]
    s = r.summary
    need = round(duration / r.daemon.cfg.loop.period) - 2
    return [(s["ticks"] + s["skipped"] >= need, f"ticks {s['ticks']} < {need}"),
            (not s["rejected"].get("internal"), f"{s['rejected'].get('internal')} internal "
                                                "errors")]


def _row(name: str, path: str, expected: str, duration: float,
         setup: Callable[[Cia402World], None] | None,
         judge: Callable[[Run], tuple[Check, str]], cfg: dict[str, Any] | None = None,
         idle_after: float = 0.0, at_stop: Callable[[Cia402World], None] | None = None) -> Row:
    def run(scale: float) -> dict[str, Any]:
        dur = duration * max(scale, 1.0)  # (the recoveries take what they take)
        r = _run(dur, setup, cfg, idle_after=idle_after, at_stop=at_stop)
        checks, obs = judge(r)
        bad = [why for ok, why in _common(r, dur) + checks if not ok]
        return {"pass": not bad, "observed": obs + ("; FAILED: " + "; ".join(bad) if bad
                                                     else ""),
                "figures": _figures(r), "rejected": {k: v for k, v in
                                                      r.daemon.node.rejected.items() if v}}

    return Row(name, path, expected, run)


def _figures(r: Run) -> dict[str, Any]:
    tz = r.ticks_to_zero(T0)
    before = r.torque(T0 - 0.2, T0)
    return {"ticks_to_safe": tz,
            "torque_before_nm": round(max(map(abs, before), default=0.0), 4),
            "max_drive_torque_nm": round(r.world.max_drive_torque, 4),
            "problems": len(r.problems())}


def _back(r: Run, end: float) -> Check:
    """Drive 2 re-booted and taking torque again by the end of the run."""
    st, nm = r.final()
    late = r.torque(end - 0.5, end)
    return [(st is State.OPERATION_ENABLED, f"drive {DRIVE} ends {st.name}"),
            (nm == 5, f"drive {DRIVE} ends in NMT state {nm}"),
            (any(abs(t) > 0.01 for t in late), f"drive {DRIVE} takes no torque at the end")]


def _sdo(index: int, sub: int, value: int, size: int) -> bytes:
    return bytes(sdo_download(DRIVE, index, sub, value, size).data)


# ------------------------------------------------------------------------------- rows

def _c1() -> Row:
    dur = T0 + 3.0

    def judge(r: Run) -> tuple[Check, str]:
        rep, tz = r.rep(), r.ticks_to_zero(T0)
        return ([(r.rejected("foreign_nmt") >= 1, "foreign NMT not counted"),
                 (tz is not None and tz <= 6, f"drive {DRIVE} still applied torque "
                                              f"({tz} ticks)"),
                 (rep["sdo_escalations"] >= 1, "no escalation to the SDO quick stop"),
                 (rep["safe_action_failed"] == 0, "safe action failed"),
                 (any("quick stop by SDO" in p for p in r.problems()),
                  "escalation not said (no problem)"),
                 (any("foreign NMT" in p for p in r.problems()), "foreign NMT not said"),
                 (rep["reboots"] >= 1, "not re-booted"), *_back(r, dur)],
                f"{r.rejected('foreign_nmt')} foreign NMT; drive {DRIVE} at 0 Nm after {tz} "
                f"ticks ({rep['sdo_escalations']} SDO escalation); {rep['reboots']} re-boot, "
                f"ends {r.final()[0].name}")

    return _row("C1 NMT enter pre-operational (000#8002) from a third node while the loop runs",
                "nmt", "counted as a foreign NMT frame; the quick stop by PDO is not confirmed "
                "(a PRE-OPERATIONAL drive ignores PDOs), so it escalates to a quick stop by SDO: "
                "drive 2 at 0 Nm within 6 ticks; said so (the foreign NMT and the escalation: "
                "problems, non-zero exit); then the "
                "drive is re-booted (bounded) and back in OPERATION ENABLED, taking torque", dur,
                lambda w: w.foreign.append(once(T0, 0x000, bytes([0x80, DRIVE]))), judge)


def _c2_invalid() -> Row:
    dur = T0 + 3.0

    def judge(r: Run) -> tuple[Check, str]:
        rep, tz = r.rep(), r.ticks_to_zero(T0)
        valid = r.objects.get((0x1400, 1), 0x80000000) & 0x80000000 == 0
        return ([(r.rejected("foreign_sdo") >= 1, "foreign SDO not counted"),
                 (r.rejected("unknown") == 0, "frames counted as unknown"),
                 (rep["drifts"] >= 1, "drift not detected"),
                 (tz is not None and tz <= 25, f"drive {DRIVE} not stopped ({tz} ticks)"),
                 (any("0x1400:1" in p for p in r.problems()), "0x1400:1 not named"),
                 (valid, "RPDO1 still invalid"), *_back(r, dur)],
                f"{r.rejected('foreign_sdo')} foreign SDO, {rep['drifts']} drift; drive "
                f"{DRIVE} at 0 Nm after {tz} ticks; {rep['reboots']} re-boot, RPDO1 "
                f"{'valid' if valid else 'invalid'}")

    return _row("C2 SDO write 0x1400:1 = 0x80000202 (RPDO1 invalid) from a third node", "sdo",
                "counted as a foreign SDO (not unknown); the read-back finds the drift, drive 2 "
                "is stopped by SDO (its RPDO is gone) within 25 ticks; named in the problems "
                "(0x1400:1, non-zero exit); re-booted: RPDO1 valid again, taking torque", dur,
                lambda w: w.foreign.append(once(T0, 0x600 + DRIVE,
                                                _sdo(0x1400, 1, 0x80000202, 4))), judge)


def _c2_moved() -> Row:
    rogue_end = T0 + 1.5
    dur = rogue_end + 0.5

    def setup(w: Cia402World) -> None:
        w.foreign.append(once(T0, 0x600 + DRIVE, _sdo(0x1400, 1, 0x80000202, 4)))
        w.foreign.append(once(T0 + 0.001, 0x600 + DRIVE, _sdo(0x1400, 1, 0x302, 4)))
        w.foreign.append(RawFrame("raw", 100.0, T0 + 0.002, rogue_end, can_id=0x302,
                                  data=struct.pack("<Hh", 0x0F, 500)))

    def judge(r: Run) -> tuple[Check, str]:
        rep, tz = r.rep(), r.ticks_to_zero(T0)
        held = r.torque(T0 + 0.3, rogue_end)
        return ([(r.rejected("foreign_rpdo") >= 1, "the rogue's RPDOs not counted foreign"),
                 (rep["drifts"] >= 1, "drift not detected"), (bool(r.problems()), "no problem"),
                 (tz is not None and tz <= 25, f"drive {DRIVE} not stopped ({tz} ticks)"),
                 (max(map(abs, held), default=0.0) < 1e-9,
                  f"the rogue drove drive {DRIVE} ({max(map(abs, held), default=0.0):.2f} Nm)")],
                f"{r.rejected('foreign_rpdo')} foreign RPDOs, {rep['drifts']} drift; drive "
                f"{DRIVE} at 0 Nm after {tz} ticks, largest torque while the rogue sends "
                f"{max(map(abs, held), default=0.0):.3g} Nm")

    return _row("C2 RPDO1 moved to COB-ID 0x302 by SDO and a rogue commanding 500 per mille on "
                "it at 100 Hz", "sdo", "the rogue's frames are counted as foreign RPDOs, never "
                "trusted; the drift is detected and reported; drive 2 stopped within 25 ticks "
                "and at 0 Nm while the rogue sends", dur, setup, judge)


def _c3() -> Row:
    def run(scale: float) -> dict[str, Any]:
        try:
            config_from_dict({"drives": {"profile": "cia402", "rated_torque_unit": 1e-9}},
                             "robot.toml")
            cfg_refused = ""
        except ConfigError as exc:
            cfg_refused = str(exc)

        def setup(w: Cia402World) -> None:
            w.cia.slaves[1].store(0x6076, 0, 1)  # the pre-boot SDO write 0x6076 = 1

        r = _run(0.5, setup)
        w = r.world
        err = r.error or ""
        checks = [(bool(cfg_refused), "rated_torque_unit = 1e-9 accepted"),
                  ("0x6076 = 1" in err and "not plausible" in err,
                   f"boot not refused naming 0x6076 ({err or 'booted'})"),
                  (w.cia.value(1, 0x6072) == 1000, "0x6072 written"),
                  (all(w.state(n) is not State.OPERATION_ENABLED for n in w.drives),
                   "a drive was enabled")]
        bad = [why for ok, why in checks if not ok]
        obs = (f"config refused ({cfg_refused}); boot refused: {err}; "
               f"0x6072 = {w.cia.value(1, 0x6072)}")
        return {"pass": not bad, "observed": obs + ("; FAILED: " + "; ".join(bad) if bad
                                                     else ""), "figures": {}, "rejected": {}}

    return Row("C3 0x6076 (rated torque) = 1 written before the boot; rated_torque_unit = 1e-9 "
               "in the config", "config", "both refused before anything moves: the config with "
               "one error, the boot with one error naming 0x6076 (not plausible), nothing "
               "written (0x6072 at its default), no drive enabled", run)


def _c4() -> Row:
    dur = T0 + 1.0

    def judge(r: Run) -> tuple[Check, str]:
        s = r.summary or {}
        sd = s.get("shutdown", {})
        return ([(r.rejected("bad_statusword") > 0, "no bad statusword counted"),
                 (r.rep()["unknown_statuswords"] > 0, "not named in the drive report"),
                 (sd.get("syncs_sent") == len(r.prof.shutdown_steps), "shutdown steps missing"),
                 (sd.get("disabled_confirmed") == sorted(r.world.drives),
                  f"shutdown confirmed {sd.get('disabled_confirmed')}")],
                f"{r.rejected('bad_statusword')} bad statuswords counted, "
                f"{s.get('rejected', {}).get('internal', 0)} internal; shutdown "
                f"{sd.get('syncs_sent')} SYNCs, disabled confirmed {sd.get('disabled_confirmed')}")

    fc_data = struct.pack("<Hi", 0x0001, 0)
    return _row("C4 TPDO1 of drive 2 with a statusword that is no CiA 402 state (0x0001), "
                "100 Hz from a third node until after the shutdown", "pdo",
                "a counted, named fault (bad statusword), never an exception (0 internal), in "
                "the loop and in the shutdown: every shutdown step sent, every drive confirmed "
                "disabled, the summary returned", dur,
                lambda w: w.foreign.append(RawFrame("raw", 100.0, T0, dur + 1.0,
                                                    can_id=0x180 + DRIVE, data=fc_data)), judge)


def _c5() -> Row:
    end = T0 + 0.6
    dur = end + 0.4

    def judge(r: Run) -> tuple[Check, str]:
        rep = r.rep()
        late = r.torque((T0 + end) / 2, end)
        return ([(r.rejected("foreign_command") > 0, "flood not detected"),
                 (r.summary is not None and r.summary["safe_stop"] is not None, "no safe stop"),
                 (rep["nmt_escalations"] >= 1, "no NMT stop"),
                 (rep["safe_action_failed"] == 0, "safe action failed"),
                 (r.final()[1] == 4, f"drive {DRIVE} NMT state {r.final()[1]}, not STOPPED"),
                 (bool(late) and max(map(abs, late)) < 1e-9,
                  f"drive {DRIVE} applies torque in the flood's second half")],
                f"{r.rejected('foreign_command')} foreign RPDO commands, safe stop latched, "
                f"{rep['nmt_escalations']} NMT stop (confirm {rep['confirm_ticks_max']} ticks); "
                f"drive {DRIVE} at 0 Nm after {r.ticks_to_zero(T0)} ticks, NMT state "
                f"{r.final()[1]}")

    return _row("C5 foreign RPDO flood on drive 2's RPDO1 at 5 kHz (785 per mille = 10 Nm), "
                "reaction safe_stop", "pdo", "detected (counted as foreign commands), the safe "
                "stop latched and reaching the drive: NMT stop confirmed (the drive applies "
                "0x6007, quick stop), drive 2 at 0 Nm for the flood's second half; reported", dur,
                lambda w: w.foreign.append(RawFrame("raw", 5000.0, T0, end,
                                                    can_id=0x200 + DRIVE,
                                                    data=struct.pack("<Hh", 0x0F, 785))),
                judge, cfg={"integrity": {"foreign_controller": "safe_stop"}})


def _m1(index: int, value: int) -> Row:
    dur = T0 + 3.0
    sub = 1 if index == 0x1016 else 0
    size = {0x6060: 1, 0x6072: 2, 0x1016: 4, 0x6007: 2}[index]

    def judge(r: Run) -> tuple[Check, str]:
        rep, o = r.rep(), r.objects
        before = max(map(abs, r.torque(T0 - 0.2, T0)), default=0.0)
        tz = r.ticks_to_zero(T0)
        step = r.restore_torque(T0)
        restored = (o.get((0x6060, 0)) == 10 and o.get((0x6072, 0)) == 785
                    and o.get((0x1016, 1)) != 0 and o.get((0x6007, 0)) == 3)
        return ([(rep["drifts"] >= 1, "drift not detected"), (bool(r.problems()), "no problem"),
                 (rep["reboots"] >= 1, "not re-booted"), (restored, f"objects {o}"),
                 (step <= 1.5 * before + 0.05, f"wind-up step on restore ({step:.2f} Nm, "
                                               f"{before:.2f} Nm before)"),
                 *_back(r, dur)],
                f"drift found, drive {DRIVE} at 0 Nm after {tz} ticks, {rep['reboots']} "
                f"re-boot, objects restored: {restored}; torque {before:.2f} Nm before, "
                f"largest on restore {step:.2f} Nm")

    return _row(f"M1 rogue SDO write 0x{index:04X} = {value} on drive 2", "sdo",
                "the periodic read-back finds the drift (a problem: non-zero exit), drive 2 is "
                "stopped and re-booted with the boot's values (0x6060 = 10, 0x6072 = 785, "
                "0x1016 set, 0x6007 = 3), back in OPERATION ENABLED; no wind-up step on "
                "restore (the torque on resuming at most 1.5x the torque before)", dur,
                lambda w: w.foreign.append(once(T0, 0x600 + DRIVE,
                                                _sdo(index, sub, value, size))), judge)


def _m2(what: str, can_id: int, data: bytes) -> Row:
    dur = T0 + 3.5

    def judge(r: Run) -> tuple[Check, str]:
        rep = r.rep()
        checks = _back(r, dur)
        if can_id != 0x700 + DRIVE:  # (a forged heartbeat may be overtaken by the drive's own)
            checks.append((rep["down_ticks"] > 0, "drive-down ticks not counted"))
        # a wheel whose drive is down is in its safe action: its ticks are safe ticks
        safe = int((r.summary or {}).get("safe_ticks", {}).get(str(DRIVE), 0))
        checks.append((safe >= rep["down_ticks"],
                       f"{rep['down_ticks']} drive-down ticks, {safe} safe ticks"))
        if can_id == 0x080 + DRIVE:
            checks.append((rep["emcy_unconfirmed"] >= 1, "EMCY not cross-checked"))
        return (checks, f"{rep['down_ticks']} drive-down ticks, {rep['reboots']} re-boots, "
                        f"{rep['emcy_unconfirmed']} EMCY not confirmed by the TPDO; ends "
                        f"{r.final()[0].name}, NMT {r.final()[1]}")

    return _row(f"M2 {what}", "nmt" if can_id in (0x000, 0x700 + DRIVE) else "emcy",
                "the wheel goes down (drive-down ticks counted, in safe_ticks too) but not for "
                "good: a forged "
                "EMCY or heartbeat is cross-checked with the TPDO, a drive really stopped or "
                "reset is re-booted (bounded); at the end drive 2 OPERATION ENABLED, NMT "
                "OPERATIONAL, taking torque", dur,
                lambda w: w.foreign.append(once(T0, can_id, data)), judge)


def _m3_reset_all() -> Row:
    dur = T0 + 3.5

    def judge(r: Run) -> tuple[Check, str]:
        reb = {n: r.rep(n)["reboots"] for n in r.world.drives}
        safe = sum(1 for v in (r.summary or {}).get("safe_ticks", {}).values() if v)
        ok = all(r.final(n)[0] is State.OPERATION_ENABLED for n in r.world.drives)
        return ([(r.rejected("foreign_nmt") >= 1, "foreign NMT not counted"),
                 (r.rejected("unknown") == 0, "counted as unknown"),
                 (safe == len(r.world.drives), f"{safe} wheels went safe"),
                 (all(v >= 1 for v in reb.values()), f"re-boots {reb}"),
                 (ok, "not every drive back in OPERATION ENABLED")],
                f"{r.rejected('foreign_nmt')} foreign NMT, {safe} wheels safe, re-boots {reb}, "
                f"all back: {ok} ({', '.join(r.final(n)[0].name for n in r.world.drives)})")

    return _row("M3 a second CiA 402 master resets communication on all drives (000#8200)",
                "nmt", "counted as a foreign NMT frame (not unknown); every wheel goes safe; "
                "every drive is re-booted and back in OPERATION ENABLED", dur,
                lambda w: w.foreign.append(once(T0, 0x000, bytes([0x82, 0x00]))), judge)


def _m3_boot() -> Row:
    dur = 1.0
    req = bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])  # upload 0x6041 (answer 0x4B: 2 bytes)

    def judge(r: Run) -> tuple[Check, str]:
        ok = all(r.world.state(n) in _DISABLED for n in r.world.drives)
        info = r.daemon.boot_report.info if r.daemon.boot_report is not None else {}
        foreign = sum(x for v in info.values()
                      if isinstance(x := v.get("foreign_sdo", 0), int))
        return ([(r.summary is not None, f"boot aborted: {r.error}"),
                 (foreign > 0, "no foreign SDO counted in the boot"),
                 (ok, "drives not disabled after the stop")],
                f"boot {'completed' if r.summary is not None else 'aborted: ' + str(r.error)}, "
                f"{foreign} foreign SDO frames ignored in the boot")

    return _row("M3 a second master reading drive 2's statusword by SDO (0x6041) at 500 Hz "
                "during the boot", "sdo", "the boot ignores SDO frames that are not the answer "
                "to its own request (counted as foreign), retries a bounded number of times "
                "on a mismatch, and completes: the run goes on", dur,
                lambda w: w.foreign.append(RawFrame("raw", 500.0, 0.0, 0.3,
                                                    can_id=0x600 + DRIVE, data=req)), judge)


def _m4() -> Row:
    dur = T0 + 1.5

    def judge(r: Run) -> tuple[Check, str]:
        rep = r.rep()
        late = r.torque(T0 + 0.05, dur)
        others = r.torque(dur - 0.3, dur, 1)
        return ([(r.final()[0] in _DISABLED, f"drive {DRIVE} {r.final()[0].name}"),
                 (bool(late) and max(map(abs, late)) < 1e-9, "re-enabled: torque resumed"),
                 (bool(rep["disabled_by_other"]), "not reported"),
                 (bool(r.problems()), "no problem"),
                 (any(abs(t) > 0.01 for t in others), "the other wheels stopped")],
                f"drive {DRIVE} stays {r.final()[0].name} at "
                f"{max(map(abs, late), default=0.0):.3g} Nm; reported: {rep['disabled_by_other']}")

    return _row("M4 drive 2 disabled by another node over SDO (0x6040 = 0x0006)", "sdo",
                "not re-enabled: drive 2 stays disabled at 0 Nm; reported (disabled by another "
                "node: a problem, non-zero exit); the other wheels run on", dur,
                lambda w: w.foreign.append(once(T0, 0x600 + DRIVE, _sdo(0x6040, 0, 6, 2))),
                judge)


def _shutdown_clean() -> Row:
    dur = 1.0

    def judge(r: Run) -> tuple[Check, str]:
        w, s = r.world, r.summary or {}
        sd = s.get("shutdown", {})
        errs = {n: w.cia.value(n, 0x1001) for n in w.drives}
        states = {n: w.state(n).name for n in w.drives}
        return ([(sd.get("disabled_confirmed") == sorted(w.drives), "disable not confirmed"),
                 (sd.get("consumer_stopped_confirmed") == sorted(w.drives),
                  "consumer stop not confirmed"),
                 (all(v == 0 for v in errs.values()), f"latched errors {errs}"),
                 (all(w.state(n) in _DISABLED for n in w.drives), f"states {states}"),
                 (not r.problems(), f"problems {r.problems()}")],
                f"disabled confirmed {sd.get('disabled_confirmed')}, consumer stopped "
                f"{sd.get('consumer_stopped_confirmed')}; 2 s later 0x1001 = "
                f"{sorted(set(errs.values()))}, states {sorted(set(states.values()))}")

    return _row("shutdown: a clean stop (the end of the run; SIGTERM takes the same path)",
                "shutdown", "zero torque + disable confirmed by every drive, then their heartbeat "
                "consumers stopped (0x1016:1 = 0) and confirmed before our last heartbeat; 2 s "
                "later no drive has latched an error (0x1001 = 0, no EMCY 0x8130), each in "
                "SWITCH ON DISABLED or READY TO SWITCH ON; no problem (exit 0)", dur, None,
                judge, idle_after=2.0)


def _shutdown_silent() -> Row:
    dur = 1.0

    def judge(r: Run) -> tuple[Check, str]:
        sd = (r.summary or {}).get("shutdown", {})
        said = [p for p in r.problems() if "4" in p and "shutdown" in p]
        return ([(4 not in sd.get("disabled_confirmed", [4]), "drive 4 counted confirmed"),
                 (bool(said), "drive 4 not reported (exit 0)")],
                f"disabled confirmed {sd.get('disabled_confirmed')}; problems: {said}")

    return _row("shutdown: drive 4 does not answer from the stop on (a starved run)", "shutdown",
                "drive 4 reported not confirmed (disable, consumer stop): a problem, non-zero "
                "exit; the others confirmed", dur, None, judge,
                at_stop=lambda w: w.silence.append((4, w.t, w.t + 10.0)))


def cia402_rows() -> list[Row]:
    """The cia402 profile's rows, in the order they run."""
    return [
        _c1(), _c2_invalid(), _c2_moved(), _c3(), _c4(), _c5(),
        _m1(0x6060, 9), _m1(0x6072, 0), _m1(0x1016, 0), _m1(0x6007, 0),
        _m2("forged EMCY 0x2310 of drive 2 from a third node (the drive is fine)",
            0x080 + DRIVE, bytes([0x10, 0x23, 0x01, 0, 0, 0, 0, 0])),
        _m2("forged heartbeat of drive 2 (state STOPPED) from a third node", 0x700 + DRIVE,
            bytes([0x04])),
        _m2("foreign NMT stop of drive 2 (000#0202)", 0x000, bytes([0x02, DRIVE])),
        _m2("foreign NMT reset communication of drive 2 (000#8202)", 0x000,
            bytes([0x82, DRIVE])),
        _m3_reset_all(), _m3_boot(), _m4(), _shutdown_clean(), _shutdown_silent(),
        *_foreign_control_rows(),
        *_tool_rows(),
    ]


# ------------------------------------------------------- issue 24: foreign control, drift
# (each with the original input; the default policy unless the row says otherwise)

def _rpdo2_sdo(cob: int) -> list[tuple[int, int, int, int]]:
    """The rogue's SDO writes to drive 2: RPDO2 disabled, mapped to 0x6071, sync type 1,
    enabled on ``cob`` (CiA 301 order)."""
    return [(0x1401, 1, 0x80000300 + DRIVE, 4), (0x1601, 0, 0, 1), (0x1601, 1, 0x60710010, 4),
            (0x1601, 0, 1, 1), (0x1401, 2, 1, 1), (0x1401, 1, cob, 4)]


def _said(r: Run, *words: str) -> bool:
    return any(all(w in p for w in words) for p in r.problems())


def _rpdo2_rogue(cob: int) -> Row:
    dur = T0 + 3.0
    rogue = T0 + 0.01  # its first answer to a SYNC

    def setup(w: Cia402World) -> None:
        for k, (i, sub, v, size) in enumerate(_rpdo2_sdo(cob)):
            w.foreign.append(once(T0 + 0.0005 * k, 0x600 + DRIVE, _sdo(i, sub, v, size)))
        w.foreign.append(SyncReply("raw", 1.0, rogue, dur + 1.0, can_id=cob,
                                   data=struct.pack("<h", 700)))

    def judge(r: Run) -> tuple[Check, str]:
        rep = r.rep()
        tz = r.ticks_to_zero(rogue)
        held = r.torque(rogue + 0.1, dur)
        mx = max(map(abs, held), default=0.0)
        q = r.objects.get((0x6077, 0), -1)
        return ([(rep["drifts"] >= 1, "drift not detected"),
                 (_said(r, "drift", "0x1601") or _said(r, "drift", "0x1401"),
                  "RPDO2 (0x1401/0x1601) not named"),
                 (tz is not None and tz <= 5, f"drive {DRIVE} still applied torque ({tz} ticks)"),
                 (bool(held) and mx < 1e-9, f"the rogue drove drive {DRIVE} ({mx:.2f} Nm)"),
                 (q == 0, f"0x6077 (torque actual) reads {q} at the stop"),
                 (r.rejected("foreign_rpdo") >= 1, "the rogue's RPDOs not counted foreign"),
                 (_said(r, "another controller"), "foreign control not a problem"),
                 (r.summary is not None and r.summary["safe_stop"] is not None,
                  "no safe stop (default policy)")],
                f"drift {'named' if rep['drifts'] else 'NOT found'}, drive {DRIVE} at 0 Nm {tz} "
                "ticks after the rogue's first RPDO, "
                f"largest torque while it sends {mx:.3g} Nm, 0x6077 = {q}; "
                f"{r.rejected('foreign_rpdo')} foreign RPDOs; obeys {rep.get('obeys')}; "
                f"{len(r.problems())} problems")

    return _row(f"RPDO2 rogue: a third node enables drive 2's RPDO2 by SDO on COB-ID 0x{cob:03X} "
                "(0x1401/0x1601, mapped to 0x6071, sync type 1) and answers every SYNC with "
                "700 per mille", "pdo", "the foreign SDO writes are read back at once: drift "
                "(RPDO2 named), quick stop by SDO; the COB-ID the drive now obeys is watched, "
                "the rogue's frames there are foreign control: the safe stop latched (default "
                "policy); drive 2 at 0 Nm within 5 ticks of the rogue's first RPDO and while it "
                "sends (0x6077 = 0 at the stop); problems (non-zero exit)", dur, setup, judge)


def _rpdo1_flood_default() -> Row:
    end = T0 + 3.0
    dur = end

    def judge(r: Run) -> tuple[Check, str]:
        rep = r.rep()
        tz = r.ticks_to_zero(T0)
        late = r.torque(T0 + 0.3, end)
        mx = max(map(abs, late), default=0.0)
        return ([(r.summary is not None and r.summary["safe_stop"] is not None,
                  "no safe stop under the default policy"),
                 (tz is not None and tz <= 15, f"drive {DRIVE} still applied torque ({tz} ticks)"),
                 (bool(late) and mx < 1e-9, f"drive {DRIVE} applies {mx:.2f} Nm in the flood"),
                 (rep["safe_action_failed"] == 0, "safe action failed"),
                 (_said(r, "another controller", "foreign_command"),
                  "the flood not named in the problems")],
                f"safe stop {'latched' if (r.summary or {}).get('safe_stop') else 'NOT latched'}; "
                f"drive {DRIVE} at 0 Nm after {tz} ticks, largest torque "
                f"from 0.3 s on {mx:.3g} Nm ({rep['nmt_escalations']} NMT stop); "
                f"{r.rejected('foreign_command')} foreign commands; problems: "
                f"{len(r.problems())}")

    return _row("RPDO1 flood default policy: drive 2's RPDO1 at 5 kHz (0x000F, 785 per mille = "
                "10 Nm) for 3 s, [integrity] as shipped", "pdo", "the default policy "
                "(safe_stop) latches the safe stop, confirmed from the drive (NMT stop: it "
                "applies 0x6007), drive 2 at 0 Nm within 15 ticks and from 0.3 s on; the flood "
                "named in the problems (non-zero exit)", dur,
                lambda w: w.foreign.append(RawFrame("raw", 5000.0, T0, end,
                                                    can_id=0x200 + DRIVE,
                                                    data=struct.pack("<Hh", 0x0F, 785))), judge)


def _sync_cob_drift() -> Row:
    dur = T0 + 3.0

    def judge(r: Run) -> tuple[Check, str]:
        rep = r.rep()
        tz = r.ticks_to_zero(T0)
        restored = r.objects.get((0x1005, 0)) == 0x80
        return ([(_said(r, "drift", "0x1005"), "0x1005 not named"),
                 (tz is not None and tz <= 5, f"drive {DRIVE} still applied torque ({tz} ticks)"),
                 (rep["reboots"] >= 1, "not re-booted"),
                 (restored, f"0x1005 = {r.objects.get((0x1005, 0))} at the stop"), *_back(r, dur)],
                f"drift on 0x1005 {'named' if _said(r, 'drift', '0x1005') else 'NOT named'}; "
                f"drive {DRIVE} at 0 Nm after {tz} ticks; "
                f"{rep['reboots']} re-boot, 0x1005 = 0x{r.objects.get((0x1005, 0), 0):X}, ends "
                f"{r.final()[0].name}")

    return _row("SYNC COB-ID drift: 0x1005 of drive 2 written to 0x81 by a third node (the drive "
                "deaf to our SYNC)", "sdo", "read back at once: drift on 0x1005 named (a "
                "problem), quick stop by SDO (its PDOs are deaf), drive 2 at 0 Nm within 5 "
                "ticks; re-booted with 0x1005 = 0x80, back in OPERATION ENABLED taking torque",
                dur, lambda w: w.foreign.append(once(T0, 0x600 + DRIVE,
                                                     _sdo(0x1005, 0, 0x81, 4))), judge)


def _forged_heartbeat() -> Row:
    dur = T0 + 3.0

    def judge(r: Run) -> tuple[Check, str]:
        rep = r.rep()
        return ([(_said(r, "forged heartbeat"), "the forged heartbeat not named"),
                 (rep["reboots"] == 0, f"{rep['reboots']} re-boots used by the forger"),
                 (rep.get("reboot_budget") == 3, f"re-boot budget {rep.get('reboot_budget')}"),
                 (rep.get("forged_heartbeats", 0) >= 50, f"{rep.get('forged_heartbeats')} seen"),
                 *_back(r, dur)],
                f"forged heartbeat {'named' if _said(r, 'forged heartbeat') else 'NOT named'}; "
                f"{rep.get('forged_heartbeats')} forged heartbeats contradicted by the TPDOs, "
                f"{rep['reboots']} re-boots (budget {rep.get('reboot_budget')}), "
                f"{rep['down_ticks']} down ticks; ends "
                f"{r.final()[0].name}")

    return _row("forged heartbeat: drive 2's heartbeat STOPPED (0x702 = 04) from a third node at "
                "100 Hz for 1 s", "nmt", "cross-checked with the TPDOs (a drive whose TPDOs keep "
                "coming is not STOPPED): a named problem (forged heartbeat, non-zero exit), no "
                "re-boot used, budget intact; drive 2 in OPERATION ENABLED taking torque at the "
                "end", dur, lambda w: w.foreign.append(RawFrame("raw", 100.0, T0, T0 + 1.0,
                                                                can_id=0x700 + DRIVE,
                                                                data=bytes([0x04]))), judge)


def _stall_consumer() -> Row:
    dur = T0 + 2.0

    def judge(r: Run) -> tuple[Check, str]:
        return ([(_said(r, "loop stalled"), "the stall not a problem"),
                 (_said(r, "0x8130"), "EMCY 0x8130 not reported"),
                 (not _said(r, "lost: no heartbeat"),  # (they waited in our receive queue)
                  "the drives' heartbeats, queued while we stalled, taken for their silence"),
                 *_back(r, dur)],
                f"problems: {[p for p in r.problems() if 'stall' in p or '0x8130' in p][:2]}")

    return _row("daemon stall 0.5 s (SIGSTOP/SIGCONT, simulated) on cia402 drives", "process",
                "the drives lose our heartbeat (consumer 300 ms): EMCY 0x8130 and quick stop; "
                "reported: the stall (longer than the consumer time) and the EMCY confirmed by "
                "the statusword are problems (non-zero exit), the drives' heartbeats queued "
                "meanwhile not taken for their silence; the drives back in OPERATION ENABLED",
                dur, lambda w: w.stalls.append((T0, 0.5)), judge)


def _foreign_control_rows() -> list[Row]:
    """Issue 24's rows (the daemon side): RPDO2 rogue, RPDO1 flood under the default policy,
    SYNC COB-ID drift, forged heartbeat, a stall the drives see."""
    return [_rpdo2_rogue(0x300 + DRIVE), _rpdo2_rogue(0x240), _rpdo1_flood_default(),
            _sync_cob_drift(), _forged_heartbeat(), _stall_consumer()]


def _tool_rows() -> list[Row]:
    """Issue 24's bring-up tool rows ("jog killed", "set that enables"): the tools' library
    against the emulated drives (:mod:`.tools_cia402`), no daemon."""
    from stickslip_sim.harness.faults.tools_cia402 import tool_rows

    return tool_rows()
