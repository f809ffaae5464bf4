"""A simulated world for the real daemon: clock, bus and six emulated drives in one process.

The :class:`~stickslip_fw.runtime.daemon.Daemon` runs unchanged on it: ``world.clock`` and
``world.sleep`` are its clock and sleep (simulated nanoseconds: sleeping advances the world),
``world.bus()`` is its python-can bus. Behind the bus the drives behave as ``stickslip
emulate`` does (one plant behind one DriveModel per node, stepped in whole
``plant_dt`` steps from the first SYNC, a SYNC answered after ``latency`` with the sample at
that plant step, commands applied at the next SYNC, watchdog, heartbeats, a SYNC sooner than a
quarter period after the previous one ignored). Nothing sleeps, so fault runs are fast and,
with a seeded :class:`~stickslip_sim.harness.faults.bus.FaultBus` between daemon and world, exactly
reproducible.

World-side faults (other nodes and the drives themselves): a drive that stops answering
(``silence``), a drive whose encoder count freezes (``freeze``), a stall of the daemon
process (``stall``: the world goes on while the daemon is stopped, as with SIGSTOP/SIGCONT),
a foreign sender of SYNC or DRIVE_COMMAND frames (``foreign``), a tuning flood (``flood``).
Every frame on the medium is kept in :attr:`log` as ``(t_s, sender, message)``.
"""

from __future__ import annotations

import heapq
import itertools
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import can
from stickslip_fw.config import NODES, RobotConfig
from stickslip_fw.wire.frames import CanAdapter, TuneRequest
from stickslip_fw.wire.screen import screen_frame

from stickslip_sim.config import build_drives, build_plant, emulator_config_of
from stickslip_sim.drives.model import SyncGate
from stickslip_sim.drives.native import DriveEmulatorNode

__all__ = ["Foreign", "SimWorld"]


@dataclass(frozen=True)
class Foreign:
    """Another node putting frames on the medium from ``start`` to ``end`` [s] at ``hz``."""

    kind: str  # "sync" | "command" | "tune_set" | "tune_get_bad_wheel" | "tune_tau_max"
    hz: float
    start: float
    end: float
    node: int = 3  # the drive a foreign command is addressed to


