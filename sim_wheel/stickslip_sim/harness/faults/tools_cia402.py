"""Fault-matrix rows for the bring-up tools (``stickslip drives``) against emulated EPOS4 drives.

Issue 24's "jog killed" and "set that enables": the tools' own library
(:mod:`stickslip_fw.bringup.jog`, :mod:`stickslip_fw.bringup.objects`, imported when a row runs)
on a python-can virtual bus, in front of the CiA 402 drive emulator fed by a thread on the wall
clock (:class:`ToolBench`), as the tools run against a real drive.

A SIGKILL is what the bus sees of it: from one moment on, not one more frame leaves the tool
(:class:`_DyingBus` drops every send from then on, its heartbeat included; the tool's own
clean-up goes nowhere). The drive must then disable itself, by its own guard. The time it takes
is judged against the emulator feeder's own largest gap around it (a starved host delays the
drive's clock as much), so the row does not depend on the host's speed.
"""

from __future__ import annotations

import itertools
import struct
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import can
from stickslip_fw.config import DrivesConfig
from stickslip_fw.wire import ds402

from stickslip_sim.harness.faults.rows import Row

__all__ = ["ToolBench", "tool_rows"]

_GUARD_BOUND_S = 0.2  # the bound: the drive disabled within 200 ms of the last beat
_EMCY_HEARTBEAT = 0x8130


class _DyingBus(can.BusABC):
    """A virtual bus end that stops sending anything once :attr:`dead` is set (SIGKILL)."""

    def __init__(self, channel: str) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel)
        self.dead = threading.Event()
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self.dead.is_set():
            self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self._inner.shutdown()


class _Quiet:
    """canopen's logger at CRITICAL until :meth:`restore`."""

    def __init__(self) -> None:
        import logging

        self.log = logging.getLogger("canopen")
        self.level = self.log.level
        self.log.setLevel(logging.CRITICAL)

    def restore(self) -> None:
        self.log.setLevel(self.level)


@dataclass
class ToolBench:
    """The CiA 402 emulator on a virtual channel, fed by a thread (wall-clock time since
    start); it records every frame it hears or sends ``(t, id, data)``, drive states per
    iteration, and the largest gap between its iterations. Each frame is handed to the
    emulator at the time it was sent (its virtual-bus timestamp), every queued frame before
    the drives' timeouts are checked, so a feeder that falls behind does not make a drive see
    a heartbeat late."""

    nodes: tuple[int, ...] = (2, 3)
    channel: str = field(default_factory=lambda: f"faults-tools-{uuid.uuid4().hex[:8]}")
    frames: list[tuple[float, int, bytes]] = field(default_factory=list)
    #: (t, node, CiA 402 state, torque actual 0x6077) after each SYNC heard
    at_sync: list[tuple[float, int, ds402.State, int]] = field(default_factory=list)
    #: (t, node, state) at every change of a drive's CiA 402 state
    changes: list[tuple[float, int, ds402.State]] = field(default_factory=list)
    gaps: list[tuple[float, float]] = field(default_factory=list)  # (t, gap) [s]

    def __post_init__(self) -> None:
        from stickslip_sim.config import build_drives, build_plant, emulator_config
        from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode

        cfg = emulator_config({})
        self.emu = Cia402DriveEmulatorNode(
            build_plant(cfg, self.nodes), build_drives(cfg, self.nodes),
            scale=ds402.TorqueScale(rated_torque=0.177), heartbeat_period=0.1)
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.lock = threading.Lock()
        self._wall0 = time.time()
        self._t_emu = 0.0  # the emulator's time (monotonic)
        self._stop = threading.Event()
        self._state = {n: self.emu.state(n) for n in self.nodes}
        with self.lock:
            self._send(self.emu.power_on(0.0))
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def now(self) -> float:
        """[s] since the start, on the clock python-can's virtual bus stamps frames with."""
        return time.time() - self._wall0

    def _send(self, msgs: list[can.Message]) -> None:
        for m in msgs:
            self.frames.append((self.now(), m.arbitration_id, bytes(m.data)))
            self.bus.send(m)

    def _loop(self) -> None:
        last = self.now()
        while not self._stop.is_set():
            msg = self.bus.recv(0.002)
            with self.lock:
                t = self.now()
                self.gaps.append((t, t - last))
                last = t
                while msg is not None:  # every frame queued, each at the time it was sent
                    tm = min(max(self._t_emu, msg.timestamp - self._wall0), self.now())
                    self._t_emu = tm
                    self.frames.append((tm, msg.arbitration_id, bytes(msg.data)))
                    self._send(self.emu.handle(msg, tm))
                    if msg.arbitration_id == 0x080:
                        for n in self.nodes:
                            self.at_sync.append((tm, n, self.emu.state(n),
                                                 int(self.emu.value(n, 0x6077))))
                    self._changes(tm)
                    msg = self.bus.recv(0)
                self._t_emu = max(self._t_emu, self.now())
                self._send(self.emu.heartbeats(self._t_emu))
                self._changes(self._t_emu)

    def _changes(self, t: float) -> None:
        for n in self.nodes:
            st = self.emu.state(n)
            if st is not self._state[n]:
                self._state[n] = st
                self.changes.append((t, n, st))

    def state(self, n: int) -> ds402.State:
        with self.lock:
            return self.emu.state(n)

    def link(self, timeout: float = 0.5, dying: bool = False) -> Any:
        """A tool's DriveLink on the channel (``dying``: over a :class:`_DyingBus`)."""
        from stickslip_fw.bringup.drives import DriveLink

        bus: can.BusABC = _DyingBus(self.channel) if dying else can.Bus(
            interface="virtual", channel=self.channel)
        return DriveLink(bus, timeout)

    def max_gap(self, a: float, b: float) -> float:
        """[s] the feeder's largest gap between iterations in [a, b]."""
        return max((g for t, g in self.gaps if a <= t <= b), default=0.0)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.bus.shutdown()


