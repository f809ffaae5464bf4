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
  action. A fault is reset only on request (``stickslip drives reset``), never here. A
  heartbeat saying the drive sends no PDOs (STOPPED, PRE-OPERATIONAL) while its TPDOs keep
  coming is forged (a problem, no re-boot; its heartbeats are judged by its TPDOs from then);
* the controller's own heartbeat (0x700 + ``controller_id``) every ``heartbeat_ms``; the
  drives consume it (0x1016) and quick-stop (0x6007 = 3) when it stops;
* the configuration read back in the loop (:mod:`.cia402_guard`): every PDO (4 RPDOs, 4
  TPDOs), 0x1005, 0x1006, 0x1014, 0x1016/0x1017, 0x6007, 0x605A/0x605C, 0x6060, 0x6072,
  0x6076; drift is a problem, the drive down and a quick stop by SDO at once, confirmed by
  0x6041. The RPDO and SYNC COB-IDs a drive is seen to obey are watched: a frame there from
  another node is foreign control (:meth:`Cia402Profile.foreign_frame` returns True).

Boot (:meth:`Cia402Profile.boot`, on the ``canopen`` package: network, NMT, SDO client, PDO
maps): NMT reset communication, wait for every node's boot-up, configure each node by SDO in
PRE-OPERATIONAL (every PDO but TPDO1 and RPDO1 disabled, maps cleared) and read every written
value back, NMT start, then walk the CiA 402 state
machine to OPERATION ENABLED by controlword, checked by statusword, within a timeout per step.
A node that does not answer ends the boot with one error naming it; nothing is enabled.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

import can
from stickslip_dbc import cia402_dbc_path, eds_path

