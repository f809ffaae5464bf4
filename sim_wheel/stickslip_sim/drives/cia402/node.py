"""The CiA 402 drive emulator node: the services of :mod:`stickslip_sim.drives.cia402` composed."""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import can
import canopen
from stickslip_dbc import eds_path
from stickslip_fw.config import DrivesConfig
from stickslip_fw.wire import nmt
from stickslip_fw.wire.drive_status import STATUS_TORQUE_LIMITED
from stickslip_fw.wire.ds402 import State, TorqueScale
from stickslip_fw.wire.screen import screen_frame

from stickslip_sim.drives.cia402.emcy import Emcy
from stickslip_sim.drives.cia402.heartbeat import Heartbeats
from stickslip_sim.drives.cia402.nmt import BITRATE_KBIT, Nmt, bitrate_matches
from stickslip_sim.drives.cia402.pdo import Pdos
from stickslip_sim.drives.cia402.sdo import SdoServer
from stickslip_sim.drives.cia402.slave import OutboxBus, Slave, nmt_state, od_entry
from stickslip_sim.drives.cia402.state_machine import StateMachines
from stickslip_sim.drives.model import DriveBank, DriveModel
from stickslip_sim.plants.base import Plant

log = logging.getLogger(__name__)
_DRIVES = DrivesConfig()  # [drives] defaults: heartbeat and controller id at power-on

