"""The cyclic frames: SYNC out, TPDO1 (statusword, position) in, RPDO1 (controlword,
target torque) out."""

from __future__ import annotations

import logging
import math

import can

from stickslip_fw.profiles.cia402 import guard
from stickslip_fw.profiles.cia402.objects import SYNC_OVERFLOW
from stickslip_fw.profiles.cia402.state import _ENABLED, _FAULTY, TIME_BITS
from stickslip_fw.profiles.cia402.supervision import Supervision
from stickslip_fw.wire import nmt
from stickslip_fw.wire.codec import CodecError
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
    SW_DRIVE_FOLLOWS,
    SW_INTERNAL_LIMIT,
    SW_WARNING,
    State,
    controlword_towards,
    state_of,
)
from stickslip_fw.wire.emcy import error_text  # shared with the bring-up tools
from stickslip_fw.wire.frames import MODE_HOLD, MODE_TORQUE, Feedback, FrameError

log = logging.getLogger(__name__)

class Cyclic(Supervision):
    """SYNC, feedback and commands."""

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