from stickslip_fw.profiles import cia402_guard as guard
from stickslip_fw.profiles.base import BootError, BootReport, DriveDown
from stickslip_fw.profiles.cia402_guard import SdoLane, SdoOp, nmt_message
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
    SW_DRIVE_FOLLOWS,
    SW_INTERNAL_LIMIT,
    SW_WARNING,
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
_NO_PDOS = (nmt.STOPPED, nmt.PRE_OPERATIONAL, nmt.INITIALISING)  # NMT states without PDOs
#: [ticks] a drive down this long for a lost heartbeat, an NMT state or a fault is reported
#: lost (a problem); shorter: its down ticks are in the warnings
LOST_TICKS = 3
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
    emcy_tpdos: int = 0  # TPDOs since the pending EMCY showing neither fault nor warning
    emcy_unconfirmed: int = 0  # EMCYs the drive's TPDOs contradicted (forged?)
    tpdo_tick: int = 0  # profile tick of the latest TPDO
    sdo_state: State | None = None  # state read by SDO (0x6041) in the loop
    sdo_state_tick: int = -10
    nmt_pending: str | None = None  # a foreign NMT command, until the drive's next heartbeat
    hold_ticks: int = 0  # ticks the drive's answers showed the safe action not taken
    silent_ticks: int = 0  # ticks of a safe action without an answer that could tell
    tpdos: int = 0  # TPDOs received since the loop's first SYNC
    hold_owed: int = 0  # TPDOs still owed for SYNCs before the safe action took effect
    evidence: bool = False  # the latest TPDO answers a SYNC after the safe action took effect
    safe_confirmed: bool = False  # the current safe action was confirmed by the drive
    confirm_ticks_max: int = 0  # [ticks] the longest a safe action took to be confirmed
    sdo_escalations: int = 0
    nmt_escalations: int = 0
    failed: int = 0  # safe actions not confirmed within guard.ESC_FAIL ticks
    we_stopped: bool = False  # we sent this drive NMT stop
    drift: str | None = None  # configuration read back differs from the boot's
    drifts: int = 0
    unknown_sw: int = 0  # statuswords matching no CiA 402 state
    bad_state: bool = False  # the latest statusword matched no state
    disabled_by_other: str | None = None  # left OPERATION ENABLED without our command
    foreign: dict[str, int] = field(default_factory=dict)  # foreign frames by service
    foreign_cmd_tick: int = -10**9  # profile tick of the latest foreign command / NMT
    verify_all: bool = False  # a full read-back of the configuration is queued
    reboot_step: str | None = None  # "preop" | "config" (a re-boot in progress)
    reboot_start: int = 0
    reboot_ok: bool = True
    reboots: int = 0
    reboot_failures: int = 0
    down_ticks: int = 0
    lane: SdoLane | None = None
    max_pm: int = 32767  # 0x6072 as the boot wrote it [per mille of rated]
    #: COB-IDs the drive obeys as last read back: 0x14xx (RPDO) / 0x1005 (SYNC) -> COB-ID
    obeyed: dict[int, int] = field(default_factory=dict)
    hb_claim: int | None = None  # SYNC count when a heartbeat said "no PDOs" (to cross-check)
    hb_forged: int = 0  # heartbeats its TPDOs contradicted
    hb_untrusted: bool = False  # a forged heartbeat seen: its TPDOs tell its NMT state
    reboot_budget: float = float(guard.REBOOTS_MAX)  # re-boots left (refills when healthy)
    healthy_ticks: int = 0  # ticks up in a row (not down)
    down_since: int | None = None  # profile tick the drive went down (None: up)
    said: set[str] = field(default_factory=set)  # one-off report lines already made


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
        #: drive ids only we send on: id -> service. Grows with what the read-back shows
        #: the drives obey (an RPDO or SYNC moved to another COB-ID): a frame there is foreign
        self.foreign_ids: dict[int, str] = {0x000: "nmt"} | {
            base + n: svc for n in self.nodes
            for base, svc in ((0x600, "sdo"), (0x300, "rpdo"), (0x400, "rpdo"),
                              (0x500, "rpdo"))}
        self._static_foreign = dict(self.foreign_ids)
        self._obeyed: dict[int, set[int]] = {}  # COB-ID -> drives that obey it (not ours)
        self._hb_heard: set[int] = set()  # drives heard since the latest SYNC
        self.passive_ids = frozenset(passive | {0x580 + n for n in self.nodes})
        self._sdo_node = {0x580 + n: n for n in self.nodes}
        self.hold_all = False
        for n, d in self.drives.items():
            d.lane = SdoLane(n)
        self._expected: dict[int, list[tuple[int, int, int, int, str]]] = {}
        self._verify_at = 0  # round robin over (node, object) of the periodic read-back
        self.problems: list[str] = []
        #: precautions taken (escalations), for the summary; they do not fail the run
        self.warnings: list[str] = []
        self._config_ops: dict[int, list[tuple[int, int, int, int]]] = {}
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
        """The time [s, tick time] the SYNC actually went out: the drives' sample time.

        A heartbeat taken since the previous SYNC counts as heard at this one (it may have
        waited in the receive queue while the loop stalled: not a drive's silence)."""
        self._sync_t = timestamp
        self._sync_us = round(timestamp * 1e6) & ((1 << TIME_BITS) - 1)
        for n in self._hb_heard:
            self.drives[n].heartbeat_t = timestamp
        self._hb_heard.clear()

    def decode_feedback(self, node: int, msg: can.Message) -> Feedback:
        try:
            sw, pos = self._tpdo[node].unpack(msg.data)
        except CodecError as exc:
            raise FrameError(str(exc), "malformed") from exc
        d = self.drives[node]
        d.tpdo_tick = self._syncs
        if self._syncs:
            d.tpdos += 1
        # one TPDO per SYNC, in order: those owed answer SYNCs before the safe action took
        # effect (a host that starved the drives delivers them late), the rest show it
        d.evidence = d.hold_owed == 0
        d.hold_owed = max(0, d.hold_owed - 1)
        if d.hb_claim is not None and self._syncs >= d.hb_claim + 2:
            # it answered the second SYNC after a heartbeat that said it sends no PDOs
            self._problem(f"drive {node}: heartbeat said NMT state {d.nmt} but its TPDOs keep "
                          "coming: a forged heartbeat (another node); its heartbeats are "
                          "cross-checked with its TPDOs, no re-boot")
            d.hb_forged += 1
            d.hb_untrusted = True
            d.hb_claim = None
            d.nmt = nmt.OPERATIONAL
        sw = int(sw)
        try:
            st = state_of(sw)
        except ValueError:
            # a counted, named fault: the drive is down until a statusword makes sense
            d.unknown_sw += 1
            d.bad_state = True
            raise FrameError(f"statusword 0x{sw:04X} matches no CiA 402 state",
                             "bad_statusword") from None
        d.bad_state = False
        prev = d.state
        d.state = st
        booted = node in self._expected  # (checks against what the boot configured)
        if (booted and prev is State.OPERATION_ENABLED and d.commanded_mode == MODE_TORQUE
                and st in (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON,
                           State.SWITCHED_ON) and d.reboot_step is None
                and d.disabled_by_other is None):
            # not our command (we command enable), no fault: another node disabled it.
            # Not re-enabled behind its back: down for the rest of the run, reported.
            d.disabled_by_other = f"left OPERATION ENABLED for {st.name} without our command"
            self._problem(f"drive {node}: {d.disabled_by_other}; not re-enabled")
        if d.emcy:
            # an EMCY is the drive's when its statusword shows the fault or a warning
            if st in _FAULTY or sw & SW_WARNING:
                d.emcy_tpdos = 0
                key = f"emcy{d.emcy}"
                if key not in d.said:
                    d.said.add(key)
                    hint = (" (our heartbeat did not reach it within its consumer time "
                            "0x1016: it took its abort connection action, 0x6007)"
                            if d.emcy == 0x8130 else "")
                    self._problem(f"drive {node}: EMCY {error_text(d.emcy)} confirmed by its "
                                  f"statusword{hint}")
            else:
                d.emcy_tpdos += 1
                if d.emcy_tpdos >= guard.EMCY_CONFIRM_TPDOS:
                    log.warning("drive %d: EMCY %s not confirmed by %d TPDOs (no fault, no "
                                "warning): ignored", node, error_text(d.emcy), d.emcy_tpdos)
                    self._warn(f"drive {node}: EMCY {error_text(d.emcy)} not confirmed by its "
                               "TPDOs (no fault, no warning): ignored (forged?)")
                    d.emcy, d.emcy_tpdos = 0, 0
                    d.emcy_unconfirmed += 1
        if (booted and st is State.OPERATION_ENABLED and d.commanded_mode == MODE_TORQUE
                and not sw & SW_DRIVE_FOLLOWS and d.drift is None and d.reboot_step is None):
            self._drift(d, "statusword bit 12 clear in OPERATION ENABLED: not following "
                        "the target torque (0x6060 changed?)")
        status = 0
        if st in _ENABLED:
            status |= STATUS_ENABLED
        if st in _FAULTY:
            status |= STATUS_FAULT
        if st is State.QUICK_STOP_ACTIVE and d.commanded_mode != MODE_HOLD:
            status |= STATUS_TIMEOUT  # the drive holds on its own (abort connection)
        if sw & SW_INTERNAL_LIMIT:
            status |= STATUS_TORQUE_LIMITED
        return Feedback(node, int(pos), self._sync_us, status, self._counter)

    def controlword(self, node: int, enable: bool, mode: int) -> int:
        """The controlword that moves drive ``node`` toward the commanded (enable, mode)."""
        st = self.drives[node].state
        if st in _FAULTY:
            return CW_DISABLE_VOLTAGE  # a fault is reset only on request
        if not enable:
            return CW_DISABLE_VOLTAGE if st is State.QUICK_STOP_ACTIVE else CW_SHUTDOWN
        if self.drives[node].disabled_by_other:  # never re-enabled behind the other's back
            return CW_SHUTDOWN if st is State.READY_TO_SWITCH_ON else CW_DISABLE_VOLTAGE
        if mode == MODE_HOLD and st in _ENABLED:
            return CW_QUICK_STOP
        if st is State.QUICK_STOP_ACTIVE:
            return CW_ENABLE_OPERATION  # transition 16 (quick stop option 5..8)
        return controlword_towards(st, State.OPERATION_ENABLED)

    def command_message(self, node: int, torque: float, enable: bool, mode: int, counter: int,
                        timestamp: float = 0.0) -> can.Message:
        d = self.drives[node]
        held = mode if enable else MODE_HOLD
        if held == MODE_HOLD and d.commanded_mode != MODE_HOLD:
            # sent after this tick's SYNC, applied at the next: the TPDOs of the SYNCs so far
            # not yet received and the next one's cannot show it (bounded: lost TPDOs)
            d.hold_owed = min(max(0, self._syncs - d.tpdos), guard.OWED_MAX) + 1
            d.tpdos = max(d.tpdos, self._syncs - guard.OWED_MAX)
        d.commanded_mode = held
        cw = self.controlword(node, enable, mode)
        pm = 0
        if enable and mode == MODE_TORQUE and d.state is State.OPERATION_ENABLED:
            pm = d.scale.to_per_mille(torque if math.isfinite(torque) else 0.0)
            mx = d.max_pm
            pm = max(-mx, min(mx, pm))  # never more than the configured limit [Nm]
        return can.Message(timestamp=timestamp, arbitration_id=self._rpdo[node].frame_id,
                           is_extended_id=False, check=False, data=self._rpdo[node].pack(cw, pm))

    def drive_frame(self, msg: can.Message) -> str | None:
        fid = msg.arbitration_id
        n = self._hb_node.get(fid)
        if n is not None:
            if len(msg.data) >= 1:
                d = self.drives[n]
                st = msg.data[0] & 0x7F
                d.heartbeat_t = self._sync_t
                self._hb_heard.add(n)
                if (st in _NO_PDOS and self._expected and not d.we_stopped
                        and d.reboot_step is None and d.nmt_pending is None):
                    # a state that sends no TPDO: cross-checked with the TPDOs that follow
                    if d.hb_untrusted and self._syncs - d.tpdo_tick <= 1:
                        d.hb_forged += 1  # its TPDOs keep coming: not in that state
                        return None
                    if d.hb_claim is None and d.nmt == nmt.OPERATIONAL:
                        d.hb_claim = self._syncs  # (a change from OPERATIONAL only)
                else:
                    d.hb_claim = None
                d.nmt = st
                d.nmt_pending = None
            return None
        n = self._sdo_node.get(fid)
        if n is not None:
            lane = self.drives[n].lane
            if lane is not None:
                lane.answer(bytes(msg.data))  # an answer to another node's request: ignored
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
        d.emcy, d.emcy_register, d.emcy_tpdos = int(code), int(reg), 0
        return f"drive {n}: EMCY {error_text(int(code))}, error register 0x{int(reg):02X}"

    def foreign_frame(self, msg: can.Message, service: str) -> bool:
        """Another node addressed the drives: note it per drive; check what it may have done.

        True if the frame is on a COB-ID a drive obeys (its RPDO1, an RPDO or SYNC the
        read-back shows enabled on that id): foreign *control*, which the node's policy acts
        on; False for NMT, SDO and ids no drive obeys now."""
        fid = msg.arbitration_id
        data = bytes(msg.data)
        obeyed = self._obeyed.get(fid)
        if service in ("rpdo", "sync") and obeyed:
            for n in sorted(obeyed):
                d = self.drives[n]
                d.foreign[service] = d.foreign.get(service, 0) + 1
                d.foreign_cmd_tick = self._syncs
                self._queue_verify(d)
            return True
        if service == "sync":
            return False
        if service == "nmt":
            if len(data) != 2:
                return False
            targets = self.nodes if data[1] == 0 else (
                (data[1],) if data[1] in self.drives else ())
            for n in targets:
                d = self.drives[n]
                d.foreign["nmt"] = d.foreign.get("nmt", 0) + 1
                d.foreign_cmd_tick = self._syncs
                # down until the drive's own heartbeat tells its NMT state
                d.nmt_pending = f"foreign NMT command 0x{data[0]:02X}"
                # another master changed a drive's state under us: the run fails on it
                self._problem(f"drive {n}: {d.nmt_pending} from another node")
            return False
        n = (fid & 0x7F) if service != "command" else next(
            (k for k, fc in self._rpdo.items() if fc.frame_id == fid), 0)
        if n not in self.drives:
            return False
        d = self.drives[n]
        d.foreign[service] = d.foreign.get(service, 0) + 1
        if service in ("command", "rpdo"):
            d.foreign_cmd_tick = self._syncs
        if (service == "sdo" and len(data) == 8 and data[0] & 0xE0 == 0x20
                and data[1:4] == b"\x40\x60\x00" and data[4] & 0x0F != 0x0F
                and d.disabled_by_other is None):
            # another node commands this drive's state machine (not enable operation): it
            # is not re-enabled behind its back
            d.disabled_by_other = (f"controlword 0x{data[4] | data[5] << 8:04X} written by "
                                   "another node over SDO")
            self._problem(f"drive {n}: {d.disabled_by_other}; not re-enabled")
        if (service == "sdo" and len(data) == 8 and data[0] & 0xE0 == 0x20
                and n in self._expected):
            # a write: read that object back first (then the whole configuration)
            idx, sub = data[1] | data[2] << 8, data[3]
            item = next((it for it in self._expected[n] if (it[0], it[1]) == (idx, sub)),
                        None)
            if item is not None and d.lane is not None and d.reboot_step is None:
                d.lane.push(SdoOp(False, idx, sub, done=self._check_value(d, item)),
                            first=True)
        if service in ("sdo", "rpdo"):
            self._queue_verify(d)  # what did it change? read the configuration back now
        return service == "command"

    def _warn(self, line: str) -> None:
        """A precaution taken (an escalation): logged once per text and kept in
        :attr:`warnings`; it does not fail the run."""
        if line not in self.warnings:
            self.warnings.append(line)
            log.warning("%s", line)

    def _problem(self, line: str) -> None:
        if line not in self.problems:
            self.problems.append(line)
            log.error("%s", line)

    def _drift(self, d: _Drive, what: str) -> None:
        """The drive's configuration is not what the boot wrote: down (its wheel's safe
        action) and, at once, a quick stop by SDO and a read of 0x6041 to confirm it (the
        PDO path may be what changed: a SYNC or RPDO moved, a foreign RPDO enabled)."""
        if d.drift is None:
            d.drift = what
            d.drifts += 1
            self._problem(f"drive {d.node}: configuration drift: {what}; quick stop by SDO")
            if d.lane is not None and d.reboot_step is None:
                self._read_state(d, self._syncs)
                d.lane.push(SdoOp(True, 0x6040, 0, CW_QUICK_STOP, 2), first=True)
                d.sdo_escalations += 1

    def _learn(self, d: _Drive, idx: int, sub: int, value: int) -> None:
        """A read-back of an RPDO COB-ID (0x14xx:1) or of 0x1005: the ids drive ``d`` obeys
        now; one that is not ours is watched (a frame there is foreign control)."""
        if not ((0x1400 <= idx <= 0x15FF and sub == 1) or (idx, sub) == (0x1005, 0)):
            return
        old = d.obeyed.pop(idx, None)
        if old is not None and old in self._obeyed:
            self._obeyed[old].discard(d.node)
            if not self._obeyed[old]:
                del self._obeyed[old]
                if old in self._static_foreign:
                    self.foreign_ids[old] = self._static_foreign[old]
                else:
                    self.foreign_ids.pop(old, None)
        if idx != 0x1005 and value & 0x80000000:
            return  # a disabled RPDO obeys nothing
        cob = value & 0x7FF
        ours = cob == self.sync_id if idx == 0x1005 else cob == self._rpdo[d.node].frame_id
        d.obeyed[idx] = cob
        if ours or cob in self.feedback_ids or cob in self.passive_ids:
            return  # (ours, or a drive's own frames: the drift says it)
        self._obeyed.setdefault(cob, set()).add(d.node)
        self.foreign_ids[cob] = "sync" if idx == 0x1005 else "rpdo"

    def tick_messages(self, tick: int, timestamp: float) -> list[can.Message]:
        out: list[can.Message] = []
        if tick % self._hb_every == 0:
            out.append(can.Message(timestamp=timestamp, arbitration_id=self._ctrl_hb.frame_id,
                                   is_extended_id=False, check=False,
                                   data=self._ctrl_hb.pack(nmt.OPERATIONAL)))
        if not self._expected:
            return out  # not booted (a loop without a boot: nothing to verify against)
        t = self._syncs
        for d in self.drives.values():
            out.extend(self._confirm(d, t))
            out.extend(self._reboot(d, t))
        if t % guard.VERIFY_EVERY == 0:
            self._periodic_verify()
        budget = guard.SDO_BUDGET
        for d in sorted(self.drives.values(), key=lambda d: d.lane.idle if d.lane else True):
            if budget <= 0:
                break
            lane = d.lane
            if lane is None:
                continue
            m = lane.pump(t)
            if m is not None:
                m.timestamp = timestamp
                out.append(m)
                budget -= 1
        return out

    def _safe_now(self, d: _Drive, t: int) -> bool:
        """Do the drive's own answers of this tick (TPDO, SDO read, heartbeat) show it is not
        applying torque (not OPERATION ENABLED, or STOPPED after our NMT stop)?"""
        if d.tpdo_tick == t and not d.bad_state and d.state is not State.OPERATION_ENABLED:
            return True
        if (d.sdo_state is not None and t - d.sdo_state_tick <= 1
                and d.sdo_state is not State.OPERATION_ENABLED):
            return True
        return d.we_stopped and d.nmt == nmt.STOPPED

    def _read_state(self, d: _Drive, t: int) -> None:
        def done(ok: bool, value: int | None, abort: int | None) -> None:
            if ok and value is not None:
                try:
                    d.sdo_state = state_of(value & 0xFFFF)
                except ValueError:
                    d.sdo_state = None
                d.sdo_state_tick = self._syncs
        if d.lane is not None:
            d.lane.push(SdoOp(False, 0x6041, 0, done=done), first=True)

    def _confirm(self, d: _Drive, t: int) -> list[can.Message]:
        """The safe action confirmed from the drive's answers; escalate where it is not."""
        if d.commanded_mode != MODE_HOLD:
            d.hold_ticks, d.silent_ticks, d.safe_confirmed = 0, 0, False
            d.hold_owed = 0
            return []
        if self._safe_now(d, t):
            if d.hold_ticks:
                d.confirm_ticks_max = max(d.confirm_ticks_max, d.hold_ticks)
            d.hold_ticks, d.silent_ticks, d.safe_confirmed = 0, 0, True
            return []
        fresh = d.tpdo_tick == t and d.evidence
        if fresh and d.state is State.OPERATION_ENABLED:
            d.safe_confirmed = False  # the drive says it is enabled again
        if d.safe_confirmed:
            return []  # confirmed in this episode, and nothing says otherwise since
        lane = d.lane
        # What the drive's answers show: a TPDO that answers a SYNC after the safe action took
        # effect still OPERATION ENABLED, or an NMT state in which it ignores PDOs (a foreign
        # NMT command seen, a heartbeat not OPERATIONAL). Without such an answer (stale: a
        # lost drive or a starved host) nothing is shown either way: a precaution, said.
        shown = (fresh and d.state is State.OPERATION_ENABLED) or d.nmt_pending is not None or (
            d.nmt is not None and d.nmt != nmt.OPERATIONAL and not d.we_stopped
            and d.reboot_step is None)  # (not our own re-boot's PRE-OPERATIONAL)
        if not shown:
            d.silent_ticks += 1
            if d.silent_ticks == guard.ESC_SILENT and lane is not None:
                d.sdo_escalations += 1
                self._warn(f"drive {d.node}: no answer shows the safe action for "
                           f"{d.silent_ticks} ticks: quick stop by SDO (a precaution)")
                lane.push(SdoOp(True, 0x6040, 0, CW_QUICK_STOP, 2), first=True)
            if d.silent_ticks > guard.ESC_SILENT and lane is not None and lane.idle:
                self._read_state(d, t)
            return []
        d.hold_ticks += 1
        h = d.hold_ticks
        out: list[can.Message] = []
        if h == guard.ESC_SDO and lane is not None:
            d.sdo_escalations += 1
            self._problem(f"drive {d.node}: safe action not taken by the drive after {h} "
                          "ticks (PDO path): quick stop by SDO")
            lane.push(SdoOp(True, 0x6040, 0, CW_QUICK_STOP, 2), first=True)
        if h > guard.ESC_SDO and lane is not None and lane.idle:
            self._read_state(d, t)
        if h == guard.ESC_NMT or (h > guard.ESC_NMT and (h - guard.ESC_NMT) % 20 == 0):
            d.nmt_escalations += 1
            d.we_stopped = True
            self._problem(f"drive {d.node}: safe action not taken after {h} ticks: "
                          "NMT stop (the drive applies 0x6007)")
            out.append(nmt_message(nmt.STOP, d.node))
        if h == guard.ESC_FAIL:
            d.failed += 1
            self._problem(f"drive {d.node}: safe action NOT confirmed by the drive within "
                          f"{h} ticks")
        return out

    # -- configuration read-back and re-boot ------------------------------------
    def _queue_verify(self, d: _Drive, nodes_all: bool = True) -> None:
        if d.verify_all or d.lane is None or d.node not in self._expected:
            return
        d.verify_all = True
        items = self._expected[d.node]
        for k, item in enumerate(items):
            d.lane.push(SdoOp(False, item[0], item[1],
                              done=self._check_value(d, item, last=k == len(items) - 1)))

    def _check_value(self, d: _Drive, item: tuple[int, int, int, int, str],
                     last: bool = False) -> Callable[[bool, int | None, int | None], None]:
        idx, sub, want, _, what = item

        def done(ok: bool, value: int | None, abort: int | None) -> None:
            if last:
                d.verify_all = False
            if d.reboot_step is not None:
                if ok and value is not None:
                    self._learn(d, idx, sub, value)  # (what it obeys after the re-boot)
                if not ok or value is None or _masked(idx, sub, value) != want:
                    d.reboot_ok = False
                    log.warning("drive %d: re-boot read-back 0x%04X:%d = %s (abort %s), "
                                "want %#x", d.node, idx, sub, value, abort, want)
                return
            if not ok or value is None:
                return  # no answer (a drive that is down); the next round reads it again
            self._learn(d, idx, sub, value)
            got = _masked(idx, sub, value)
            if got != want:
                self._drift(d, f"{what} 0x{idx:04X}:{sub} reads {got:#x}, the boot wrote "
                               f"{want:#x}")
        return done

    def _periodic_verify(self) -> None:
        """One read of the boot's configuration, round robin over the drives."""
        flat = [(n, item) for n in self.nodes if n in self._expected
                for item in self._expected[n]]
        if not flat:
            return
        n, item = flat[self._verify_at % len(flat)]
        d = self.drives[n]
        if d.lane is None or not d.lane.idle or d.reboot_step is not None:
            return
        self._verify_at += 1
        d.lane.push(SdoOp(False, item[0], item[1], done=self._check_value(d, item)))

    def _reboot(self, d: _Drive, t: int) -> list[can.Message]:
        """A bounded re-boot of a lost drive once its answers say it is healthy."""
        lane = d.lane
        if lane is None:
            return []
        if d.reboot_step is None:
            lost = d.nmt is not None and d.nmt != nmt.OPERATIONAL
            if not (d.drift or lost or d.bad_state) or self.hold_all:
                return []
            if d.reboot_budget < 1:
                if "budget" not in d.said:
                    d.said.add("budget")
                    self._problem(f"drive {d.node}: re-boot budget spent ({d.reboots} re-boots; "
                                  f"one back per {guard.REBOOT_REFILL_TICKS} ticks up): left "
                                  f"down ({d.drift or f'NMT state {d.nmt}'})")
                return []
            if (d.disabled_by_other or d.state in _FAULTY or d.emcy or d.nmt_pending
                    or d.hold_ticks or d.hb_claim is not None
                    or t - d.foreign_cmd_tick < guard.FOREIGN_HOLD_TICKS
                    or d.heartbeat_t is None or self._sync_t - d.heartbeat_t >
                    self.cfg.consumer_ms * 1e-3):
                return []
            d.reboot_step, d.reboot_start, d.reboot_ok = "preop", t, True
            d.reboots += 1
            d.reboot_budget -= 1
            cause = d.drift or (f"NMT state {d.nmt}" if lost else "no CiA 402 statusword")
            self._warn(f"drive {d.node}: re-boot {d.reboots} ({cause})")
            lane.clear()
            d.verify_all = False
        if t - d.reboot_start > guard.REBOOT_TICKS:
            d.reboot_step = None
            d.reboot_failures += 1
            self._problem(f"drive {d.node}: re-boot did not complete within "
                          f"{guard.REBOOT_TICKS} ticks")
            return []
        out: list[can.Message] = []
        if d.reboot_step == "preop":
            if d.nmt == nmt.STOPPED:
                if (t - d.reboot_start) % 20 == 0:
                    out.append(nmt_message(nmt.ENTER_PRE_OPERATIONAL, d.node))
                return out
            d.reboot_step = "config"
            for idx, sub, value, size in self._config_ops[d.node]:
                lane.push(SdoOp(True, idx, sub, value, size, done=self._reboot_write(d, idx, sub)))
            self._queue_verify(d)
            return out
        if d.reboot_step == "config" and lane.idle:
            if not d.reboot_ok:
                d.reboot_step = None
                d.reboot_failures += 1
                self._problem(f"drive {d.node}: re-boot {d.reboots}: configuration not "
                              "accepted or not read back")
                return out
            d.reboot_step = None
            d.drift = None
            d.we_stopped = False
            d.nmt_pending = "re-boot: NMT start"
            d.tpdo_tick = t
            out.append(nmt_message(nmt.START, d.node))
            log.warning("drive %d: re-booted (configuration written and read back); NMT start",
                        d.node)
        return out

    def _reboot_write(self, d: _Drive, idx: int, sub: int
                      ) -> Callable[[bool, int | None, int | None], None]:
        def done(ok: bool, value: int | None, abort: int | None) -> None:
            if not ok:
                d.reboot_ok = False
                log.warning("drive %d: re-boot write 0x%04X:%d failed (abort %s)", d.node,
                            idx, sub, None if abort is None else f"0x{abort:08X}")
        return done

    def set_expected(self, n: int, scale: TorqueScale, rated_raw: int,
                     disable_option: int | None = None) -> None:
        """What the boot wrote to drive ``n`` (verified in the loop, rewritten by a re-boot),
        with what it read and left as found: 0x6076 and 0x605C (None: not read)."""
        writes = config_writes(self.cfg, self.period, n, scale)
        pdo = pdo_config(n)
        self._config_ops[n] = [(i, s, v, sz) for i, s, v, sz, _ in writes] + pdo
        found = [(0x6076, 0, rated_raw, 4, "motor rated torque")]
        if disable_option is not None:
            found.append((0x605C, 0, disable_option & 0xFFFF, 2,
                          "disable operation option code"))
        self._expected[n] = [w for w in writes if (w[0], w[1]) != (0x6071, 0)] + found + (
            pdo_expected(n))

    def drives_down(self, timestamp: float) -> list[DriveDown]:
        out = []
        lost = self.cfg.consumer_ms * 1e-3 + 1e-9  # (tick times are float sums)
        t = self._syncs
        for n, d in self.drives.items():
            if d.heartbeat_t is None:
                d.heartbeat_t = timestamp  # the consumer time runs from the first tick
            if (d.hb_claim is not None and t - d.hb_claim > 2
                    and d.tpdo_tick <= d.hb_claim + 1):
                d.hb_claim = None  # no TPDO since: the heartbeat told the truth
            why = None
            kind = ""  # "lost": a problem once it lasts LOST_TICKS
            if timestamp - d.heartbeat_t > lost:
                why, kind = f"no heartbeat for {timestamp - d.heartbeat_t:.2f} s", "lost"
            elif d.disabled_by_other:
                why = d.disabled_by_other
            elif d.bad_state:
                why = "statusword matches no CiA 402 state"
            elif d.state in _FAULTY or d.emcy:
                why = f"fault {error_text(d.emcy)}" if d.emcy else f"{d.state.name}"
                kind = "lost"
            elif d.nmt_pending:
                why = d.nmt_pending
            elif d.reboot_step is not None:
                why = "re-booting"
            elif d.drift:
                why = f"configuration drift: {d.drift}"
            elif d.nmt is not None and d.nmt != nmt.OPERATIONAL:
                why = f"NMT state {d.nmt}, not OPERATIONAL"
                kind = "lost" if d.hb_claim is None or t - d.hb_claim > 2 else ""
            elif self._expected and t - d.tpdo_tick > 3:
                why = f"no TPDO for {t - d.tpdo_tick} ticks"
            elif d.state not in _ENABLED:
                why = f"{d.state.name}, enabling"
            if why is None:
                d.down_since = None
                d.healthy_ticks += 1
                if (d.healthy_ticks >= guard.REBOOT_REFILL_TICKS
                        and d.reboot_budget < guard.REBOOTS_MAX):
                    d.reboot_budget += 1  # a healthy period gives a re-boot back
                    d.healthy_ticks = 0
                continue
            d.healthy_ticks = 0
            d.down_ticks += 1
            if d.down_since is None:
                d.down_since = t
            if kind == "lost" and t - d.down_since + 1 >= LOST_TICKS and n in self._expected:
                key = "lost:" + why.split(" for ")[0]
                if key not in d.said:
                    d.said.add(key)
                    self._problem(f"drive {n} lost: {why}; its wheel in its safe action")
            out.append(DriveDown(n, why))
        return out

    def report(self) -> dict[str, object]:
        """Per drive: foreign frames by service, escalations, confirmations, drift, re-boots,
        down ticks, unknown statuswords, forged-EMCY suspicions; and the problems."""
        per = {}
        for n, d in self.drives.items():
            per[str(n)] = {
                "foreign": dict(d.foreign), "sdo_escalations": d.sdo_escalations,
                "nmt_escalations": d.nmt_escalations, "safe_action_failed": d.failed,
                "confirm_ticks_max": d.confirm_ticks_max, "drifts": d.drifts,
                "drift": d.drift, "reboots": d.reboots, "reboot_failures": d.reboot_failures,
                "down_ticks": d.down_ticks, "unknown_statuswords": d.unknown_sw,
                "emcy_unconfirmed": d.emcy_unconfirmed,
                "forged_heartbeats": d.hb_forged, "reboot_budget": d.reboot_budget,
                "obeys": {f"0x{i:04X}": f"0x{c:03X}" for i, c in sorted(d.obeyed.items())},
                "disabled_by_other": d.disabled_by_other,
                "sdo_timeouts": d.lane.timeouts if d.lane else 0,
                "sdo_aborts": d.lane.aborts if d.lane else 0,
            }
        downs = [f"drive {n}: down for {d.down_ticks} ticks (its wheel in its safe action)"
                 for n, d in self.drives.items() if d.down_ticks]
        return {"drives": per, "problems": list(self.problems),
                "warnings": list(self.warnings) + downs}

    def release_messages(self) -> list[can.Message]:
        """Shutdown, after the disable: stop the drives' heartbeat consumers (0x1016:1 = 0),
        so our last heartbeat latches no 0x8130 in them."""
        return [guard.sdo_download(n, 0x1016, 1, 0, 4) for n in self.nodes]

    def released(self, msg: can.Message) -> int | None:
        """The drive whose SDO answer confirms :meth:`release_messages`' write, else None."""
        n = self._sdo_node.get(msg.arbitration_id)
        d = bytes(msg.data)
        if n is not None and len(d) == 8 and d[0] == 0x60 and d[1:4] == b"\x16\x10\x01":
            return n
        return None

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


