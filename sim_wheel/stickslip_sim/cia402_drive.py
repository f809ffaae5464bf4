"""The drive emulator node speaking CANopen: six Maxon EPOS4 (CiA 301 + CiA 402, CST) slaves.

Same shape as :class:`~stickslip_sim.emulator.DriveEmulatorNode`: a pure node, messages in
(:meth:`Cia402DriveEmulatorNode.handle`), messages out, time passed in, deterministic, no
threads, no bus. One :class:`~stickslip_sim.drive.DriveModel` per node id in front of one
plant (a :class:`~stickslip_sim.drive.DriveBank`), and per node a canopen ``LocalNode`` with
the object dictionary of ``dbc/stickslip_dbc/epos4.eds``. canopen runs without threads: its
``Network`` gets a list-backed bus whose ``send()`` appends to the outbox that ``handle()``
returns, and received SDO requests are fed to it with ``network.notify``; NMT, heartbeat, SYNC,
PDO and EMCY are done here (canopen's slave side would start periodic tasks on a real bus).

What a drive does (``n`` is its node id):

* **NMT** (COB-ID 0): reset node (0x81: application and communication objects back to their
  defaults, CiA 402 state SWITCH ON DISABLED, faults cleared) and reset communication (0x82:
  objects 0x1000-0x1FFF only) send the boot-up frame (0x700+n, data 0x00) and enter
  PRE-OPERATIONAL; start (0x01) enters OPERATIONAL and (re)reads the PDO configuration from
  the object dictionary; stop (0x02) STOPPED (no SDO, no PDO, no EMCY); 0x80 PRE-OPERATIONAL.
  PDOs are sent and received only in OPERATIONAL. Stop and reset communication while the
  drive is enabled trigger the abort connection option (0x6007), as CiA 402 says.
  Before :meth:`~Cia402DriveEmulatorNode.power_on` a drive is off and silent.
* **SDO server** (0x600+n / 0x580+n): canopen's (expedited and segmented). Values are
  checked: read-only objects, sizes, ranges (0x6007 0..3, 0x605A 0..8, 0x1019 0 or 2..240,
  PDO transmission types 0..240, 254, 255), and PDO mapping as CiA 301 has it: a mapping
  is changed only while its PDO is disabled (COB-ID bit 31) and with sub 0 = 0 (else abort
  0x08000022), entries must be PDO-mappable objects of the right direction and size
  (0x06040041), at most 64 bits (0x06040042); a valid PDO's COB-ID cannot change (0x06090030).
* **Heartbeat producer** (0x700+n, NMT state byte) every 0x1017 ms, from boot-up; the
  stored (power-on) value is ``heartbeat_period``. **Consumer** (0x1016 sub 1 = node id << 16
  | time ms): monitoring starts at the first heartbeat of that node received after 0x1016 was
  set; no heartbeat for longer than the time -> EMCY 0x8130, error register bit 4, and the
  abort connection option 0x6007 (0 none, 1 fault, 2 disable voltage, 3 quick stop). A
  heartbeat coming back re-arms the monitoring (and, outside FAULT, clears the error).
* **SYNC** (0x1005, default 0x80), 0 or 1 byte (CiA 301 counter, wraps at 0x1019, 240 if
  0x1019 is 0): counter gaps count ``missed_syncs``. At a SYNC, in order: the synchronous
  RPDOs received since the previous SYNC are written to the object dictionary (a controlword
  runs the state machine); each drive's setpoint is set from its state (below); every drive
  samples the plant and applies its setpoint (:meth:`DriveBank.sync`), so a target torque
  received after SYNC k-1 acts from SYNC k on, the one-tick delay of the native drives; then
  the TPDOs with transmission type 1..240 go out every n-th SYNC (counted per TPDO from NMT
  start or from its last reconfiguration), type 0 when their data changed. TPDOs of type
  254/255 go out when their data changed, checked after every received frame (inhibit time
  and event timer are not modelled); RPDOs of type 254/255 are written at once.
* **CiA 402** (:func:`stickslip_fw.shell.ds402.transition`): every controlword written (by
  SDO, or by an RPDO at its SYNC) is one command; fault reset acts on the rising edge of bit
  7. The setpoint: OPERATION ENABLED in mode 10 (CST): target torque 0x6071 [per mille of
  rated] clamped to +-0x6072 (statusword bit 11 internal limit while clamped, or when the
  drive's own torque limit clipped since the previous SYNC) and converted to wheel torque by
  the :class:`~stickslip_fw.shell.ds402.TorqueScale`; OPERATION ENABLED in another mode and
  QUICK STOP ACTIVE: power stage on, brake then hold (DriveMode.HOLD); every other state
  (also FAULT): power stage off, holding brake (disabled = HOLD, as the native drives).
  A change to a braking setpoint between SYNCs (quick stop or disable by SDO, a fault, a lost
  heartbeat) acts at once (:meth:`DriveModel.apply_now`); torque starts only at a SYNC.
  With 0x605A = 0..4 a quick stop ends in SWITCH ON DISABLED at the next SYNC; with 5..8 the
  drive stays in QUICK STOP ACTIVE, and an enable operation written then (transition 16)
  re-enables it: a master that sees QUICK STOP ACTIVE must stop writing enable operation.
* **Units**: 0x6064 position actual value = the DriveModel's encoder count (increments,
  int32 wrap; sampled at SYNC reception, see ``sample_lead``); 0x6077 torque actual value =
  the torque applied in the latest plant step, in per mille; 0x6076 is in uNm as on an
  EPOS4 (its default 177000 = 0.177 Nm); the scale used is the ``scale`` argument (the
  emulator does not re-derive it from 0x6076).
* **EMCY** (0x1014, default 0x080+n; error code u16, error register u8, 5 zero bytes):
  :meth:`~Cia402DriveEmulatorNode.inject_fault` -> FAULT (0x603F = code, 0x1001 = generic +
  the code's class bit) until a fault reset, which clears them and sends the EMCY "error
  reset" (code 0).
* **The DriveModel's watchdog** is fed with the drive's setpoint at every SYNC: it does not
  fire while SYNCs come (losing the RPDOs alone keeps the last target torque, as on an EPOS4:
  controller loss is the heartbeat consumer's job) and engages its timeout action (HOLD)
  ``command_timeout`` after SYNCs stop, as a backstop for a master that stopped sending SYNC
  (a real drive in CST would report a sync error; not modelled).
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import canopen
from canopen import objectdictionary
from canopen.sdo import SdoAbortedError
from stickslip_dbc import eds_path
from stickslip_fw.shell import ds402, nmt
from stickslip_fw.shell.ds402 import State, TorqueScale
from stickslip_fw.shell.screen import screen_frame

from .drive import STATUS_TORQUE_LIMITED, DriveBank, DriveMode, DriveModel
from .plant import Plant

__all__ = [
    "EMCY_COMMUNICATION",
    "EMCY_HEARTBEAT",
    "Cia402DriveEmulatorNode",
]

log = logging.getLogger(__name__)


EMCY_HEARTBEAT = 0x8130  # CiA 301: life guard error or heartbeat error
EMCY_COMMUNICATION = 0x8100  # CiA 301: communication, generic (NMT stop / reset while enabled)
ERR_GENERIC = 0x01
ERR_CURRENT = 0x02
ERR_VOLTAGE = 0x04
ERR_TEMPERATURE = 0x08
ERR_COMMUNICATION = 0x10

PDO_INVALID = 1 << 31
_EPS_T = 1e-9

# SDO abort codes (CiA 301)
ABORT_RANGE = 0x06090030
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_STATE = 0x08000022
ABORT_NOT_IN_OD = 0x06020000
ABORT_COMMAND = 0x05040001  # client/server command specifier not valid or unknown

_NUMBER_TYPES = objectdictionary.NUMBER_TYPES


def _error_class_bit(code: int) -> int:
    """The error register bit (0x1001) of an EMCY error code's class, besides generic."""
    top = code >> 12
    return {0x2: ERR_CURRENT, 0x3: ERR_VOLTAGE, 0x4: ERR_TEMPERATURE,
            0x8: ERR_COMMUNICATION}.get(top, 0)


