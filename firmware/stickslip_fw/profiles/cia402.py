"""The ``cia402`` drive profile: CANopen CiA 402 drives (Maxon EPOS4) in cyclic synchronous torque.

Loop side (:class:`Cia402Profile`, frames in and out, time passed in, like the node):

* SYNC with the CiA 301 counter (1..240; the drives' 0x1019 = 240) at every tick;
* TPDO1 (0x180 + n, every SYNC): statusword 0x6041 and position actual value 0x6064
  (encoder increments, 160,000 per wheel revolution, int32 wrap). The drives sample at SYNC,
  so the sample time is the SYNC's time (no timestamp on the bus); the SYNC answered is the
  current one (feedback before it is caught by the node's receive-time check);
* RPDO1 (0x200 + n, applied at the next SYNC): controlword 0x6040 and target torque 0x6071 in
  per mille of the motor rated torque 0x6076 (read at boot), from wheel torque through the
  gear ratio and efficiency (``[drives]``);
* the statusword is mapped to the node's status bits (enabled, fault, watchdog hold = quick
  stop the drive engaged by itself, torque limited = internal limit active);
* heartbeats (0x700 + n) and EMCY (0x080 + n): a drive in FAULT, with an EMCY error pending
  (until its EMCY "error reset", code 0x0000, as CiA 301 has it), not OPERATIONAL, not
  enabled, or silent for longer than the consumer time is *down*: its wheel gets its safe
  action. A fault is reset only on request (``stickslip drives reset``), never here;
* the controller's own heartbeat (0x700 + ``controller_id``) every ``heartbeat_ms``; the
  drives consume it (0x1016) and quick-stop (0x6007 = 3) when it stops.

Boot (:meth:`Cia402Profile.boot`, on the ``canopen`` package: network, NMT, SDO client, PDO
maps): NMT reset communication, wait for every node's boot-up, configure each node by SDO in
PRE-OPERATIONAL and read every written value back, NMT start, then walk the CiA 402 state
machine to OPERATION ENABLED by controlword, checked by statusword, within a timeout per step.
A node that does not answer ends the boot with one error naming it; nothing is enabled.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import can
from stickslip_dbc import cia402_dbc_path, eds_path

from stickslip_fw.profiles.base import BootError, BootReport, DriveDown
from stickslip_fw.wire import nmt
from stickslip_fw.wire.codec import Codec, CodecError
from stickslip_fw.wire.drive_status import (
    STATUS_ENABLED,
    STATUS_FAULT,
    STATUS_TIMEOUT,
    STATUS_TORQUE_LIMITED,
)
from stickslip_fw.wire.ds402 import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    MODE_CST,
    SW_INTERNAL_LIMIT,
    State,
    TorqueScale,
    controlword_towards,
    state_of,
)
from stickslip_fw.wire.frames import MODE_HOLD, MODE_TORQUE, CanAdapter, Feedback, FrameError

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig

log = logging.getLogger(__name__)

SYNC_OVERFLOW = 240  # 0x1019: the SYNC counter runs 1..240
ABORT_QUICK_STOP = 3  # 0x6007 abort connection option: quick stop
QUICK_STOP_STAY = 6  # 0x605A: quick stop ramp, stay in QUICK STOP ACTIVE (holds)
TIME_BITS = 20  # the node's encoder tracker wants a 20-bit microsecond sample clock
_ENABLED = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
_FAULTY = (State.FAULT, State.FAULT_REACTION_ACTIVE)

#: short names of common EMCY / 0x603F error codes (CiA 301 / 402, EPOS4)
ERROR_CODES = {
    0x0000: "no error", 0x1000: "generic error", 0x2310: "overcurrent",
    0x3210: "overvoltage", 0x3220: "undervoltage", 0x4210: "overtemperature",
    0x5113: "supply voltage low", 0x7320: "position sensor", 0x8110: "CAN overrun",
    0x8120: "CAN error passive", 0x8130: "heartbeat / life guard error",
    0x8140: "CAN bus-off recovered", 0x8611: "following error",
}


def error_text(code: int) -> str:
    """``0x8130 heartbeat / life guard error``: an error code with its name where known."""
    name = ERROR_CODES.get(code, ERROR_CODES.get(code & 0xFF00, "device specific"))
    return f"0x{code:04X} {name}"


def cia402_adapter() -> CanAdapter:
    """The adapter for the controller's own frames over ``cia402.dbc``."""
    return CanAdapter(Codec(cia402_dbc_path()))


