"""The cia402 profile: its services composed."""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from stickslip_fw.profiles.base import BootReport
from stickslip_fw.profiles.cia402 import guard
from stickslip_fw.profiles.cia402.boot import Cia402Boot
from stickslip_fw.profiles.cia402.pdo import Cyclic
from stickslip_fw.profiles.cia402.stop import Stop
from stickslip_fw.wire import nmt


class Cia402Profile(Cyclic, Stop):
    """The cia402 drive profile (see :mod:`stickslip_fw.profiles.cia402`)."""

    name: str = "cia402"

    def tick_messages(self, tick: int, timestamp: float) -> list[can.Message]:
        out: list[can.Message] = []
        if self.handover is not None:
            self.end_handover()  # our heartbeat from the loop on (tick 0 sends one)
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

    # -- boot ---------------------------------------------------------------------
    def boot(self, bus: can.BusABC, nodes: tuple[int, ...], *,
             clock: Callable[[], float] = time.monotonic,
             sleep: Callable[[float], None] = time.sleep) -> BootReport:
        """NMT reset, configure by SDO with read-back, NMT start, enable (see module doc)."""
        return Cia402Boot(self, bus, nodes, clock, sleep).run()

