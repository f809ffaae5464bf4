"""The drive emulator node: puts a plant and one DriveModel per node id on the bus.

It owns one :class:`~stickslip_sim.plants.base.Plant` behind all its drives (a
:class:`~stickslip_sim.drives.model.DriveBank`): per plant step every drive gives its torque
from its wheel's angle and speed, then the plant steps once with all of them.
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
from stickslip_fw.wire.codec import CodecError
from stickslip_fw.wire.drive_status import STATUS_TIMEOUT
from stickslip_fw.wire.frames import CanAdapter, Heartbeat
from stickslip_fw.wire.screen import screen_frame

from stickslip_sim.drives.model import DriveBank, DriveFeedback, DriveModel
from stickslip_sim.plants.base import Plant

log = logging.getLogger(__name__)

HB_OPERATIONAL = 5
HB_TIMEOUT_HOLD = 128
HB_PRE_OPERATIONAL = 127  # DBC drive_state: waiting for the controller's first SYNC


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
        self._next_pre_hb = 0.0
        #: not used: a native drive samples on the plant step and reports that step's time
        #: itself (``sample_time``); there for the :class:`~stickslip_sim.drives.protocol.DriveNode`
        self.sample_lead = 0.0
        self.syncs = 0
        self.commands = 0
        self.dropped = 0
        self.frames_sent = 0
        self._sync_id = self.adapter.sync.frame_id
        self._cmd_ids = {fc.frame_id: n for n, fc in self.adapter.command.items()
                         if n in self.drives}

    # -- the DriveNode seam (stickslip_sim.drives.protocol) ------------------------------------

    def power_on(self, t: float) -> list[can.Message]:
        """Nothing to boot: the drives take commands from the first SYNC on."""
        return []

    def idle(self, t: float) -> tuple[list[can.Message], float]:
        """Before the first SYNC: PRE_OPERATIONAL heartbeats every ``heartbeat_period``."""
        out: list[can.Message] = []
        if t + 1e-9 >= self._next_pre_hb:
            out = [self.adapter.to_message(Heartbeat(n, HB_PRE_OPERATIONAL))
                   for n in self.drives]
            self._next_pre_hb += self.heartbeat_period
        return out, self._next_pre_hb

    def start_plant(self, offset: float) -> None:
        """Nothing to do: the drives' clock is the plant's, from the first SYNC."""

    def time_at(self, plant_t: float) -> float:
        """The plant time itself (the drives' clock starts with the plant)."""
        return plant_t

    def is_sync(self, msg: can.Message) -> bool:
        """A SYNC of the DBC's id and length that passes the frame screen."""
        return (msg.arbitration_id == self._sync_id and len(msg.data) == self.adapter.sync.length
                and screen_frame(msg) is None)

    def feedback_ids(self, node: int) -> tuple[int, ...]:
        """Drive ``node``'s DRIVE_FEEDBACK id."""
        return (self.adapter.feedback[node].frame_id,)

    def plant_truth(self) -> list[can.Message]:
        """PLANT_TRUTH of every drive the DBC has one for (simulation only, for bus logs)."""
        ad, plant = self.adapter, self.plant
        out = []
        for n in self.drives:
            if n in ad.truth:
                s = plant.truth(n)
                out.append(ad.truth_message(n, s.slip_velocity, s.slip_distance, s.contact_work))
        return out

    def counters(self) -> dict[str, int]:
        """None besides the common ones."""
        return {}

    def drive_report(self, node: int) -> dict[str, object]:
        """None: the drive's state is in its status bits."""
        return {}

    # -- frames --------------------------------------------------------------------------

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
        self.take_command(node, torque, bool(enable), mode)
        return []

    def take_command(self, node: int, torque: float, enable: bool, mode: int,
                     t: float | None = None) -> bool:
        """A decoded command for drive ``node``, received now (``t``: the plant time now, if
        the caller has it): pending (applied at the next SYNC) if valid, else counted as
        dropped. The frame's content, without the frame (the core-only lockstep path's way
        in, with the torque quantised as the frame carries it)."""
        if not math.isfinite(torque) or not self.bank.command(node, torque, enable, mode, t):
            self.dropped += 1
            return False
        self.commands += 1
        return True

    def sync_values(self, t: float) -> dict[int, DriveFeedback]:
        """Sample every drive at SYNC (applying its pending command): what each answers.

        The plant is first brought to the step boundary nearest ``t`` [s]. :meth:`on_sync`
        without the frames (the core-only lockstep path's way out).
        """
        self.syncs += 1
        return self.bank.sync(t)

    def on_sync(self, counter: int, t: float) -> list[can.Message]:
        """Sample every drive at SYNC (applying its pending command); feedback frames.

        The plant is first brought to the step boundary nearest ``t`` [s].
        """
        out = []
        fb = self.adapter.feedback
        for n, (count, ts, status) in self.sync_values(t).items():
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