@dataclass(slots=True)
class _Drive:
    """What the loop knows of one drive."""

    node: int
    scale: TorqueScale
    state: State = State.SWITCH_ON_DISABLED
    commanded_mode: int = MODE_TORQUE
    nmt: int | None = None  # last heartbeat state
    heartbeat_t: float | None = None  # [s] tick time of the last heartbeat
    emcy: int = 0  # pending EMCY error code, until the drive's EMCY "error reset" (code 0)
    emcy_register: int = 0


class Cia402Profile:
    """The cia402 drive profile (see the module docstring)."""

    name: str = "cia402"
    #: quick stop (the drive brakes to a stand and holds), then disable (brake), twice to
    #: let the last statusword confirm it
    shutdown_steps: tuple[tuple[bool, int], ...] = (
        (True, MODE_HOLD), (False, MODE_HOLD), (False, MODE_HOLD))

    def __init__(self, codec: Codec, drives: DrivesConfig, period: float = 0.01) -> None:
        self.codec = codec
        self.cfg = drives
        self.period = period
        self._sync = codec.message("SYNC")
        self._tpdo = {}
        self._rpdo = {}
        self._emcy = {}
        fb_ids: dict[int, int] = {}
        self.feedback_ids: Mapping[int, int] = fb_ids
        passive: set[int] = set()
        nodes = []
        for name in codec.names():
            if name.startswith("TPDO1_"):
                n = int(name.split("_")[1])
                nodes.append(n)
                fc = codec.message(name)
                self._tpdo[n] = fc
                fb_ids[fc.frame_id] = n
                self._rpdo[n] = codec.message(f"RPDO1_{n}")
                self._emcy[n] = codec.message(f"EMCY_{n}")
                passive |= {self._emcy[n].frame_id, codec.frame_id(f"HEARTBEAT_{n}")}
        self.nodes: tuple[int, ...] = tuple(sorted(nodes))
        self.sync_id: int = self._sync.frame_id
        self.command_ids: frozenset[int] = frozenset(fc.frame_id for fc in self._rpdo.values())
        self.passive_ids: frozenset[int] = frozenset(passive)
        self._hb_node = {codec.frame_id(f"HEARTBEAT_{n}"): n for n in self.nodes}
        self._emcy_node = {fc.frame_id: n for n, fc in self._emcy.items()}
        self._ctrl_hb = codec.message("CTRL_HEARTBEAT")
        default = default_torque_scale(drives)
        self.drives = {n: _Drive(n, default) for n in self.nodes}
        self._hb_every = max(1, round(drives.heartbeat_ms * 1e-3 / period))
        self._syncs = 0
        self._sync_t = 0.0  # [s] tick time of the latest SYNC
        self._sync_us = 0
        self._counter = 0
        self.emergencies = 0

    # -- loop side --------------------------------------------------------------
    def sync_message(self, counter: int, timestamp: float) -> can.Message:
        self._syncs += 1
        self._counter = counter
        self.sync_sent(timestamp)
        return can.Message(timestamp=timestamp, arbitration_id=self.sync_id,
                           is_extended_id=False, check=False,
                           data=self._sync.pack((self._syncs - 1) % SYNC_OVERFLOW + 1))

    def sync_sent(self, timestamp: float) -> None:
        """The time [s, tick time] the SYNC actually went out: the drives' sample time."""
        self._sync_t = timestamp
        self._sync_us = round(timestamp * 1e6) & ((1 << TIME_BITS) - 1)

    def decode_feedback(self, node: int, msg: can.Message) -> Feedback:
        try:
            sw, pos = self._tpdo[node].unpack(msg.data)
        except CodecError as exc:
            raise FrameError(str(exc), "malformed") from exc
        d = self.drives[node]
        st = state_of(int(sw))
        d.state = st
        status = 0
        if st in _ENABLED:
            status |= STATUS_ENABLED
        if st in _FAULTY:
            status |= STATUS_FAULT
        if st is State.QUICK_STOP_ACTIVE and d.commanded_mode != MODE_HOLD:
            status |= STATUS_TIMEOUT  # the drive holds on its own (abort connection)
        if int(sw) & SW_INTERNAL_LIMIT:
            status |= STATUS_TORQUE_LIMITED
        return Feedback(node, int(pos), self._sync_us, status, self._counter)

    def controlword(self, node: int, enable: bool, mode: int) -> int:
        """The controlword that moves drive ``node`` toward the commanded (enable, mode)."""
        st = self.drives[node].state
        if st in _FAULTY:
            return CW_DISABLE_VOLTAGE  # a fault is reset only on request
        if not enable:
            return CW_DISABLE_VOLTAGE if st is State.QUICK_STOP_ACTIVE else CW_SHUTDOWN
        if mode == MODE_HOLD and st in _ENABLED:
            return CW_QUICK_STOP
        if st is State.QUICK_STOP_ACTIVE:
            return CW_ENABLE_OPERATION  # transition 16 (quick stop option 5..8)
        return controlword_towards(st, State.OPERATION_ENABLED)

    def command_message(self, node: int, torque: float, enable: bool, mode: int, counter: int,
                        timestamp: float = 0.0) -> can.Message:
        d = self.drives[node]
        d.commanded_mode = mode if enable else MODE_HOLD
        cw = self.controlword(node, enable, mode)
        pm = 0
        if enable and mode == MODE_TORQUE and d.state is State.OPERATION_ENABLED:
            pm = d.scale.to_per_mille(torque if math.isfinite(torque) else 0.0)
        return can.Message(timestamp=timestamp, arbitration_id=self._rpdo[node].frame_id,
                           is_extended_id=False, check=False, data=self._rpdo[node].pack(cw, pm))

    def drive_frame(self, msg: can.Message) -> str | None:
        fid = msg.arbitration_id
        n = self._hb_node.get(fid)
        if n is not None:
            if len(msg.data) >= 1:
                d = self.drives[n]
                d.nmt = msg.data[0] & 0x7F
                d.heartbeat_t = self._sync_t
            return None
        n = self._emcy_node.get(fid)
        if n is None:
            return None
        try:
            code, reg, _ = self._emcy[n].unpack(msg.data)
        except CodecError:
            return f"drive {n}: malformed EMCY {bytes(msg.data).hex()}"
        d = self.drives[n]
        self.emergencies += 1
        if code == 0:
            d.emcy = 0
            return f"drive {n}: EMCY error reset (register 0x{int(reg):02X})"
        d.emcy, d.emcy_register = int(code), int(reg)
        return f"drive {n}: EMCY {error_text(int(code))}, error register 0x{int(reg):02X}"

    def tick_messages(self, tick: int, timestamp: float) -> list[can.Message]:
        if tick % self._hb_every:
            return []
        return [can.Message(timestamp=timestamp, arbitration_id=self._ctrl_hb.frame_id,
                            is_extended_id=False, check=False,
                            data=self._ctrl_hb.pack(nmt.OPERATIONAL))]

    def drives_down(self, timestamp: float) -> list[DriveDown]:
        out = []
        lost = self.cfg.consumer_ms * 1e-3 + 1e-9  # (tick times are float sums)
        for n, d in self.drives.items():
            if d.heartbeat_t is None:
                d.heartbeat_t = timestamp  # the consumer time runs from the first tick
            if timestamp - d.heartbeat_t > lost:
                out.append(DriveDown(n, f"no heartbeat for {timestamp - d.heartbeat_t:.2f} s"))
            elif d.state in _FAULTY or d.emcy:
                out.append(DriveDown(n, f"fault {error_text(d.emcy)}" if d.emcy else
                                     f"{d.state.name}"))
            elif d.nmt is not None and d.nmt != nmt.OPERATIONAL:
                out.append(DriveDown(n, f"NMT state {d.nmt}, not OPERATIONAL"))
            elif d.state not in _ENABLED:
                out.append(DriveDown(n, f"{d.state.name}, enabling"))
        return out

    # -- boot ---------------------------------------------------------------------
    def boot(self, bus: can.BusABC, nodes: tuple[int, ...], *,
             clock: Callable[[], float] = time.monotonic,
             sleep: Callable[[float], None] = time.sleep) -> BootReport:
        """NMT reset, configure by SDO with read-back, NMT start, enable (see module doc)."""
        return Cia402Boot(self, bus, nodes, clock, sleep).run()


