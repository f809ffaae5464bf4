"""Supervision: heartbeats, EMCY, foreign frames, the safe action confirmed and
escalated, drives down, the report."""

from __future__ import annotations

import can

from stickslip_fw.profiles.base import DriveDown
from stickslip_fw.profiles.cia402 import guard
from stickslip_fw.profiles.cia402.guard import SdoOp, nmt_message
from stickslip_fw.profiles.cia402.state import _ENABLED, _FAULTY, _NO_PDOS, LOST_TICKS, _Drive
from stickslip_fw.profiles.cia402.verify import Verify
from stickslip_fw.wire import nmt
from stickslip_fw.wire.codec import CodecError
from stickslip_fw.wire.ds402 import (
    CW_QUICK_STOP,
    State,
)
from stickslip_fw.wire.emcy import error_text  # shared with the bring-up tools
from stickslip_fw.wire.frames import MODE_HOLD


class Supervision(Verify):
    """The drives' other frames and what they say of each drive."""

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

    def _safe_now(self, d: _Drive, t: int) -> bool:
        """Do the drive's own answers of this tick (TPDO, SDO read, heartbeat) show it is not
        applying torque (not OPERATION ENABLED, or STOPPED after our NMT stop)?"""
        if d.tpdo_tick == t and not d.bad_state and d.state is not State.OPERATION_ENABLED:
            return True
        if (d.sdo_state is not None and t - d.sdo_state_tick <= 1
                and d.sdo_state is not State.OPERATION_ENABLED):
            return True
        return d.we_stopped and d.nmt == nmt.STOPPED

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