class Cia402DriveEmulatorNode:
    """Drive side of CiA 301 + CiA 402 (CST) for a set of DriveModels in front of one plant.

    Args:
        plant: the plant behind the drives (a wheel per node id).
        drives: node id -> DriveModel.
        scale: wheel torque [Nm] <-> per mille of the motor's rated torque.
        heartbeat_period: [s] the drives' producer heartbeat at power-on (stored 0x1017;
            0 = none until the master writes 0x1017).
        controller_id: node id of the controller, the stored 0x1016 sub 1 node (time 0: the
            consumer is off until the master writes 0x1016).
        eds: the EDS (default: the shipped ``epos4.eds``).
        bus_bitrate: [bit/s] the bus's bit rate, if it has one (None: a virtual bus); a
            drive whose active 0x2001 is another is reported (:meth:`drive_report`, a log
            warning): a real one would be off the bus.

    A drive renumbers as an EPOS4 does: a node id stored in 0x2000 (0x1010:1 "save") becomes
    its CAN node id at the next reset node or power cycle, and the COB-IDs still at their
    predefined-connection-set default follow it; likewise the stored 0x2001 becomes its
    active bit rate. The drive stays on its wheel: the inspection methods (:meth:`state`,
    :meth:`value`, :meth:`inject_fault`, :meth:`drive_report`, :meth:`feedback_ids`) take
    the drive's power-on node id (the key of ``drives``); :attr:`slaves` is keyed by the
    active id.

    The services: :attr:`nmt`, :attr:`sdo`, :attr:`pdo`, :attr:`heartbeat`, :attr:`emcy`,
    :attr:`states` (CiA 402); each drive is a canopen ``LocalNode`` in :attr:`slaves`.
    """

    def __init__(
        self,
        plant: Plant,
        drives: Mapping[int, DriveModel],
        *,
        scale: TorqueScale,
        heartbeat_period: float = _DRIVES.heartbeat_ms * 1e-3,
        controller_id: int = _DRIVES.controller_id,
        eds: str | Path | None = None,
        bus_bitrate: int | None = None,
    ) -> None:
        for n in drives:
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 127:
                raise ValueError(f"drives: node ids must be 1..127, got {n!r}")
        if not 1 <= controller_id <= 127 or controller_id in drives:
            raise ValueError(f"controller_id: must be 1..127 and not a drive, "
                             f"got {controller_id!r}")
        if not (isinstance(heartbeat_period, int | float) and math.isfinite(heartbeat_period)
                and 0 <= heartbeat_period <= 65.535):
            raise ValueError(f"heartbeat_period: must be in 0..65.535 s, got {heartbeat_period!r}")
        self.bank = DriveBank(plant, drives)
        self.plant = plant
        self.drives = self.bank.drives
        self.scale = scale
        self.heartbeat_period = float(heartbeat_period)
        self.controller_id = controller_id
        self.eds = Path(eds) if eds is not None else eds_path()
        self.bus_bitrate = bus_bitrate
        self.nmt = Nmt(self)
        self.sdo = SdoServer(self)
        self.pdo = Pdos(self)
        self.heartbeat = Heartbeats(self)
        self.emcy = Emcy(self)
        self.states = StateMachines(self)
        self._outbox: list[can.Message] = []
        self.network = canopen.Network(OutboxBus(self._outbox))  # type: ignore[arg-type]
        self.slaves: dict[int, Slave] = {}  # active node id -> drive
        self._by_wheel: dict[int, Slave] = {}  # power-on node id (wheel) -> drive
        for n in self.drives:
            self._attach(n, n)
        self._t = plant.t  # [s] latest time told
        #: [s] node time minus plant time. 0 when they are one clock (lockstep); the real-time
        #: emulator runs the node on the wall clock from start and the plant from the first
        #: SYNC, and sets this so that a SYNC at node time t samples at plant time t - offset.
        self.plant_offset = 0.0
        #: [s] how far the SYNC being handled is off its sample instant on the plant's step
        #: grid (set by the real-time emulator, whose SYNCs carry host jitter; 0 in lockstep):
        #: 0x6064 is then the wheel's angle extrapolated at its rate over that time, so the
        #: drives' sample intervals are the SYNCs' intervals, as on an EPOS4 (it samples at
        #: SYNC reception) and as the master, which gets no timestamp, assumes.
        self.sample_lead = 0.0
        self._rx_t = self._t  # [s] time of the frame being handled
        self._last_sync_counter: int | None = None
        self.syncs = 0
        self.commands = 0  # RPDOs taken
        self.dropped = 0  # malformed or unacceptable frames addressed to the drives
        self.frames_sent = 0
        self.missed_syncs = 0  # SYNCs missing from the counter sequence
        for slave in self.slaves.values():
            self.nmt.reset_application(slave)
            self.nmt.reset_communication(slave)
            slave.drive_state.state = State.NOT_READY_TO_SWITCH_ON  # off until power_on
        self.pdo.route()

    def _attach(self, nid: int, wheel: int) -> Slave:
        """A new drive ``nid`` on ``wheel``: its object dictionary (``$NODEID`` = ``nid``),
        canopen's SDO server on 0x600 + ``nid``, the emulator's read callbacks."""
        od = canopen.import_od(str(self.eds), nid)
        slave = Slave(nid, od, self.sdo.validate, self.sdo.written)
        slave.wheel = wheel
        self.network[nid] = slave  # associates the network: SDO server subscribed
        self.network.unsubscribe(0, slave.nmt.on_command)  # NMT is ours
        slave.add_read_callback(  # type: ignore[no-untyped-call]  # canopen: unannotated
            self.states.reader(slave))
        self.slaves[nid] = slave
        self._by_wheel[wheel] = slave
        return slave

    def renumber(self, slave: Slave, new: int) -> Slave:
        """Drive ``slave`` answers as node ``new`` from now (same wheel, state and stored
        parameters): a new object dictionary for ``new``, and every stored COB-ID still at
        the old id's default moved to the new id's default (as CiA 301's predefined
        connection set has it). Returns the drive as now; the caller resets it."""
        old = slave.nid
        self.network.subscribe(0, slave.nmt.on_command)  # what canopen's removal unsubscribes
        del self.network[old]  # canopen: unsubscribes its SDO server
        del self.slaves[old]
        fresh = self._attach(new, slave.wheel)
        fresh.drive_state = slave.drive_state
        fresh.bitrate = slave.bitrate
        od_old, od_new = slave.object_dictionary, fresh.object_dictionary
        saved = {}
        for (index, sub), raw in slave.saved.items():
            a, b = od_entry(od_old, index, sub), od_entry(od_new, index, sub)
            d_old, d_new, v = a.default, b.default, a.decode_raw(raw)
            if (isinstance(d_old, int) and isinstance(d_new, int) and isinstance(v, int)
                    and d_old != d_new and v & 0x7FF == d_old & 0x7FF):
                raw = b.encode_raw((v & ~0x7FF) | (d_new & 0x7FF))  # a COB-ID at the default
            saved[index, sub] = raw
        fresh.saved = saved
        log.info("drive %d: now node %d (stored 0x2000)", old, new)
        return fresh

    # ------------------------------------------------------------------ inspection

    def drive(self, node: int) -> Slave:
        """The drive of power-on node id (wheel) ``node``, whatever its id now."""
        return self._by_wheel[node]

    def state(self, node: int) -> State:
        """CiA 402 state of drive ``node`` (power-on node id)."""
        return self.drive(node).drive_state.state

    def nmt_state(self, node: int) -> int:
        """NMT state of drive ``node`` (0 off or initialising, 4, 5, 127)."""
        s = self.drive(node)
        return nmt_state(s) if s.drive_state.powered else nmt.INITIALISING

    def value(self, node: int, index: int, subindex: int = 0) -> Any:
        """The value of an object of drive ``node`` (as an SDO upload would read it)."""
        return self.drive(node).value(index, subindex)

    @property
    def t(self) -> float:
        """Latest time [s] the node was told."""
        return self._t

    @property
    def emcys_sent(self) -> int:
        """EMCY frames sent."""
        return self.emcy.sent

    # ------------------------------------------------------------------ the DriveNode seam

    def idle(self, t: float) -> tuple[list[can.Message], float]:
        """Before the first SYNC (the master boots the drives by SDO): :meth:`heartbeats`;
        call again a plant step later (the consumer's timeouts are checked then)."""
        return self.heartbeats(t), t + self.plant.dt

    def start_plant(self, offset: float) -> None:
        """Plant time 0 is node time ``offset`` [s]: sets :attr:`plant_offset`."""
        self.plant_offset = offset

    def time_at(self, plant_t: float) -> float:
        """Node time at plant time ``plant_t``: plus :attr:`plant_offset`."""
        return plant_t + self.plant_offset

    def is_sync(self, msg: can.Message) -> bool:
        """A SYNC (0 or 1 byte) on a COB-ID 0x1005 of a powered drive, passing the screen."""
        return (msg.arbitration_id in self.pdo.sync_ids and len(msg.data) <= 1
                and screen_frame(msg) is None)

    def feedback_ids(self, node: int) -> tuple[int, ...]:
        """Drive ``node``'s TPDOs 1..4 (predefined connection set of its active id)."""
        nid = self.drive(node).nid
        return tuple(base + nid for base in (0x180, 0x280, 0x380, 0x480))

    def plant_truth(self) -> list[can.Message]:
        """None: the CiA 402 DBC has no PLANT_TRUTH frame."""
        return []

    def counters(self) -> dict[str, int]:
        """SYNCs missing from the counter sequence, EMCYs sent."""
        return {"missed_syncs": self.missed_syncs, "emcys_sent": self.emcys_sent}

    def drive_report(self, node: int) -> dict[str, object]:
        """The drive's CiA 402 state (name), NMT state, active node id and bit rate [kbit/s,
        or "auto"], and whether that bit rate is the bus's (None: the bus has none)."""
        s = self.drive(node)
        return {"cia402_state": self.state(node).name, "nmt_state": self.nmt_state(node),
                "node_id": s.nid, "bitrate": BITRATE_KBIT[s.bitrate],
                "bitrate_matches_bus": bitrate_matches(s.bitrate, self.bus_bitrate)}

    # ------------------------------------------------------------------ inputs

    def power_on(self, t: float) -> list[can.Message]:
        """Switch every drive on at ``t`` [s] (again: a power cycle): boot-up frames.

        Objects at their defaults, NMT PRE-OPERATIONAL, CiA 402 SWITCH ON DISABLED.
        """
        self._tell(t)
        for slave in list(self.slaves.values()):
            slave.drive_state.powered = True
            self.nmt.reset_node(slave)
        self.pdo.route()
        return self._flush(t)

    def handle(self, msg: can.Message, t: float) -> list[can.Message]:
        """Take one received message at time ``t`` [s]; return the frames to send."""
        self._tell(t)
        self._rx_t = t
        self.heartbeat.check_consumers(self._t)
        try:
            self._dispatch(msg)
        except Exception:  # no frame may raise out of the node
            self.dropped += 1
            log.exception("cia402 emulator: frame 0x%03X raised", msg.arbitration_id)
        self.pdo.send_events()
        return self._flush(t)

    def heartbeats(self, t: float) -> list[can.Message]:
        """At time ``t`` [s]: due producer heartbeats, and the consumer-heartbeat check."""
        self._tell(t)
        self.heartbeat.check_consumers(self._t)
        self.heartbeat.produce(t)
        self.pdo.send_events()
        return self._flush(t)

    def inject_fault(self, node: int, code: int = 0x2310) -> list[can.Message]:
        """Fault in drive ``node`` (EMCY ``code``, default 0x2310 overcurrent): FAULT + EMCY."""
        if not 0x1000 <= code <= 0xFFFF:
            raise ValueError(f"code: an EMCY error code is 0x1000..0xFFFF, got {code!r}")
        slave = self.drive(node)
        if slave.drive_state.powered:
            self.states.fault(slave, code)
            self.pdo.send_events()
        return self._flush(self._t)

    def step(self, n: int = 1) -> None:
        """``n`` plant steps under the drives."""
        self.bank.step(n)
        self._tell(self.plant.t + self.plant_offset)

    def advance(self, duration: float) -> None:
        """Step the plant for ``duration`` [s] (whole plant steps) under the drives."""
        self.bank.advance(duration)
        self._tell(self.plant.t + self.plant_offset)

    def advance_to(self, t: float) -> None:
        """Step the plant to the step boundary nearest ``t`` [s]."""
        self.bank.advance_to(t)
        self._tell(self.plant.t + self.plant_offset)

    # ------------------------------------------------------------------ plumbing

    def send(self, can_id: int, data: bytes) -> None:
        """Queue a frame of the drives (sent with the answer to the current input)."""
        self._outbox.append(can.Message(arbitration_id=can_id, data=data, is_extended_id=False,
                                        check=False))

    def _tell(self, t: float) -> None:
        if not math.isfinite(t):
            raise ValueError(f"t: must be finite, got {t!r}")
        if t > self._t:
            self._t = float(t)

    def _flush(self, t: float) -> list[can.Message]:
        out = list(self._outbox)
        self._outbox.clear()
        for m in out:
            m.timestamp = t
        self.frames_sent += len(out)
        return out

    def _dispatch(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        data = bytes(msg.data)
        plain = not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame)
        if fid == 0:
            if not plain or len(data) != 2:
                self.dropped += 1
                return
            self.nmt.command(data[0], data[1])
        elif fid in self.pdo.sync_ids:
            if not plain or len(data) > 1:
                self.dropped += 1
                return
            self._on_sync(fid, data[0] if data else None)
        elif fid in self.pdo.rpdo_ids:
            self.pdo.received(fid, data, plain)
        elif 0x600 < fid <= 0x67F and (fid - 0x600) in self.slaves:
            self.sdo.request(self.slaves[fid - 0x600], fid, data, plain)
        elif 0x700 < fid <= 0x77F and plain and len(data) == 1:
            self.heartbeat.received(fid - 0x700)

    def _on_sync(self, fid: int, counter: int | None) -> None:
        """A SYNC: pending RPDOs written, setpoints, every drive samples, synchronous TPDOs."""
        self.syncs += 1
        if counter is not None:
            first = next(iter(self.slaves.values()))
            overflow = first.value(0x1019) or 240
            last = self._last_sync_counter
            if last is not None and 1 <= counter <= overflow and 1 <= last <= overflow:
                expected = last % overflow + 1
                self.missed_syncs += (counter - expected) % overflow
            self._last_sync_counter = counter
        self.bank.advance_to(self._rx_t - self.plant_offset)
        now = self.plant.t
        active = [s for s in self.slaves.values() if s.drive_state.powered
                  and nmt_state(s) in (nmt.PRE_OPERATIONAL, nmt.OPERATIONAL)
                  and s.value(0x1005) & 0x7FF == fid]
        for slave in active:
            self.states.end_quick_stop(slave)
            if nmt_state(slave) == nmt.OPERATIONAL:
                self.pdo.write_pending(slave)
        for slave in self.slaves.values():
            # every drive gets its setpoint (feeds its watchdog), applied by the sync below
            torque, enable, mode, limited = self.states.setpoint(slave)
            slave.drive_state.cmd_limited = limited
            self.drives[slave.wheel].set_command(torque, enable, int(mode), now)
        for n, fb in self.bank.sync().items():
            self._by_wheel[n].drive_state.model_limited = bool(fb.status & STATUS_TORQUE_LIMITED)
        for slave in active:
            if nmt_state(slave) == nmt.OPERATIONAL:
                self.pdo.send_synchronous(slave)