@functools.cache
def eds_rated_torque() -> float:
    """0x6076's default in the shipped EDS (raw units), used until a boot reads the drive."""
    import canopen

    var = canopen.import_od(str(eds_path()), 1)[0x6076]
    assert isinstance(var, canopen.objectdictionary.ODVariable)
    return float(var.default or 0)


def default_torque_scale(drives: DrivesConfig) -> TorqueScale:
    """The torque units of an EDS-default drive under ``[drives]``: 0x6076 of the shipped
    EDS in ``rated_torque_unit``, ``gear_ratio``, ``efficiency``. The master's until a boot
    reads the drive's own 0x6076; the emulated drives' (they are that EDS)."""
    return TorqueScale(eds_rated_torque() * drives.rated_torque_unit, drives.gear_ratio,
                       drives.efficiency)


class Cia402Boot:
    """One boot of the cia402 drives on a bus (canopen: network, NMT, SDO, PDO maps)."""

    def __init__(self, profile: Cia402Profile, bus: can.BusABC, nodes: tuple[int, ...],
                 clock: Callable[[], float], sleep: Callable[[float], None]) -> None:
        self.p = profile
        self.cfg = profile.cfg
        self.bus = bus
        self.nodes = tuple(nodes)
        self.clock = clock
        self.sleep = sleep
        self.info: dict[int, dict[str, Any]] = {n: {} for n in self.nodes}
        self._bootup: dict[int, float] = {}
        self._nmt: dict[int, int] = {}

    def run(self) -> BootReport:
        import canopen

        t0 = self.clock()
        net = canopen.Network(bus=self.bus)
        # A lockstep loopback answers inside send() and delivers to the network itself.
        threaded = not getattr(self.bus, "delivers_synchronously", False)
        attach = getattr(self.bus, "attach_network", None)
        if attach is not None:
            attach(net)
        if threaded:
            net.notifier = can.Notifier(self.bus, net.listeners, 0.02)
        enabled: list[Any] = []
        try:
            for n in self.nodes:
                net.subscribe(0x700 + n, self._on_heartbeat)
            net.send_message(0x000, bytes([nmt.RESET_COMMUNICATION, 0]))
            self._wait(lambda: all(n in self._bootup for n in self.nodes),
                       self.cfg.boot_timeout)
            missing = [n for n in self.nodes if n not in self._bootup]
            if missing:
                raise BootError(
                    f"drive node{'s' if len(missing) > 1 else ''} "
                    f"{', '.join(map(str, missing))}: no boot-up within "
                    f"{self.cfg.boot_timeout:g} s after NMT reset communication; "
                    "no drive was enabled")
            remote = {}
            for n in self.nodes:
                rn = canopen.RemoteNode(n, canopen.import_od(str(eds_path()), n))
                rn.sdo.RESPONSE_TIMEOUT = self.cfg.step_timeout
                rn.sdo.MAX_RETRIES = 1
                net.add_node(rn)
                remote[n] = rn
                self._configure(n, rn)
            # (OPERATIONAL is checked by the loop: a drive whose heartbeat says otherwise,
            # or that sends no TPDO, is down and gets its wheel's safe action)
            net.send_message(0x000, bytes([nmt.START, 0]))
            for n in self.nodes:
                enabled.append(remote[n])
                self.info[n]["state"] = self._enable(n, remote[n]).name
            # the drives consume our heartbeat from now on; the loop keeps it going
            net.send_message(0x700 + self.cfg.controller_id, bytes([nmt.OPERATIONAL]))
        except BootError:
            self._disable(enabled)
            raise
        except canopen.SdoAbortedError as exc:
            self._disable(enabled)
            raise BootError(f"boot: SDO abort: {exc}; no drive left enabled") from None
        except canopen.SdoCommunicationError as exc:
            self._disable(enabled)
            raise BootError(f"boot: {exc}; no drive left enabled") from None
        finally:
            if threaded and net.notifier is not None:
                net.notifier.stop(1.0)
            for n in self.nodes:
                net.unsubscribe(0x700 + n)
        for n in self.nodes:
            d = self.p.drives[n]
            d.state = State.OPERATION_ENABLED
            d.nmt = nmt.OPERATIONAL
            d.heartbeat_t = None
        secs = self.clock() - t0
        log.info("cia402 boot: %d drives OPERATION ENABLED in %.3f s", len(self.nodes), secs)
        return BootReport(self.nodes, secs, self.info)

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        n = can_id - 0x700
        if not data:
            return
        if data[0] == nmt.INITIALISING:
            self._bootup[n] = self.clock()
        self._nmt[n] = data[0] & 0x7F

    def _wait(self, done: Callable[[], bool], timeout: float) -> None:
        end = self.clock() + timeout
        while not done() and self.clock() < end:
            self.sleep(0.005)

    def _configure(self, n: int, rn: Any) -> None:
        """SDO configuration in PRE-OPERATIONAL; every written value read back."""
        c = self.cfg
        info = self.info[n]
        ident = rn.sdo[0x1018]
        info["identity"] = {k: int(ident[i].raw) for i, k in
                            ((1, "vendor"), (2, "product"), (3, "revision"), (4, "serial"))}
        rated_raw = int(rn.sdo[0x6076].raw)
        if rated_raw <= 0:
            raise BootError(f"drive node {n}: motor rated torque 0x6076 is {rated_raw}")
        scale = TorqueScale(rated_raw * c.rated_torque_unit, c.gear_ratio, c.efficiency)
        self.p.drives[n].scale = scale
        info["rated_torque_nm"] = scale.rated_torque
        max_pm = min(abs(scale.to_per_mille(c.max_torque)), 0xFFFF)
        writes = [
            (0x6060, 0, MODE_CST, "modes of operation"),
            (0x6071, 0, 0, "target torque"),
            (0x6072, 0, max_pm, "max torque"),
            (0x1019, 0, SYNC_OVERFLOW, "SYNC counter overflow"),
            (0x1006, 0, round(self.p.period * 1e6), "communication cycle period"),
            (0x1017, 0, c.heartbeat_ms, "producer heartbeat time"),
            (0x1016, 1, (c.controller_id << 16) | c.consumer_ms, "consumer heartbeat time"),
            (0x605A, 0, QUICK_STOP_STAY, "quick stop option code"),
            (0x6007, 0, ABORT_QUICK_STOP, "abort connection option code"),
        ]
        for idx, sub, value, _ in writes:
            self._sdo(rn, idx, sub).raw = value
        # PDOs with canopen's maps (disable, map, transmission type 1, enable): TPDO1
        # statusword + position, TPDO2 off, RPDO1 controlword + target torque
        for pdo_map, cob, objects in ((rn.tpdo[1], 0x180, (0x6041, 0x6064)),
                                      (rn.tpdo[2], 0x280, ()),
                                      (rn.rpdo[1], 0x200, (0x6040, 0x6071))):
            pdo_map.clear()
            for obj in objects:
                pdo_map.add_variable(obj)
            pdo_map.cob_id, pdo_map.trans_type, pdo_map.enabled = cob + n, 1, bool(objects)
            pdo_map.save()
        writes += [
            (0x1800, 1, 0x180 + n, "TPDO1 COB-ID"), (0x1800, 2, 1, "TPDO1 transmission type"),
            (0x1A00, 0, 2, "TPDO1 entries"), (0x1A00, 1, 0x60410010, "TPDO1 statusword"),
            (0x1A00, 2, 0x60640020, "TPDO1 position actual value"),
            (0x1801, 1, 0x80000280 + n, "TPDO2 COB-ID (disabled)"),
            (0x1400, 1, 0x200 + n, "RPDO1 COB-ID"), (0x1400, 2, 1, "RPDO1 transmission type"),
            (0x1600, 0, 2, "RPDO1 entries"), (0x1600, 1, 0x60400010, "RPDO1 controlword"),
            (0x1600, 2, 0x60710010, "RPDO1 target torque"),
        ]
        checked = {}
        for idx, sub, value, what in writes:
            got = int(self._sdo(rn, idx, sub).raw)
            if idx in (0x1800, 0x1801, 0x1400) and sub == 1:
                got &= 0xBFFFFFFF  # bit 30 (RTR not allowed) is the drive's business
            if got != value:
                raise BootError(f"drive node {n}: {what} 0x{idx:04X}:{sub} read back "
                                f"{got:#x}, wrote {value:#x}; no drive was enabled")
            checked[f"0x{idx:04X}:{sub}"] = got
        info["read_back"] = checked

    @staticmethod
    def _sdo(rn: Any, idx: int, sub: int) -> Any:
        obj = rn.sdo[idx]
        return obj[sub] if sub or not hasattr(obj, "raw") else obj

    def _enable(self, n: int, rn: Any) -> State:
        """Walk the CiA 402 state machine to OPERATION ENABLED by controlword (SDO)."""
        st: State = state_of(int(rn.sdo[0x6041].raw))
        for _ in range(6):
            if st is State.OPERATION_ENABLED:
                return st
            if st in _FAULTY:
                code = int(rn.sdo[0x603F].raw)
                raise BootError(f"drive node {n}: in {st.name} (error {error_text(code)}); "
                                f"reset it with `stickslip drives reset {n}`")
            cw = controlword_towards(st, State.OPERATION_ENABLED)
            rn.sdo[0x6040].raw = cw
            end = self.clock() + self.cfg.step_timeout
            new: State = st
            while True:
                new = state_of(int(rn.sdo[0x6041].raw))
                if new is not st or self.clock() >= end:
                    break
                self.sleep(0.002)
            if new is st:
                raise BootError(f"drive node {n}: still {st.name} {self.cfg.step_timeout:g} s "
                                f"after controlword 0x{cw:04X}; no drive left enabled")
            st = new
        raise BootError(f"drive node {n}: did not reach OPERATION_ENABLED (now {st.name})")

    def _disable(self, nodes: list[Any]) -> None:
        for rn in nodes:
            try:
                rn.sdo[0x6040].raw = CW_SHUTDOWN
            except Exception as exc:  # best effort on the way out
                log.error("drive node %d: could not disable after a failed boot: %s", rn.id,
                          exc)