#: plausible motor rated torque 0x6076 in Nm (EPOS4 motors: tens of mNm to a few Nm)
RATED_TORQUE_NM = (0.005, 20.0)
MODE_MIN, MODE_MAX = -128, 127  # 0x6060 is int8 (and CiA 402 modes are -128..10)


def max_per_mille(cfg: DrivesConfig, scale: TorqueScale) -> int:
    """0x6072 for ``cfg.max_torque`` [Nm at the wheel]; ValueError if not plausible."""
    pm = abs(scale.to_per_mille(cfg.max_torque))
    if not 1 <= pm <= 10_000:  # at most 10x the rated torque, and never 0
        raise ValueError(f"max_torque {cfg.max_torque:g} Nm at the wheel is {pm} per mille of "
                         f"the rated torque {scale.rated_torque:g} Nm: not plausible "
                         "(check 0x6076 and [drives] rated_torque_unit, gear_ratio)")
    return pm


def config_writes(cfg: DrivesConfig, period: float, n: int,
                  scale: TorqueScale) -> list[tuple[int, int, int, int, str]]:
    """What the boot writes to drive ``n`` besides the PDOs: (index, sub, value, bytes, what)."""
    return [
        (0x6060, 0, MODE_CST, 1, "modes of operation"),
        (0x6071, 0, 0, 2, "target torque"),
        (0x6072, 0, max_per_mille(cfg, scale), 2, "max torque"),
        (0x1019, 0, SYNC_OVERFLOW, 1, "SYNC counter overflow"),
        (0x1006, 0, round(period * 1e6), 4, "communication cycle period"),
        (0x1017, 0, cfg.heartbeat_ms, 2, "producer heartbeat time"),
        (0x1016, 1, (cfg.controller_id << 16) | cfg.consumer_ms, 4, "consumer heartbeat time"),
        (0x605A, 0, QUICK_STOP_STAY, 2, "quick stop option code"),
        (0x6007, 0, ABORT_QUICK_STOP, 2, "abort connection option code"),
        (0x1005, 0, SYNC_COB_ID, 4, "COB-ID SYNC"),
        (0x1014, 0, 0x080 + n, 4, "COB-ID EMCY"),
    ]


