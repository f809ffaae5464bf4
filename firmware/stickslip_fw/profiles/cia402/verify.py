"""The configuration read back in the loop and the bounded re-boot of a lost drive."""

from __future__ import annotations

import logging
from collections.abc import Callable

import can

from stickslip_fw.profiles.cia402 import guard
from stickslip_fw.profiles.cia402.guard import SdoOp, nmt_message
from stickslip_fw.profiles.cia402.objects import _masked, config_writes, pdo_config, pdo_expected
from stickslip_fw.profiles.cia402.state import _FAULTY, ProfileState, _Drive
from stickslip_fw.wire import nmt
from stickslip_fw.wire.ds402 import (
    CW_QUICK_STOP,
    TorqueScale,
    state_of,
)

log = logging.getLogger(__name__)

class Verify(ProfileState):
    """Read-back of the boot's configuration, drift, re-boot."""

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