def _jog_ok(b: ToolBench, res: Any, t0: float) -> tuple[bool, str]:
    """A later jog ended ok, or its own drive stopped it because the host starved the jog's
    heartbeat beyond the consumer time (measured from the beats' send times: the guard
    doing its job, not a failure of the tools)."""
    from stickslip_fw.bringup.guard import GUARD_CONSUMER_MS, GUARD_ID

    if res.ok:
        return True, "ok"
    beats = [t for t, i, _ in b.frames if i == 0x700 + GUARD_ID and t >= t0]
    gap = max((y - x for x, y in itertools.pairwise(beats)), default=0.0)
    if "left OPERATION ENABLED" in (res.error or "") and gap > GUARD_CONSUMER_MS / 1000:
        return True, f"stopped by its drive's guard: the host starved its heartbeat {gap:.3f} s"
    return False, f"not ok: {res.error or res.restore_errors}"


def _jog_killed(scale: float) -> dict[str, Any]:
    from stickslip_fw.bringup.guard import GUARD_ID
    from stickslip_fw.bringup.jog import jog

    drives = DrivesConfig(step_timeout=1.0)
    b = ToolBench()
    bad: list[str] = []
    quiet = _Quiet()  # the killed tool's own SDO timeouts: canopen logs each
    try:
        link = b.link(0.3, dying=True)
        killed_at: list[float] = []

        def kill(_s: Any) -> None:  # at the first sample, the drive taking 2 Nm: SIGKILL
            if not killed_at:
                killed_at.append(b.now())
                link.network.bus.dead.set()

        res = jog(link, 2, 2.0, 3.0 * max(scale, 1.0), drives, listen=0.2, on_sample=kill)
        link.close()
        t_end = time.monotonic() + 3.0
        while b.state(2) is not ds402.State.SWITCH_ON_DISABLED and time.monotonic() < t_end:
            time.sleep(0.01)
        t_kill = killed_at[0] if killed_at else float("inf")
        beats = [t for t, i, _ in b.frames if i == 0x700 + GUARD_ID and t <= t_kill]
        t_last = max(beats, default=float("nan"))
        off = [t for t, n, st in b.changes if n == 2 and t > t_kill
               and st is not ds402.State.OPERATION_ENABLED]
        emcy = [t for t, i, d in b.frames if i == 0x082 and len(d) >= 2
                and struct.unpack_from("<H", d)[0] == _EMCY_HEARTBEAT]
        took = off[0] - t_last if off else None
        gap = b.max_gap(t_last, off[0]) if off else 0.0
        with b.link(0.5) as reader:  # the drive's statusword read back with canopen
            sw = reader.statusword(2)
        state = ds402.state_of(sw)
        bad += [m for ok, m in (
            (bool(killed_at), "the jog never sampled (not enabled)"),
            (res.guarded, "the jog did not arm the drive's guard"),
            (took is not None, "drive 2 never left OPERATION ENABLED"),
            (took is None or took <= _GUARD_BOUND_S + gap,
             f"drive 2 disabled {took} s after the last heartbeat (bound {_GUARD_BOUND_S} s "
             f"+ feeder gap {gap:.3f} s)"),
            (state is ds402.State.SWITCH_ON_DISABLED, f"0x6041 = {sw:#06x} ({state.name})"),
            (bool(emcy), "no EMCY 0x8130")) if not ok]
        # a later jog of drive 3, with its SYNC: drive 2 must not move
        t3 = b.now()
        with b.link(0.5) as link3:
            res3 = jog(link3, 3, 1.0, 0.5, drives, listen=0.2)
        d2 = [(st, tq) for t, n, st, tq in b.at_sync if n == 2 and t >= t3]
        moved = [tq for st, tq in d2 if tq != 0 or st is ds402.State.OPERATION_ENABLED]
        ok3, how3 = _jog_ok(b, res3, t3)
        bad += [m for ok, m in (
            (ok3, f"jog 3 {how3}"),
            (bool(d2), "no SYNC of jog 3 heard"),
            (not moved, f"drive 2 took torque on jog 3's SYNC: {moved[:3]}")) if not ok]
        how = ("NOT disabled" if took is None else
               f"disabled by its own guard {took:.3f} s after the last heartbeat")
        obs = (f"jog of drive 2 (2 Nm, {res.per_mille} per mille) killed "
               f"{killed_at[0] if killed_at else float('nan'):.2f} s in; drive 2 {how}"
               f" (EMCY 0x8130: {'yes' if emcy else 'no'}), 0x6041 = {sw:#06x} "
               f"({state.name}); a later jog of drive 3 ({how3}, {len(d2)} SYNCs): drive 2 "
               "applied "
               f"{'nothing' if not moved else 'torque'}")
        figs = {"guard_s": None if took is None else round(took, 4),
                "feeder_gap_s": round(gap, 4), "statusword": sw}
    finally:
        b.close()
        quiet.restore()
    return {"pass": not bad, "observed": obs + ("; FAILED: " + "; ".join(bad) if bad else ""),
            "figures": figs, "rejected": {}}


