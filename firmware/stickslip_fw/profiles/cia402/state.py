"""What the cia402 master knows of each drive, and the state every service of the
profile shares (:class:`ProfileState`)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from stickslip_fw.core.params import DEFAULT_PERIOD
from stickslip_fw.profiles.cia402 import guard
from stickslip_fw.profiles.cia402.guard import SdoLane
from stickslip_fw.profiles.cia402.objects import default_torque_scale
from stickslip_fw.wire import nmt
from stickslip_fw.wire.codec import Codec
from stickslip_fw.wire.ds402 import (
    State,
    TorqueScale,
)
from stickslip_fw.wire.frames import MODE_TORQUE

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig

log = logging.getLogger(__name__)

TIME_BITS = 20  # the node's encoder tracker wants a 20-bit microsecond sample clock
_ENABLED = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
_NO_PDOS = (nmt.STOPPED, nmt.PRE_OPERATIONAL, nmt.INITIALISING)  # NMT states without PDOs
#: [ticks] a drive down this long for a lost heartbeat, an NMT state or a fault is reported
#: lost (a problem); shorter: its down ticks are in the warnings
LOST_TICKS = 3
_FAULTY = (State.FAULT, State.FAULT_REACTION_ACTIVE)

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


class ProfileState:
    """The profile's state and its report lines (the base of every service)."""

    def __init__(self, codec: Codec, drives: DrivesConfig,
                 period: float = DEFAULT_PERIOD) -> None:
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
        #: the boot's handover heartbeat (a python-can cyclic task) until the loop's first tick
        self.handover: Any = None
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

    def end_handover(self) -> None:
        """Stop the boot's handover heartbeat (the loop sends ours from now on)."""
        task, self.handover = self.handover, None
        if task is not None:
            task.stop()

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

