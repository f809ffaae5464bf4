"""The drive emulator node: puts a plant and one DriveModel per node id on the bus.

It owns one :class:`~stickslip_sim.plant.Plant` behind all its drives (a
:class:`~stickslip_sim.drive.DriveBank`): per plant step every drive gives its torque from its
wheel's angle and speed, then the plant steps once with all of them.
It plays the six Maxon drives of the DBC: answers each SYNC with one
DRIVE_FEEDBACK frame per drive (the encoder sampled at SYNC, the drive's own
timestamp, status, the SYNC counter echoed), takes DRIVE_COMMAND frames as the
pending command (applied at the next SYNC by the DriveModel), and sends
heartbeats. Only a decodable, finite torque command addressed to a drive feeds
that drive's command watchdog; anything else is counted and dropped.
No clock and no bus inside: time and messages are passed in.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

import can
from stickslip_fw.shell.codec import CodecError
from stickslip_fw.shell.drive_status import STATUS_TIMEOUT
from stickslip_fw.shell.frames import CanAdapter, Heartbeat
from stickslip_fw.shell.screen import screen_frame

from .drive import DriveBank, DriveModel
from .plant import Plant

log = logging.getLogger(__name__)

HB_OPERATIONAL = 5
HB_TIMEOUT_HOLD = 128


class DriveEmulatorNode:
    """Drive side of the SYNC protocol for a set of DriveModels in front of one plant."""

    def __init__(
        self,
        plant: Plant,
        drives: Mapping[int, DriveModel],
        adapter: CanAdapter | None = None,
        heartbeat_period: float = 0.1,
    ) -> None:
        self.adapter = adapter if adapter is not None else CanAdapter()
        for n in drives:
            if n not in self.adapter.feedback:
                raise ValueError(f"drives: node {n} has no frames in the DBC")
        self.bank = DriveBank(plant, drives)
        self.plant = plant
        self.drives = self.bank.drives
        self.heartbeat_period = heartbeat_period
        self._next_hb = 0.0
        self.syncs = 0
        self.commands = 0
        self.dropped = 0
        self.frames_sent = 0
        self._sync_id = self.adapter.sync.frame_id
        self._cmd_ids = {fc.frame_id: n for n, fc in self.adapter.command.items()
                         if n in self.drives}

    def handle(self, msg: can.Message, t: float) -> list[can.Message]:
        """Take one received message at time ``t`` [s]; return frames to send."""
        fid = msg.arbitration_id
        if fid == self._sync_id:
            if screen_frame(msg) is not None:
                self.dropped += 1
                return []
            try:
                (counter,) = self.adapter.sync.unpack(msg.data)
            except CodecError:
                self.dropped += 1
                return []
            return self.on_sync(counter, t)
        node = self._cmd_ids.get(fid)
        if node is None:
            return []  # not for us (other traffic on the bus)
        if screen_frame(msg) is not None:
            self.dropped += 1
            return []
        try:
            torque, enable, mode, _counter = self.adapter.command[node].unpack(msg.data)
        except CodecError as exc:
            self.dropped += 1
            log.debug("drive %d: dropped command: %s", node, exc)
            return []
        if not math.isfinite(torque) or not self.bank.command(node, torque, bool(enable), mode):
            self.dropped += 1
            return []
        self.commands += 1
        return []

    def on_sync(self, counter: int, t: float) -> list[can.Message]:
        """Sample every drive at SYNC (applying its pending command); feedback frames.

        The plant is first brought to the step boundary nearest ``t`` [s].
        """
        self.syncs += 1
        out = []
        fb = self.adapter.feedback
        for n, (count, ts, status) in self.bank.sync(t).items():
            fc = fb[n]
            out.append(can.Message(
                timestamp=t, arbitration_id=fc.frame_id, is_extended_id=False, check=False,
                data=fc.pack(count, ts, status, counter),
            ))
        self.frames_sent += len(out)
        return out

    def heartbeats(self, t: float) -> list[can.Message]:
        """Heartbeat frames if one is due at time ``t`` [s], else []."""
        if t + 1e-9 < self._next_hb:
            return []
        self._next_hb = t + self.heartbeat_period
        out = []
        for n, d in self.drives.items():
            state = HB_TIMEOUT_HOLD if d.status() & STATUS_TIMEOUT else HB_OPERATIONAL
            out.append(self.adapter.to_message(Heartbeat(n, state), t))
        self.frames_sent += len(out)
        return out

    def step(self, n: int = 1) -> None:
        """``n`` plant steps: per step every drive's torque, then one ``plant.step``."""
        self.bank.step(n)

    def advance(self, duration: float) -> None:
        """Step the plant for ``duration`` [s] (whole plant steps) under the drives."""
        self.bank.advance(duration)

    def advance_to(self, t: float) -> None:
        """Step the plant to the step boundary nearest ``t`` [s]."""
        self.bank.advance_to(t)