def _set_enables(scale: float) -> dict[str, Any]:
    from stickslip_fw.bringup.jog import jog
    from stickslip_fw.bringup.objects import ObjectError, set_object

    drives = DrivesConfig(step_timeout=1.0)
    b = ToolBench()
    bad: list[str] = []
    refused: list[str] = []
    try:
        n0 = len(b.frames)
        with b.link(0.5) as link:
            for obj, value in ((0x6040, "6"), (0x6040, "7"), (0x6040, "15"), (0x6071, "500"),
                               (0x1401, "0x302"), (0x1601, "1")):
                sub = 1 if obj in (0x1401,) else 0
                try:
                    set_object(link, 2, obj, sub, value)
                    bad.append(f"0x{obj:04X} = {value} written")
                except ObjectError as exc:
                    if "refused without --force" not in str(exc):
                        bad.append(f"0x{obj:04X}: {exc}")
                    refused.append(f"0x{obj:04X}={value}")
            mode = set_object(link, 2, 0x6060, 0, "10")  # a disabled drive: allowed, harmless
        writes = [d for t, i, d in b.frames[n0:] if i == 0x602 and d[0] & 0xE0 == 0x20
                  and d[1:3] != b"\x60\x60"]
        st = b.state(2)
        t3 = b.now()
        with b.link(0.5) as link3:
            res3 = jog(link3, 3, 1.0, 0.5, drives, listen=0.2)
        ok3, how3 = _jog_ok(b, res3, t3)
        d2 = [(s, tq) for t, n, s, tq in b.at_sync if n == 2 and t >= t3]
        moved = [tq for s, tq in d2 if tq != 0 or s is ds402.State.OPERATION_ENABLED]
        bad += [m for ok, m in (
            (writes == [], f"{len(writes)} SDO downloads reached drive 2"),
            (st is ds402.State.SWITCH_ON_DISABLED, f"drive 2 {st.name}"),
            (ok3, f"jog 3 {how3}"), (bool(d2), "no SYNC of jog 3 heard"),
            (not moved, f"drive 2 took torque on jog 3's SYNC: {moved[:3]}")) if not ok]
        obs = (f"refused without --force, nothing written: {', '.join(refused)}; 0x6060 = "
               f"{mode.value} on the disabled drive written (it enables nothing); drive 2 "
               f"stays {st.name}; a later jog of drive 3 ({how3}, {len(d2)} SYNCs): drive 2 "
               "applied "
               f"{'nothing' if not moved else 'torque'}")
    finally:
        b.close()
    return {"pass": not bad, "observed": obs + ("; FAILED: " + "; ".join(bad) if bad else ""),
            "figures": {"refused": len(refused)}, "rejected": {}}


def tool_rows() -> list[Row]:
    """Issue 24's bring-up tool rows: "jog killed" and "set that enables"."""
    return [
        Row("jog killed: `drives jog 2 --torque 2` dies while drive 2 takes torque (as by "
            "SIGKILL: not one frame more; the real SIGKILL: tests/test_redteam_tools.py)",
            "tools", "the drive disables itself by its own guard (heartbeat consumer of the "
            "jog's heartbeat, 0x6007 disable voltage) within 200 ms of the jog's last "
            "heartbeat (EMCY 0x8130; 0x6041 read back: SWITCH ON DISABLED); a later jog of "
            "drive 3 (its SYNC) does not move drive 2", _jog_killed),
        Row("set that enables: `drives set 2` 0x6040 = 6/7/15, 0x6071 = 500, RPDO2 0x1401/0x1601",
            "tools", "each refused in one line without --force, nothing written to drive 2; "
            "it stays SWITCH ON DISABLED and a later jog of drive 3 does not move it",
            _set_enables),
    ]