class _ListBus:
    """What canopen's ``Network`` needs of a bus: ``send()`` appends to the outbox."""

    channel_info = "cia402 emulator outbox"

    def __init__(self, outbox: list[can.Message]) -> None:
        self.outbox = outbox

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.outbox.append(msg)

    def send_periodic(self, *args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("no periodic tasks in the cia402 emulator (heartbeats are its own)")

    def shutdown(self) -> None:
        pass


@dataclass
class _Pdo:
    """One PDO as configured in the object dictionary."""

    number: int  # 1-based
    cob_id: int  # 11-bit
    valid: bool
    trans_type: int
    entries: list[tuple[int, int, int]]  # (index, subindex, bytes)
    last_data: bytes | None = None  # TPDO: last sent (for event-driven types)
    syncs: int = 0  # TPDO: SYNCs since it was configured or NMT start (every n-th)

    def same_config(self, other: _Pdo) -> bool:
        return (self.cob_id, self.valid, self.trans_type, self.entries) == (
            other.cob_id, other.valid, other.trans_type, other.entries)

    @property
    def length(self) -> int:
        return sum(e[2] for e in self.entries)


@dataclass
class _DriveState:
    """The emulated drive's state beside its object dictionary."""

    powered: bool = False
    state: State = State.NOT_READY_TO_SWITCH_ON
    last_cw: int = 0
    error_register: int = 0
    error_code: int = 0
    cmd_limited: bool = False  # the setpoint in force is clamped to 0x6072
    model_limited: bool = False  # the DriveModel clipped since the previous SYNC
    rpdos: list[_Pdo] = field(default_factory=list)
    tpdos: list[_Pdo] = field(default_factory=list)
    rx_pending: dict[int, bytes] = field(default_factory=dict)  # RPDO number -> data
    hb_period: float = 0.0  # [s] producer, 0 = off
    next_hb: float = math.inf  # [s]
    cons_node: int = 0
    cons_time: float = 0.0  # [s], 0 = off
    cons_last: float | None = None  # [s] latest heartbeat received (None: not started)
    cons_lost: bool = False


class _Slave(canopen.LocalNode):
    """A canopen ``LocalNode`` whose writes are checked and acted on by the emulator."""

    def __init__(self, node_id: int, od: objectdictionary.ObjectDictionary,
                 validate: Callable[[_Slave, int, int, Any, bytes], None],
                 written: Callable[[_Slave, int, int], None]) -> None:
        super().__init__(node_id, od)
        self.nid = node_id
        self._validate = validate
        self._written = written
        self.drive_state = _DriveState()
        # canopen's NMT slave starts a periodic heartbeat task on writes of 0x1017: not here
        self._write_callbacks.remove(self.nmt.on_write)

    def set_data(self, index: int, subindex: int, data: bytes,
                 check_writable: bool = False) -> None:
        obj = self._find_object(index, subindex)
        if check_writable and not obj.writable:
            raise SdoAbortedError(0x06010002)
        if obj.data_type in _NUMBER_TYPES and 8 * len(data) != len(obj):
            raise SdoAbortedError(0x06070010)
        self._validate(self, index, subindex, obj, bytes(data))
        super().set_data(index, subindex, data, check_writable)
        self._written(self, index, subindex)

    def value(self, index: int, subindex: int = 0) -> Any:
        """The decoded value of an object (live values through the read callbacks)."""
        obj = self._find_object(index, subindex)
        return obj.decode_raw(self.get_data(index, subindex))

    def store(self, index: int, subindex: int, value: Any) -> None:
        """Set an object's value without the SDO checks or the write hooks."""
        obj = self._find_object(index, subindex)
        self.data_store.setdefault(index, {})[subindex] = obj.encode_raw(value)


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
    """

    def __init__(
        self,
        plant: Plant,
        drives: Mapping[int, DriveModel],
        *,
        scale: TorqueScale,
        heartbeat_period: float = 0.1,
        controller_id: int = 127,
        eds: str | Path | None = None,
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
        self._outbox: list[can.Message] = []
        self.network = canopen.Network(_ListBus(self._outbox))  # type: ignore[arg-type]
        self.slaves: dict[int, _Slave] = {}
        for n in self.drives:
            od = canopen.import_od(str(self.eds), n)
            slave = _Slave(n, od, self._validate, self._written)
            self.network[n] = slave  # associates the network: SDO server subscribed
            self.network.unsubscribe(0, slave.nmt.on_command)  # NMT is ours
            slave.add_read_callback(self._reader(slave))
            self.slaves[n] = slave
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
        self._sync_ids: set[int] = set()
        self._rpdo_ids: dict[int, list[tuple[_Slave, _Pdo]]] = {}
        self._last_sync_counter: int | None = None
        self.syncs = 0
        self.commands = 0  # RPDOs taken
        self.dropped = 0  # malformed or unacceptable frames addressed to the drives
        self.frames_sent = 0
        self.missed_syncs = 0  # SYNCs missing from the counter sequence
        self.emcys_sent = 0
        for slave in self.slaves.values():
            self._reset_application(slave)
            self._reset_communication(slave)
            slave.drive_state.state = State.NOT_READY_TO_SWITCH_ON  # off until power_on
        self._route()

    # ------------------------------------------------------------------ inspection

    def state(self, node: int) -> State:
        """CiA 402 state of drive ``node``."""
        return self.slaves[node].drive_state.state

    def nmt_state(self, node: int) -> int:
        """NMT state of drive ``node`` (0 off or initialising, 4, 5, 127)."""
        s = self.slaves[node]
        return s.nmt._state if s.drive_state.powered else nmt.INITIALISING

    def value(self, node: int, index: int, subindex: int = 0) -> Any:
        """The value of an object of drive ``node`` (as an SDO upload would read it)."""
        return self.slaves[node].value(index, subindex)

    @property
    def t(self) -> float:
        """Latest time [s] the node was told."""
        return self._t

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
        return (msg.arbitration_id in self._sync_ids and len(msg.data) <= 1
                and screen_frame(msg) is None)

    def feedback_ids(self, node: int) -> tuple[int, ...]:
        """Drive ``node``'s TPDOs 1..4 (predefined connection set)."""
        return tuple(base + node for base in (0x180, 0x280, 0x380, 0x480))

    def plant_truth(self) -> list[can.Message]:
        """None: the CiA 402 DBC has no PLANT_TRUTH frame."""
        return []

    def counters(self) -> dict[str, int]:
        """SYNCs missing from the counter sequence, EMCYs sent."""
        return {"missed_syncs": self.missed_syncs, "emcys_sent": self.emcys_sent}

    def drive_report(self, node: int) -> dict[str, object]:
        """The drive's CiA 402 state (name) and NMT state."""
        return {"cia402_state": self.state(node).name, "nmt_state": self.nmt_state(node)}

    # ------------------------------------------------------------------ inputs

    def power_on(self, t: float) -> list[can.Message]:
        """Switch every drive on at ``t`` [s] (again: a power cycle): boot-up frames.

        Objects at their defaults, NMT PRE-OPERATIONAL, CiA 402 SWITCH ON DISABLED.
        """
        self._tell(t)
        for slave in self.slaves.values():
            slave.drive_state.powered = True
            self._reset_application(slave)
            self._boot(slave, comm=True)
        self._route()
        return self._flush(t)

    def handle(self, msg: can.Message, t: float) -> list[can.Message]:
        """Take one received message at time ``t`` [s]; return the frames to send."""
        self._tell(t)
        self._rx_t = t
        self._check_consumers(self._t)
        try:
            self._dispatch(msg)
        except Exception:  # no frame may raise out of the node
            self.dropped += 1
            log.exception("cia402 emulator: frame 0x%03X raised", msg.arbitration_id)
        self._event_tpdos()
        return self._flush(t)

    def heartbeats(self, t: float) -> list[can.Message]:
        """At time ``t`` [s]: due producer heartbeats, and the consumer-heartbeat check."""
        self._tell(t)
        self._check_consumers(self._t)
        for n, slave in self.slaves.items():
            ds = slave.drive_state
            if not ds.powered or ds.hb_period <= 0 or t + _EPS_T < ds.next_hb:
                continue
            self._send(0x700 + n, bytes([slave.nmt._state]))
            ds.next_hb += ds.hb_period
            if ds.next_hb <= t + _EPS_T:  # fell behind: skip ahead, no burst
                ds.next_hb = t + ds.hb_period
        self._event_tpdos()
        return self._flush(t)

    def inject_fault(self, node: int, code: int = 0x2310) -> list[can.Message]:
        """Fault in drive ``node`` (EMCY ``code``, default 0x2310 overcurrent): FAULT + EMCY."""
        if not 0x1000 <= code <= 0xFFFF:
            raise ValueError(f"code: an EMCY error code is 0x1000..0xFFFF, got {code!r}")
        slave = self.slaves[node]
        if slave.drive_state.powered:
            self._fault(slave, code)
            self._event_tpdos()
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

    def _tell(self, t: float) -> None:
        if not math.isfinite(t):
            raise ValueError(f"t: must be finite, got {t!r}")
        if t > self._t:
            self._t = float(t)

    def _send(self, can_id: int, data: bytes) -> None:
        self._outbox.append(can.Message(arbitration_id=can_id, data=data, is_extended_id=False,
                                        check=False))

    def _flush(self, t: float) -> list[can.Message]:
        out = list(self._outbox)
        self._outbox.clear()
        for m in out:
            m.timestamp = t
        self.frames_sent += len(out)
        return out

    def _route(self) -> None:
        """Rebuild the SYNC and RPDO lookup tables from the object dictionaries."""
        self._sync_ids = set()
        self._rpdo_ids = {}
        for slave in self.slaves.values():
            if not slave.drive_state.powered:
                continue
            sid = slave.value(0x1005) & 0x7FF
            self._sync_ids.add(sid)
            for p in slave.drive_state.rpdos:
                if p.valid:
                    self._rpdo_ids.setdefault(p.cob_id, []).append((slave, p))

    def _dispatch(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        data = bytes(msg.data)
        plain = not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame)
        if fid == 0:
            if not plain or len(data) != 2:
                self.dropped += 1
                return
            self._on_nmt(data[0], data[1])
        elif fid in self._sync_ids:
            if not plain or len(data) > 1:
                self.dropped += 1
                return
            self._on_sync(fid, data[0] if data else None)
        elif fid in self._rpdo_ids:
            self._on_rpdo(fid, data, plain)
        elif 0x600 < fid <= 0x67F and (fid - 0x600) in self.slaves:
            slave = self.slaves[fid - 0x600]
            if (not plain or len(data) != 8 or not slave.drive_state.powered
                    or slave.nmt._state not in (nmt.PRE_OPERATIONAL, nmt.OPERATIONAL)):
                self.dropped += 1
                return
            try:
                self.network.notify(fid, bytearray(data), self._t)
            except Exception:  # canopen's server fails on a segment with no transfer
                self.dropped += 1
                self._send(0x580 + slave.nid, struct.pack("<BHBL", 0x80, 0, 0, ABORT_COMMAND))
        elif 0x700 < fid <= 0x77F and plain and len(data) == 1:
            self._on_heartbeat(fid - 0x700)

    # ------------------------------------------------------------------ NMT

    def _on_nmt(self, cmd: int, node: int) -> None:
        targets = list(self.slaves.values()) if node == 0 else (
            [self.slaves[node]] if node in self.slaves else [])
        for slave in targets:
            ds = slave.drive_state
            if not ds.powered:
                continue
            st = slave.nmt._state
            if cmd == nmt.START:
                if st != nmt.OPERATIONAL:
                    self._load_pdos(slave)
                    ds.rx_pending.clear()
                    for p in ds.tpdos:
                        p.last_data = None
                        p.syncs = 0
                    slave.nmt._state = nmt.OPERATIONAL
            elif cmd == nmt.STOP:
                if st != nmt.STOPPED:
                    self._abort_connection(slave)
                slave.nmt._state = nmt.STOPPED
            elif cmd == nmt.ENTER_PRE_OPERATIONAL:
                slave.nmt._state = nmt.PRE_OPERATIONAL
            elif cmd == nmt.RESET_NODE:
                self._reset_application(slave)
                self._boot(slave, comm=True)
            elif cmd == nmt.RESET_COMMUNICATION:
                self._abort_connection(slave)
                self._boot(slave, comm=True)
            else:
                self.dropped += 1
        self._route()

    def _boot(self, slave: _Slave, *, comm: bool) -> None:
        """Initialisation -> boot-up frame -> PRE-OPERATIONAL; heartbeat from now."""
        slave.nmt._state = nmt.INITIALISING
        if comm:
            self._reset_communication(slave)
        self._send(0x700 + slave.nid, b"\x00")
        slave.nmt._state = nmt.PRE_OPERATIONAL
        self._restart_producer(slave)

    def _stored(self, slave: _Slave) -> dict[tuple[int, int], int]:
        """Parameters the emulated drive has stored (its power-on values beside the EDS)."""
        return {
            (0x1017, 0): round(self.heartbeat_period * 1000),
            (0x1016, 1): self.controller_id << 16,
            (0x1018, 4): slave.nid,  # serial number: the node id, so a scan tells them apart
        }

    def _reset_communication(self, slave: _Slave) -> None:
        for index in [i for i in slave.data_store if 0x1000 <= i <= 0x1FFF]:
            del slave.data_store[index]
        for (index, sub), v in self._stored(slave).items():
            if 0x1000 <= index <= 0x1FFF:
                slave.store(index, sub, v)
        ds = slave.drive_state
        self._load_pdos(slave)
        ds.rx_pending.clear()
        self._configure_consumer(slave)

    def _reset_application(self, slave: _Slave) -> None:
        for index in [i for i in slave.data_store if i >= 0x2000]:
            del slave.data_store[index]
        ds = slave.drive_state
        ds.state = State.SWITCH_ON_DISABLED  # NOT READY TO SWITCH ON -> 1, automatic
        ds.last_cw = 0
        ds.error_register = 0
        ds.error_code = 0
        ds.cmd_limited = False
        self._react(slave)

    # ------------------------------------------------------------------ heartbeat

    def _restart_producer(self, slave: _Slave) -> None:
        ds = slave.drive_state
        ds.hb_period = slave.value(0x1017) / 1000.0
        ds.next_hb = self._t + ds.hb_period if ds.hb_period > 0 else math.inf

    def _configure_consumer(self, slave: _Slave) -> None:
        ds = slave.drive_state
        v = slave.value(0x1016, 1)
        ds.cons_node = (v >> 16) & 0x7F
        ds.cons_time = (v & 0xFFFF) / 1000.0
        ds.cons_last = None  # monitoring starts at the next heartbeat received
        ds.cons_lost = False

    def _on_heartbeat(self, node: int) -> None:
        for slave in self.slaves.values():
            ds = slave.drive_state
            if not ds.powered or ds.cons_time <= 0 or ds.cons_node != node:
                continue
            ds.cons_last = self._t
            if ds.cons_lost:
                ds.cons_lost = False
                if ds.state is not State.FAULT and ds.error_code == EMCY_HEARTBEAT:
                    self._clear_error(slave)

    def _check_consumers(self, t: float) -> None:
        for slave in self.slaves.values():
            ds = slave.drive_state
            if (not ds.powered or ds.cons_time <= 0 or ds.cons_last is None or ds.cons_lost
                    or t - ds.cons_last <= ds.cons_time + _EPS_T):
                continue
            ds.cons_lost = True
            log.info("drive %d: heartbeat of node %d lost", slave.nid, ds.cons_node)
            self._error(slave, EMCY_HEARTBEAT)
            self._abort_connection(slave, lost=True)

    def _abort_connection(self, slave: _Slave, lost: bool = False) -> None:
        """The abort connection option 0x6007 (heartbeat lost, NMT stop, reset communication).

        For NMT events it acts only while the drive is enabled (switched on or beyond).
        """
        ds = slave.drive_state
        if not lost and ds.state not in (State.SWITCHED_ON, State.OPERATION_ENABLED,
                                         State.QUICK_STOP_ACTIVE):
            return
        option = slave.value(0x6007)
        if option == 1:
            if lost:
                self._set_state(slave, State.FAULT)  # the error (0x8130) is raised already
            else:
                self._fault(slave, EMCY_COMMUNICATION)
        elif option in (2, 3):
            cw = ds402.CW_DISABLE_VOLTAGE if option == 2 else ds402.CW_QUICK_STOP
            self._set_state(slave, ds402.transition(ds.state, cw, cw, slave.value(0x605A)))

    # ------------------------------------------------------------------ faults

    def _error(self, slave: _Slave, code: int) -> None:
        ds = slave.drive_state
        ds.error_code = code
        ds.error_register |= ERR_GENERIC | _error_class_bit(code)
        self._emcy(slave, code)

    def _clear_error(self, slave: _Slave) -> None:
        ds = slave.drive_state
        had = ds.error_register or ds.error_code
        ds.error_code = 0
        ds.error_register = 0
        if had:
            self._emcy(slave, 0x0000)  # error reset

    def _emcy(self, slave: _Slave, code: int) -> None:
        cob = slave.value(0x1014)
        if cob & PDO_INVALID or slave.nmt._state == nmt.STOPPED:
            return
        self._send(cob & 0x7FF, struct.pack("<HB5s", code, slave.drive_state.error_register,
                                            b""))
        self.emcys_sent += 1

    def _fault(self, slave: _Slave, code: int) -> None:
        """Transitions 13 + 14: FAULT REACTION ACTIVE (the brake engages) -> FAULT."""
        self._error(slave, code)
        self._set_state(slave, State.FAULT)

    # ------------------------------------------------------------------ CiA 402

    def _set_state(self, slave: _Slave, new: State) -> None:
        ds = slave.drive_state
        old = ds.state
        if new is old:
            return
        if old is State.FAULT and new is State.SWITCH_ON_DISABLED:
            self._clear_error(slave)  # transition 15: fault reset
        ds.state = new
        log.debug("drive %d: %s -> %s", slave.nid, old.name, new.name)
        self._react(slave)

    def _on_controlword(self, slave: _Slave, cw: int) -> None:
        ds = slave.drive_state
        prev, ds.last_cw = ds.last_cw, cw
        self._set_state(slave, ds402.transition(ds.state, cw, prev, slave.value(0x605A)))

    def _setpoint(self, slave: _Slave) -> tuple[float, bool, DriveMode, bool]:
        """(wheel torque [Nm], power stage on, mode, clamped to 0x6072) for the state now."""
        ds = slave.drive_state
        if ds.state is State.OPERATION_ENABLED:
            if slave.value(0x6060) == ds402.MODE_CST:
                pm = slave.value(0x6071)
                mx = slave.value(0x6072)
                c = max(-mx, min(mx, pm))
                return self.scale.to_wheel(c), True, DriveMode.TORQUE, c != pm
            return 0.0, True, DriveMode.HOLD, False
        if ds.state is State.QUICK_STOP_ACTIVE:
            return 0.0, True, DriveMode.HOLD, False
        return 0.0, False, DriveMode.HOLD, False  # power stage off, holding brake

    def _react(self, slave: _Slave) -> None:
        """Between SYNCs: a braking setpoint acts at once; torque waits for the next SYNC."""
        torque, enable, mode, _ = self._setpoint(slave)
        if mode is DriveMode.TORQUE:
            return
        slave.drive_state.cmd_limited = False
        self.drives[slave.nid].apply_now(torque, enable, mode, self.plant.t)

    def _statusword(self, slave: _Slave) -> int:
        ds = slave.drive_state
        oe = ds.state is State.OPERATION_ENABLED
        cst = oe and slave.value(0x6060) == ds402.MODE_CST
        sw = ds402.statusword(
            ds.state,
            warning=bool(ds.error_register) and ds.state not in (State.FAULT,
                                                                 State.FAULT_REACTION_ACTIVE),
            internal_limit=cst and (ds.cmd_limited or ds.model_limited),
        )
        if cst:
            sw |= ds402.SW_DRIVE_FOLLOWS
        return sw

    def _reader(self, slave: _Slave) -> Callable[..., Any]:
        n = slave.nid

        def read(index: int, subindex: int, od: Any) -> Any:
            if index == 0x6041:
                return self._statusword(slave)
            if index == 0x6064:
                plant = self.plant
                return self.drives[n].count(plant.theta(n) + plant.omega(n) * self.sample_lead)
            if index == 0x6077:
                return self.scale.to_per_mille(self.drives[n].last_torque)
            if index == 0x6061:
                return slave.value(0x6060)
            if index == 0x1001:
                return slave.drive_state.error_register
            if index == 0x603F:
                return slave.drive_state.error_code
            return None

        return read

    # ------------------------------------------------------------------ SDO checks and hooks

    def _validate(self, slave: _Slave, index: int, sub: int, obj: Any, data: bytes) -> None:
        if obj.data_type not in _NUMBER_TYPES:
            return
        value: int = obj.decode_raw(data)
        if index == 0x6007 and not 0 <= value <= 3:
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x605A and not 0 <= value <= 8:
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x1019 and (value == 1 or value > 240):
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x1005 and value & ((1 << 30) | (1 << 29)):
            raise SdoAbortedError(ABORT_RANGE)  # no SYNC producer, no 29-bit ids
        if index == 0x1014 and value & (1 << 29):
            raise SdoAbortedError(ABORT_RANGE)
        if 0x1400 <= index <= 0x15FF or 0x1800 <= index <= 0x19FF:
            self._validate_comm(slave, index, sub, value)
        elif 0x1600 <= index <= 0x17FF or 0x1A00 <= index <= 0x1BFF:
            self._validate_mapping(slave, index, sub, value)

    def _validate_comm(self, slave: _Slave, index: int, sub: int, value: int) -> None:
        if sub == 1:
            if value & (1 << 29):
                raise SdoAbortedError(ABORT_RANGE)
            cur = slave.value(index, 1)
            if not cur & PDO_INVALID and not value & PDO_INVALID and (
                    (cur & 0x7FF) != (value & 0x7FF)):
                raise SdoAbortedError(ABORT_RANGE)  # change the COB-ID of a disabled PDO only
        elif sub == 2 and not (value <= 240 or value in (254, 255)):
            raise SdoAbortedError(ABORT_RANGE)

    def _validate_mapping(self, slave: _Slave, index: int, sub: int, value: int) -> None:
        rx = index < 0x1A00
        comm = index - 0x200
        if not slave.value(comm, 1) & PDO_INVALID:
            raise SdoAbortedError(ABORT_STATE)  # disable the PDO (COB-ID bit 31) first
        if sub == 0:
            if value > 8:
                raise SdoAbortedError(ABORT_RANGE)
            bits = 0
            for k in range(1, value + 1):
                bits += self._check_entry(slave, rx, slave.value(index, k))
            if bits > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
        else:
            if slave.value(index, 0) != 0:
                raise SdoAbortedError(ABORT_STATE)  # set sub 0 to 0 first
            if value:
                self._check_entry(slave, rx, value)

    @staticmethod
    def _check_entry(slave: _Slave, rx: bool, entry: int) -> int:
        """Bits of a mapping entry ``index << 16 | sub << 8 | bits``; aborts if not mappable."""
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        od = slave.object_dictionary
        if index not in od:
            raise SdoAbortedError(ABORT_NOT_IN_OD)
        obj = od[index]
        if not isinstance(obj, objectdictionary.ODVariable):
            if sub not in obj:
                raise SdoAbortedError(ABORT_NOT_IN_OD)
            obj = obj[sub]
        elif sub != 0:
            raise SdoAbortedError(ABORT_NOT_IN_OD)
        if (not obj.pdo_mappable or obj.data_type not in _NUMBER_TYPES or bits != len(obj)
                or bits % 8 or (rx and not obj.writable) or (not rx and not obj.readable)):
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        return bits

    def _written(self, slave: _Slave, index: int, sub: int) -> None:
        if index == 0x6040:
            self._on_controlword(slave, slave.value(0x6040))
        elif index == 0x6060:
            self._react(slave)  # leaving CST in OPERATION ENABLED holds at once
        elif index == 0x1017:
            self._restart_producer(slave)
        elif index == 0x1016:
            self._configure_consumer(slave)
        elif index == 0x1005:
            self._route()
        elif 0x1400 <= index <= 0x1BFF:
            self._load_pdos(slave)
            self._route()

    # ------------------------------------------------------------------ PDO

    def _load_pdos(self, slave: _Slave) -> None:
        """Read the PDO configuration of ``slave`` from its object dictionary."""
        ds = slave.drive_state
        old = {p.number: p for p in ds.tpdos}
        ds.rpdos = self._read_pdos(slave, 0x1400)
        ds.tpdos = self._read_pdos(slave, 0x1800)
        for p in ds.tpdos:
            q = old.get(p.number)
            if q is not None and q.same_config(p):  # unchanged: keeps its SYNC phase
                p.last_data, p.syncs = q.last_data, q.syncs
        numbers = {p.number for p in ds.rpdos if p.valid}
        ds.rx_pending = {k: v for k, v in ds.rx_pending.items() if k in numbers}

    @staticmethod
    def _read_pdos(slave: _Slave, comm_base: int) -> list[_Pdo]:
        od = slave.object_dictionary
        out = []
        for k in range(512):
            comm = comm_base + k
            if comm not in od:
                continue
            cob = slave.value(comm, 1)
            n = slave.value(comm + 0x200, 0)
            entries = []
            for s in range(1, n + 1):
                e = slave.value(comm + 0x200, s)
                entries.append((e >> 16, (e >> 8) & 0xFF, (e & 0xFF) // 8))
            out.append(_Pdo(k + 1, cob & 0x7FF, not cob & PDO_INVALID, slave.value(comm, 2),
                            entries))
        return out

    def _on_rpdo(self, fid: int, data: bytes, plain: bool) -> None:
        for slave, p in self._rpdo_ids[fid]:
            if not plain or slave.nmt._state != nmt.OPERATIONAL or len(data) != p.length:
                self.dropped += 1
                continue
            self.commands += 1
            if p.trans_type <= 240:
                slave.drive_state.rx_pending[p.number] = data  # written at the next SYNC
            else:
                self._write_rpdo(slave, p, data)

    def _write_rpdo(self, slave: _Slave, p: _Pdo, data: bytes) -> None:
        pos = 0
        for index, sub, nbytes in p.entries:
            try:
                slave.set_data(index, sub, data[pos:pos + nbytes], check_writable=True)
            except SdoAbortedError as exc:
                self.dropped += 1
                log.debug("drive %d: RPDO%d 0x%04X:%d refused: %s", slave.nid, p.number,
                          index, sub, exc)
            pos += nbytes

    def _tpdo_data(self, slave: _Slave, p: _Pdo) -> bytes:
        return b"".join(bytes(slave.get_data(i, s)) for i, s, _ in p.entries)

    def _event_tpdos(self) -> None:
        for slave in self.slaves.values():
            if slave.nmt._state != nmt.OPERATIONAL or not slave.drive_state.powered:
                continue
            for p in slave.drive_state.tpdos:
                if p.valid and p.trans_type >= 254:
                    data = self._tpdo_data(slave, p)
                    if data != p.last_data:
                        p.last_data = data
                        self._send(p.cob_id, data)

    def _on_sync(self, fid: int, counter: int | None) -> None:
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
                  and s.nmt._state in (nmt.PRE_OPERATIONAL, nmt.OPERATIONAL)
                  and s.value(0x1005) & 0x7FF == fid]
        for slave in active:
            ds = slave.drive_state
            if ds.state is State.QUICK_STOP_ACTIVE and not 5 <= slave.value(0x605A) <= 8:
                self._set_state(slave, State.SWITCH_ON_DISABLED)  # 12: the quick stop ended
            if slave.nmt._state == nmt.OPERATIONAL:
                pending, ds.rx_pending = ds.rx_pending, {}
                by_number = {p.number: p for p in ds.rpdos}
                for number in sorted(pending):
                    self._write_rpdo(slave, by_number[number], pending[number])
        for n, slave in self.slaves.items():
            # every drive gets its setpoint (feeds its watchdog), applied by the sync below
            torque, enable, mode, limited = self._setpoint(slave)
            slave.drive_state.cmd_limited = limited
            self.drives[n].set_command(torque, enable, int(mode), now)
        for n, fb in self.bank.sync().items():
            self.slaves[n].drive_state.model_limited = bool(fb.status & STATUS_TORQUE_LIMITED)
        for slave in active:
            ds = slave.drive_state
            if slave.nmt._state != nmt.OPERATIONAL:
                continue
            for p in ds.tpdos:
                if not p.valid or p.trans_type > 240:
                    continue
                p.syncs += 1
                if p.trans_type == 0:
                    data = self._tpdo_data(slave, p)
                    if data != p.last_data:
                        p.last_data = data
                        self._send(p.cob_id, data)
                elif p.syncs % p.trans_type == 0:
                    data = self._tpdo_data(slave, p)
                    p.last_data = data
                    self._send(p.cob_id, data)