#: every PDO of an EPOS4 (4 TPDOs, 4 RPDOs): (communication object, predefined COB-ID base,
#: mapping); the unused ones (TPDO2-4, RPDO2-4) disabled and their maps cleared at boot, so
#: nothing but RPDO1 (ours) can command the drive, and all of them read back in the loop
_PDOS = ((0x1800, 0x180, (0x60410010, 0x60640020)), (0x1801, 0x280, ()),
         (0x1802, 0x380, ()), (0x1803, 0x480, ()),
         (0x1400, 0x200, (0x60400010, 0x60710010)), (0x1401, 0x300, ()),
         (0x1402, 0x400, ()), (0x1403, 0x500, ()))
#: the (PDO map, number) pairs of :data:`_PDOS` for canopen's ``RemoteNode.tpdo``/``rpdo``
PDO_NUMBERS = tuple(("tpdo" if comm >= 0x1800 else "rpdo", (comm & 0xFF) + 1)
                    for comm, _, _ in _PDOS)
SYNC_COB_ID = 0x080  # 0x1005: the SYNC the drives listen to (ours)


def pdo_config(n: int) -> list[tuple[int, int, int, int]]:
    """The SDO writes that map drive ``n``'s PDOs as the boot does (CiA 301 order: disable,
    clear the map, entries, count, transmission type 1, enable the used ones):
    (index, sub, value, bytes)."""
    out = []
    for comm, base, entries in _PDOS:
        cob = base + n
        out += [(comm, 1, cob | 0x80000000, 4), (comm + 0x200, 0, 0, 1)]
        out += [(comm + 0x200, k + 1, e, 4) for k, e in enumerate(entries)]
        if entries:
            out.append((comm + 0x200, 0, len(entries), 1))
        out.append((comm, 2, 1, 1))
        if entries:
            out.append((comm, 1, cob, 4))
    return out