class SimWorld:
    def __init__(self, cfg: RobotConfig, *, adapter: CanAdapter | None = None,
                 nodes: Iterable[int] = NODES, latency: float = 150e-6) -> None:
        self.cfg = cfg
        self.adapter = adapter if adapter is not None else CanAdapter()
        e = emulator_config_of(cfg)
        played = tuple(nodes)
        self.plant = build_plant(e, played)
        self.drives = build_drives(e, played)
        self.emu = DriveEmulatorNode(self.plant, self.drives, self.adapter, e.heartbeat_period)
        self.t_ns = 1_000_000_000  # the daemon's monotonic clock starts somewhere
        self._dt_ns = round(self.plant.dt * 1e9)
        self._p0: int | None = None  # clock at plant time 0 (the first SYNC)
        self.steps = 0
        self._latency_ns = round(latency * 1e9)
        self._q: list[tuple[int, int, can.Message]] = []  # (due, seq, msg) to the daemon
        self._seq = itertools.count()
        self.log: list[tuple[float, str, can.Message]] = []
        self._sync_gate = SyncGate(cfg.loop.period_ns)
        self.silence: list[tuple[int, float, float]] = []
        self.freeze: list[tuple[int, float, float]] = []
        self._frozen: dict[int, int] = {}
        self.stalls: list[tuple[float, float]] = []  # (at [s], duration [s]) of the daemon
        self.foreign: list[Foreign] = []
        self._foreign_next: dict[int, float] = {}
        self._sync_id = self.adapter.sync.frame_id
        self._cmd_ids = {fc.frame_id: n for n, fc in self.adapter.command.items()}
        self.snapshots: list[tuple[float, float, dict[int, int]]] = []  # (t, slip, status)
        self.max_drive_torque = 0.0  # [Nm] largest |torque| a drive applied, seen at SYNCs
        self._bus: WorldBus | None = None

    @property
    def syncs_ignored(self) -> int:
        """SYNCs the drives did not answer (sooner than a quarter period after the last)."""
        return self._sync_gate.ignored

    # -- time ------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """World time [s] since the start."""
        return (self.t_ns - 1_000_000_000) * 1e-9

    def clock(self) -> int:
        return self.t_ns

    def wall(self) -> float:
        return self.t_ns * 1e-9

    def sleep(self, seconds: float) -> None:
        for i, (at, dur) in enumerate(self.stalls):
            if self.t >= at:  # the daemon is stopped here for dur; the world goes on
                del self.stalls[i]
                self.advance_to(self.t_ns + round(dur * 1e9))
                break
        self.advance_to(self.t_ns + max(round(seconds * 1e9), 1))

    def advance_to(self, t_ns: int) -> None:
        while True:
            nxt = self._next_foreign_ns()
            if nxt is None or nxt > t_ns:
                break
            self._set_time(max(nxt, self.t_ns))
            self._fire_foreign()
        self._set_time(max(t_ns, self.t_ns))

    def _set_time(self, t_ns: int) -> None:
        self.t_ns = t_ns
        if self._p0 is None:
            return
        k = (t_ns - self._p0) // self._dt_ns - self.steps
        if k > 0:
            self.emu.advance(k * self._dt_ns * 1e-9)
            self.steps += k
            for m in self.emu.heartbeats(self.steps * self._dt_ns * 1e-9):
                self._to_daemon(m, "drives")

    # -- foreign nodes -----------------------------------------------------------------
    def _next_foreign_ns(self) -> int | None:
        best = None
        for i, f in enumerate(self.foreign):
            t = self._foreign_next.get(i, f.start)
            if t >= f.end:
                continue
            tn = 1_000_000_000 + round(t * 1e9)
            best = tn if best is None else min(best, tn)
        return best

    def _fire_foreign(self) -> None:
        a = self.adapter
        for i, f in enumerate(self.foreign):
            t = self._foreign_next.get(i, f.start)
            if t >= f.end or 1_000_000_000 + round(t * 1e9) > self.t_ns:
                continue
            self._foreign_next[i] = t + 1.0 / f.hz
            if f.kind == "sync":
                m = can.Message(arbitration_id=self._sync_id, data=bytes([0x55]),
                                is_extended_id=False, check=False)
            elif f.kind == "command":
                m = a.command_message(f.node, 20.0, True, 0, 0)
            else:
                pid = a.choices("TUNE_REQUEST", "tune_param")
                req = {"tune_set": TuneRequest(1, 0, pid["k_i"], 1, 4.0),
                       "tune_get_bad_wheel": TuneRequest(0, 200, pid["k_i"], 2, 0.0),
                       "tune_tau_max": TuneRequest(1, 0, pid["tau_max"], 3, 100.0)}[f.kind]
                # raw bytes: a hostile sender is not bound by the DBC's ranges
                m = can.Message(arbitration_id=a.tune_req.frame_id,
                                data=struct.pack("<BBBBf", req.op, req.wheel, req.param,
                                                 req.seq, req.value),
                                is_extended_id=False, check=False)
            self._medium(m, "foreign")

    # -- the medium -----------------------------------------------------------------------
    def _to_daemon(self, m: can.Message, sender: str, delay_ns: int = 0) -> None:
        due = self.t_ns + delay_ns
        m.timestamp = due * 1e-9
        heapq.heappush(self._q, (due, next(self._seq), m))
        self.log.append((due * 1e-9 - 1.0, sender, m))

    def _medium(self, m: can.Message, sender: str) -> None:
        """A frame from ``sender`` (the daemon or a foreign node): the drives hear it, and the
        daemon hears what it did not send itself."""
        if sender == "daemon":
            self.log.append((self.t, sender, m))
        else:
            self._to_daemon(m, sender)
        fid = m.arbitration_id
        if screen_frame(m) is None and fid == self._sync_id and len(m.data) == 1:
            if not self._sync_gate.accept(self.t_ns):
                return
            if self._p0 is None:
                self._p0 = self.t_ns - self._dt_ns // 2
            self._snapshot()
            answers = self.emu.handle(m, self.steps * self._dt_ns * 1e-9)
            fb_ids = {self.adapter.feedback[n].frame_id: n for n in self.drives}
            for k, r in enumerate(answers):
                n = fb_ids[r.arbitration_id]
                if any(node == n and a <= self.t < b for node, a, b in self.silence):
                    continue
                if any(node == n and a <= self.t < b for node, a, b in self.freeze):
                    cnt, ts, st, ctr = self.adapter.feedback[n].unpack(r.data)
                    cnt = self._frozen.setdefault(n, cnt)
                    r = can.Message(arbitration_id=r.arbitration_id, is_extended_id=False,
                                    data=self.adapter.feedback[n].pack(cnt, ts, st, ctr),
                                    check=False)
                self._to_daemon(r, "drives", self._latency_ns + 20_000 * k)
        elif fid in self._cmd_ids:
            self.emu.handle(m, self.steps * self._dt_ns * 1e-9)

    def _snapshot(self) -> None:
        slip = sum(self.plant.truth(n).slip_distance for n in self.drives)
        self.max_drive_torque = max(self.max_drive_torque,
                                    *(abs(d.last_torque) for d in self.drives.values()))
        self.snapshots.append((self.t, slip, {n: d.status() for n, d in self.drives.items()}))

    def bus(self) -> WorldBus:
        if self._bus is None:
            self._bus = WorldBus(self)
        return self._bus

    def pop(self, timeout: float | None) -> can.Message | None:
        if self._q and self._q[0][0] <= self.t_ns:
            return heapq.heappop(self._q)[2]
        if timeout is None or timeout <= 0:
            return None
        target = self.t_ns + max(round(timeout * 1e9), 1)
        if self._q and self._q[0][0] <= target:
            self.advance_to(self._q[0][0])
            return heapq.heappop(self._q)[2]
        self.advance_to(target)
        return None


class WorldBus(can.BusABC):
    """The daemon's side of a :class:`SimWorld` (a python-can bus on simulated time)."""

    def __init__(self, world: SimWorld, **kwargs: Any) -> None:
        super().__init__(channel="simworld", **kwargs)
        self.world = world
        self.channel_info = "simulated world"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        m = can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                        is_extended_id=msg.is_extended_id, is_error_frame=msg.is_error_frame,
                        is_remote_frame=msg.is_remote_frame, dlc=msg.dlc, check=False)
        self.world._medium(m, "daemon")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.world.pop(timeout), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # BusABC.recv measures its timeout on the wall clock; here time is simulated
        return self.world.pop(timeout)
