"""Shutdown: the steps, the confirmation, the release of the drives' guard on us."""

from __future__ import annotations

import can

from stickslip_fw.profiles.cia402 import guard
from stickslip_fw.profiles.cia402.state import ProfileState
from stickslip_fw.wire.frames import MODE_HOLD


class Stop(ProfileState):
    """How the loop ends with cia402 drives."""

    #: quick stop (the drive brakes to a stand and holds), then disable (brake), twice to
    #: let the last statusword confirm it
    shutdown_steps: tuple[tuple[bool, int], ...] = (
        (True, MODE_HOLD), (False, MODE_HOLD), (False, MODE_HOLD))
    #: a drive not confirmed disabled by its statusword is a fault of the run
    confirms_shutdown: bool = True

    @property
    def consumer_timeout(self) -> float | None:
        """[s] the drives' heartbeat consumer time 0x1016 (``[drives] consumer_ms``)."""
        return self.cfg.consumer_ms * 1e-3

    def release_messages(self) -> list[can.Message]:
        """Shutdown, after the disable: stop the drives' heartbeat consumers (0x1016:1 = 0),
        so our last heartbeat latches no 0x8130 in them."""
        self.end_handover()  # (a loop that never ticked)
        return [guard.sdo_download(n, 0x1016, 1, 0, 4) for n in self.nodes]

    def released(self, msg: can.Message) -> int | None:
        """The drive whose SDO answer confirms :meth:`release_messages`' write, else None."""
        n = self._sdo_node.get(msg.arbitration_id)
        d = bytes(msg.data)
        if n is not None and len(d) == 8 and d[0] == 0x60 and d[1:4] == b"\x16\x10\x01":
            return n
        return None