def pdo_expected(n: int) -> list[tuple[int, int, int, int, str]]:
    """What reading drive ``n``'s PDO configuration back must give: every PDO's COB-ID
    (valid or not), transmission type, number of entries and the used entries."""
    out: list[tuple[int, int, int, int, str]] = []
    for comm, base, entries in _PDOS:
        kind = "TPDO" if comm >= 0x1800 else "RPDO"
        num = (comm & 0xFF) + 1
        if entries:
            out.append((comm, 1, base + n, 4, f"{kind}{num} COB-ID"))
        else:
            out.append((comm, 1, 0x80000000 + base + n, 4, f"{kind}{num} COB-ID (disabled)"))
        out += [(comm, 2, 1, 1, f"{kind}{num} transmission type"),
                (comm + 0x200, 0, len(entries), 1, f"{kind}{num} entries")]
        out += [(comm + 0x200, k + 1, e, 4, f"{kind}{num} entry {k + 1}")
                for k, e in enumerate(entries)]
    return out


#: times a boot step is tried again after an SDO answer that did not fit
BOOT_SDO_RETRIES = 3
#: SDO aborts another client on the channel can cause (toggle, command specifier, timeout)
_RETRY_ABORTS = (0x05030000, 0x05040001, 0x05040000)
_T = TypeVar("_T")


