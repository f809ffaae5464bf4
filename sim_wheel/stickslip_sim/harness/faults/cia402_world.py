"""The simulated world of the fault matrix with CiA 402 drives (``[drives] profile = "cia402"``).

As :class:`~stickslip_sim.harness.faults.world.SimWorld` (simulated clock, the real
:class:`~stickslip_fw.runtime.daemon.Daemon` unchanged on ``world.bus()``), but the drives are
the CiA 402 emulator, taken from the protocol plug-in
(:func:`stickslip_sim.drives.protocol.drive_protocol`), and every frame on the medium reaches
them (NMT, SDO, SYNC, PDO, heartbeat). Their time is the world's; the plant is stepped at every
SYNC and on a 1 ms grid between (heartbeats, consumer timeouts).

The boot (canopen's blocking SDO client, no notifier thread) gets the drives' answers inside
``send()``: the bus says ``delivers_synchronously`` and delivers to the attached network what
is on the wire until the answer to the frame just sent; a frame that comes later (a foreign
node's answer) waits for the next send or sleep, as on a real bus. The first ``recv`` (the
daemon's loop) ends that mode.

Third nodes: :class:`RawFrame` (any frame, once or at a rate, between two times);
:attr:`Cia402World.torque` is drive ``n``'s torque in force at every SYNC (what the rows judge).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, cast

import can
from stickslip_fw.config import NODES, RobotConfig
from stickslip_fw.profiles.registry import make_profile
from stickslip_fw.wire.ds402 import State

from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode
from stickslip_sim.drives.model import DriveMode
from stickslip_sim.drives.protocol import drive_protocol
from stickslip_sim.harness.faults.world import Foreign, SimWorld, WorldBus

__all__ = ["Cia402World", "RawFrame", "SyncReply", "once"]

_GRID_NS = 1_000_000  # [ns] the drives' time step between frames (heartbeats, timeouts)


@dataclass(frozen=True)
class RawFrame(Foreign):
    """A third node sending ``data`` on ``can_id`` at ``hz`` from ``start`` to ``end`` [s]."""

    can_id: int = 0
    data: bytes = b""


@dataclass(frozen=True)
class SyncReply(Foreign):
    """A third node answering every SYNC of the daemon from ``start`` to ``end`` [s] with
    ``data`` on ``can_id`` (a rogue RPDO of sync type 1: applied at the next SYNC, after
    the master's own RPDO1 of that period)."""

    can_id: int = 0
    data: bytes = b""


def once(at: float, can_id: int, data: bytes) -> RawFrame:
    """One frame at ``at`` [s]."""
    return RawFrame("raw", 1.0, at, at + 1e-6, can_id=can_id, data=data)


class Cia402World(SimWorld):
    """Clock, bus and CiA 402 drives in one process (see the module docstring)."""

    def __init__(self, cfg: RobotConfig, *, nodes: Iterable[int] = NODES,
                 latency: float = 150e-6) -> None:
        adapter, _ = make_profile(cfg)
        super().__init__(cfg, nodes=nodes, latency=latency)  # (its native node is unused)
        self.adapter = adapter
        # (this world is the CiA 402 plug-in's drive end by construction)
        self.cia = cast(Cia402DriveEmulatorNode, drive_protocol("cia402").drive_node(
            self.plant, self.drives, drives_cfg=cfg.drives, adapter=adapter))
        emu = self.cia
        self.network: Any = None  # the boot's canopen network while it runs
        self._grid_ns = self.t_ns
        self.torque: dict[int, list[tuple[float, float]]] = {n: [] for n in self.drives}
        emu.power_on(0.0)  # (boot-up frames before anyone listens: not on the medium)

    # -- time -------------------------------------------------------------------------
    def _set_time(self, t_ns: int) -> None:
        self.t_ns = t_ns
        while self._grid_ns + _GRID_NS <= t_ns:
            self._grid_ns += _GRID_NS
            t = (self._grid_ns - 1_000_000_000) * 1e-9
            self.cia.advance_to(t)
            for m in self.cia.heartbeats(t):
                self._to_daemon(m, "drives", self._grid_ns - self.t_ns)

    def sleep(self, seconds: float) -> None:
        super().sleep(seconds)
        self._deliver(self.t_ns)

    def run_idle(self, seconds: float) -> None:
        """The world goes on for ``seconds`` without the daemon (after it stopped)."""
        self.advance_to(self.t_ns + round(seconds * 1e9))

    # -- third nodes --------------------------------------------------------------------
    def _fire_foreign(self) -> None:
        for i, f in enumerate(self.foreign):
            t = self._foreign_next.get(i, f.start)
            if t >= f.end or 1_000_000_000 + round(t * 1e9) > self.t_ns:
                continue
            self._foreign_next[i] = t + 1.0 / f.hz
            if isinstance(f, RawFrame):
                self._medium(can.Message(arbitration_id=f.can_id, data=f.data,
                                         is_extended_id=False, check=False), "foreign")

    # -- the medium -----------------------------------------------------------------------
    def _medium(self, m: can.Message, sender: str) -> None:
        if sender == "daemon":
            self.log.append((self.t, sender, m))
        else:
            self._to_daemon(m, sender)
        t = self.t
        sync = self.cia.is_sync(m)
        if sync:
            if not self._sync_gate.accept(self.t_ns):
                return
            self._p0 = self.t_ns if self._p0 is None else self._p0
        answers = self.cia.handle(m, t)
        if sync:
            self._snapshot_cia()
        for k, r in enumerate(answers):
            n = r.arbitration_id & 0x7F
            if any(node == n and a <= t < b for node, a, b in self.silence):
                continue
            self._to_daemon(r, "drives", self._latency_ns + 20_000 * k)
        if sync and sender == "daemon":
            for f in self.foreign:
                if isinstance(f, SyncReply) and f.start <= t < f.end:
                    self._medium(can.Message(arbitration_id=f.can_id, data=f.data,
                                             is_extended_id=False, check=False), "foreign")

    def _snapshot_cia(self) -> None:
        for n, d in self.drives.items():
            a = d.applied
            tq = a.torque if a.enable and a.mode is DriveMode.TORQUE else 0.0
            self.torque[n].append((self.t, tq))
            self.max_drive_torque = max(self.max_drive_torque, abs(d.last_torque))

    def state(self, node: int) -> State:
        """CiA 402 state of drive ``node``."""
        return self.cia.state(node)

    # -- the boot's synchronous delivery --------------------------------------------------
    def _deliver(self, until_ns: int) -> None:
        """Give the attached network (the boot) every frame due by ``until_ns``."""
        net = self.network
        if net is None:
            return
        while self._q and self._q[0][0] <= until_ns:
            m = self.pop(max(self._q[0][0] - self.t_ns, 0) * 1e-9 + 1e-9)
            if m is not None:
                net.notify(m.arbitration_id, bytearray(m.data), m.timestamp)

    def bus(self) -> Cia402WorldBus:
        if self._bus is None:
            self._bus = Cia402WorldBus(self)
        assert isinstance(self._bus, Cia402WorldBus)
        return self._bus


class Cia402WorldBus(WorldBus):
    """The daemon's side of a :class:`Cia402World`; synchronous for the boot."""

    #: read by the cia402 boot: no notifier thread, replies arrive inside send()
    delivers_synchronously = True

    def __init__(self, world: Cia402World, **kwargs: Any) -> None:
        super().__init__(world, **kwargs)
        self.cia_world = world

    def attach_network(self, network: Any) -> None:
        """The boot's canopen network (until the first ``recv``)."""
        self.cia_world.network = network

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        super().send(msg, timeout)
        w = self.cia_world
        if w.network is not None and w._q:
            w._deliver(max(due for due, _, _ in w._q))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self.cia_world.network = None  # the loop runs: the boot is over
        return super().recv(timeout)