def _masked(idx: int, sub: int, value: int) -> int:
    """A read-back value as compared (bit 30 of a PDO COB-ID, RTR allowed, is the drive's)."""
    if sub == 1 and (0x1400 <= idx <= 0x15FF or 0x1800 <= idx <= 0x19FF):
        return value & 0xBFFFFFFF
    return value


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
        self._filters: dict[int, guard.SdoAnswerFilter] = {}

    def _retry(self, n: int, step: Callable[[], _T]) -> _T:
        """``step`` (idempotent SDO writes and reads of drive ``n``), again up to
        :data:`BOOT_SDO_RETRIES` times when an answer does not fit (another SDO client on the
        drive's channel: a mismatched answer, a toggle or command-specifier abort)."""
        import canopen

        for attempt in range(BOOT_SDO_RETRIES + 1):
            try:
                return step()
            except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
                code = getattr(exc, "code", None)
                silent = "No SDO response" in str(exc)  # a drive gone: not a mismatch
                if attempt == BOOT_SDO_RETRIES or silent or (code is not None
                                                             and code not in _RETRY_ABORTS):
                    raise
                self.info[n]["sdo_retries"] = self.info[n].get("sdo_retries", 0) + 1
                log.warning("cia402 boot: drive node %d: %s; again (%d of %d)", n, exc,
                            attempt + 1, BOOT_SDO_RETRIES)
        raise AssertionError("unreachable")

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
                self._filters[n] = guard.SdoAnswerFilter(rn.sdo)  # before it subscribes
                net.add_node(rn)
                remote[n] = rn
                self._retry(n, functools.partial(self._configure, n, rn))
            # (OPERATIONAL is checked by the loop: a drive whose heartbeat says otherwise,
            # or that sends no TPDO, is down and gets its wheel's safe action)
            net.send_message(0x000, bytes([nmt.START, 0]))
            for n in self.nodes:
                enabled.append(remote[n])
                self.info[n]["state"] = self._retry(
                    n, functools.partial(self._enable, n, remote[n])).name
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
            for n, f in self._filters.items():  # counted as foreign, with their service
                self.info[n]["foreign_sdo"] = f.foreign
                if f.foreign:
                    fd = self.p.drives[n].foreign
                    fd["sdo"] = fd.get("sdo", 0) + f.foreign
                    log.warning("cia402 boot: drive node %d: %d foreign SDO frames ignored",
                                n, f.foreign)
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
        rated_nm = rated_raw * c.rated_torque_unit
        lo, hi = RATED_TORQUE_NM
        if not lo <= rated_nm <= hi:
            raise BootError(f"drive node {n}: motor rated torque 0x6076 = {rated_raw} "
                            f"({rated_nm:.3g} Nm with rated_torque_unit "
                            f"{c.rated_torque_unit:g}) is not plausible ({lo:g}..{hi:g} Nm); "
                            "no drive was enabled")
        scale = TorqueScale(rated_nm, c.gear_ratio, c.efficiency)
        try:
            writes = config_writes(c, self.p.period, n, scale)
        except ValueError as exc:
            raise BootError(f"drive node {n}: {exc}; no drive was enabled") from None
        self.p.drives[n].scale = scale
        info["rated_torque_nm"] = scale.rated_torque
        for idx, sub, value, _, _ in writes:
            self._sdo(rn, idx, sub).raw = value
        # every PDO with canopen's maps (disable, map, transmission type 1, enable the used
        # ones): TPDO1 statusword + position, RPDO1 controlword + target torque, the others
        # disabled with empty maps
        for (kind, num), (_, cob, entries) in zip(PDO_NUMBERS, _PDOS, strict=True):
            pdo_map = getattr(rn, kind)[num]
            pdo_map.clear()
            for e in entries:
                pdo_map.add_variable(e >> 16, (e >> 8) & 0xFF)
            pdo_map.cob_id, pdo_map.trans_type, pdo_map.enabled = cob + n, 1, bool(entries)
            pdo_map.save()
        disable_option = int(rn.sdo[0x605C].raw)  # (not written: read back as found)
        checked = {}
        for idx, sub, value, _, what in writes + pdo_expected(n):
            got = _masked(idx, sub, int(self._sdo(rn, idx, sub).raw))
            if got != value:
                raise BootError(f"drive node {n}: {what} 0x{idx:04X}:{sub} read back "
                                f"{got:#x}, wrote {value:#x}; no drive was enabled")
            checked[f"0x{idx:04X}:{sub}"] = got
        self.p.set_expected(n, scale, rated_raw, disable_option)
        self.p.drives[n].max_pm = writes[2][2]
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
