"""Frame intake: every received frame screened, routed and judged (feedback into its wheel's
slot for the current SYNC; drive frames to the profile; foreign controller frames, junk and
tuning requests counted or answered). Never raises."""

from __future__ import annotations

from collections.abc import Mapping

import can

from stickslip_fw.node.channel import WheelChannel
from stickslip_fw.node.rejects import Rejects
from stickslip_fw.node.supervision import Supervisor
from stickslip_fw.node.tuning import TuningService
from stickslip_fw.profiles.base import DriveProfile
from stickslip_fw.wire.frames import CanAdapter, Feedback, FrameError, TuneRequest
from stickslip_fw.wire.screen import BAD_ID, ERROR_FRAME, EXTENDED_ID, REMOTE_FRAME, screen_frame

__all__ = ["FrameIntake"]


class FrameIntake:
    """Routes received frames for one node; :meth:`open` / :meth:`close` bound the collect
    phase of a tick."""

    def __init__(self, profile: DriveProfile, adapter: CanAdapter,
                 wheels: Mapping[int, WheelChannel], rejects: Rejects, supervisor: Supervisor,
                 tuning: TuningService) -> None:
        self.profile = profile
        self.adapter = adapter
        self._wheels = wheels
        self._reject = rejects
        self._log = rejects.log
        self._sup = supervisor
        self._tuning = tuning
        pr = profile
        a = adapter
        self._sync_id = pr.sync_id
        self.feedback_ids = {fid: n for fid, n in pr.feedback_ids.items() if n in wheels}
        self._cmd_ids = set(pr.command_ids)
        #: drive ids only this controller addresses (NMT, SDO requests, RPDOs): id -> service
        #: (the profile's own mapping, read live: it grows with what the drives obey)
        self._foreign_ids = pr.foreign_ids
        # Frames only a controller sends: from anyone else they mean a second controller.
        self._ctrl_ids = {fc.frame_id for fc in a.telemetry.values()} | {
            fc.frame_id for fc in a.friction.values()} | {
            a.status.frame_id, a.rejects.frame_id, a.tune_resp.frame_id}
        # Drive frames the profile reads besides feedback (heartbeats, emergencies).
        self._passive_ids = set(pr.passive_ids)
        # Frames this node does not consume: other drives' feedback, and the emulator's
        # simulation-only PLANT_TRUTH (a HIL rig's, for figures from its bus log).
        self._ignore_ids = (set(pr.feedback_ids) - set(self.feedback_ids)) | {
            fc.frame_id for fc in a.truth.values()}
        self.drive_events = 0  # drive frames (emergencies) the profile reported
        self.collecting = False
        self.counter = 0  # SYNC counter of the current tick
        self.tick = -1
        #: wall-clock time [s] the current SYNC was sent: feedback with an earlier receive
        #: timestamp was sent before the SYNC and answers nothing
        self.not_before: float | None = None

    def open(self, tick: int, counter: int, not_before: float | None) -> None:
        """The collect phase of tick ``tick`` (SYNC ``counter``, sent at ``not_before``)."""
        self.tick = tick
        self.counter = counter
        self.not_before = not_before
        self.collecting = True

    def close(self) -> None:
        self.collecting = False

    def handle(self, msg: can.Message) -> list[can.Message]:
        """Take one received message; returns any replies (tuning responses).

        Never raises: whatever the frame (id, DLC, payload, flags, field types), it is taken,
        ignored, or rejected and counted by reason.
        """
        try:
            return self._handle(msg)
        except Exception as exc:  # the guarantee: no frame raises out of the loop
            self._reject("internal", self.tick,
                         f"handling a frame failed: {type(exc).__name__}: {exc}")
            return []

    def _handle(self, msg: can.Message) -> list[can.Message]:
        fid = msg.arbitration_id
        tick = self.tick
        why = screen_frame(msg)  # BAD_DATA goes on: from_message refuses it (bad_frame flag)
        if why == BAD_ID:
            self._reject("malformed", tick, f"arbitration id {fid!r} is not a CAN id")
            return []
        if why == ERROR_FRAME:
            self._reject("error_frame", tick, f"error frame 0x{fid:X}")
            return []
        if why in (EXTENDED_ID, REMOTE_FRAME):
            self._reject("unknown", tick, f"extended/remote frame 0x{fid:X}")
            return []
        node = self.feedback_ids.get(fid)
        if node is not None:
            try:
                fb = self.profile.decode_feedback(node, msg)
            except FrameError as exc:
                kind = "bad_statusword" if exc.kind == "bad_statusword" else "malformed"
                self._reject(kind, tick, f"drive {node}: {exc}")
                self._wheels[node].bad_frame = True
                return []
            self.take_feedback(node, fb, msg.timestamp)
            return []
        if fid in self._passive_ids:
            note = self.profile.drive_frame(msg)
            if note is not None:
                self.drive_events += 1
                self._log.warn(f"drive{fid}", tick, note)
            return []
        if fid in self._ignore_ids:
            return []
        if fid == self._sync_id:
            self._sup.foreign("foreign_sync", tick, f"SYNC 0x{fid:03X} from another sender")
            return []
        if fid in self._cmd_ids:
            self._sup.foreign("foreign_command", tick,
                              f"DRIVE_COMMAND 0x{fid:03X} from another sender")
            self.profile.foreign_frame(msg, "command")
            return []
        service = self._foreign_ids.get(fid)
        if service is not None:
            # NMT, SDO requests, other RPDOs, a SYNC a drive was moved to: only we address
            # the drives there. Told to the profile, which checks the drive; on an id a drive
            # obeys it is foreign control (the policy acts on it), else counted
            text = (f"{service.upper()} 0x{fid:03X} {bytes(msg.data).hex()} from another "
                    "node")
            reason = f"foreign_{service}"
            if self.profile.foreign_frame(msg, service):
                self._sup.foreign(reason, tick, text + ", on an id a drive obeys")
            else:
                self._sup.foreign_drive(reason, tick, text)
            return []
        if fid in self._ctrl_ids:
            self._reject("foreign_other", tick,
                         f"controller frame 0x{fid:03X} from another sender")
            return []
        try:
            f = self.adapter.from_message(msg)
        except FrameError as exc:
            self._reject("malformed" if exc.kind == "malformed" else "unknown", tick,
                         f"frame 0x{fid:03X}: {exc}")
            return []
        if isinstance(f, TuneRequest):
            resp = self._tuning.gate(f, tick)
            return [] if resp is None else [self.adapter.to_message(resp)]
        return []

    def take_feedback(self, node: int, fb: Feedback, timestamp: float) -> None:
        """Judge drive ``node``'s decoded feedback received at ``timestamp`` [s]: into its
        wheel's slot if it answers the current SYNC in the collect phase (a frame's content,
        after decoding; also the core-only lockstep path's way in)."""
        w = self._wheels[node]
        tick = self.tick
        d = (fb.sync - self.counter) & 0xFF
        if d != 0:
            reason = "early_feedback" if d < 128 else "late_feedback"
            self._reject(reason, tick, f"drive {node}: feedback for SYNC {fb.sync} during tick "
                         f"{self.counter}")
            return
        if not self.collecting:
            self._reject("late_feedback", tick, f"drive {node}: feedback after the collect phase")
            return
        nb = self.not_before
        if nb is not None and timestamp and timestamp < nb:
            self._reject("early_feedback", tick, f"drive {node}: feedback for SYNC {fb.sync} "
                         f"received {(nb - timestamp) * 1e3:.2f} ms before that SYNC was sent")
            return
        if w.feedback is not None and w.feedback == fb and not w.duplicate:
            # the same frame twice (a retransmission): harmless, counted
            self._reject("duplicate_feedback", tick, f"drive {node}: the same answer to SYNC "
                         f"{fb.sync} twice")
            return
        if w.feedback is not None or w.duplicate:
            # Two different answers to one SYNC: one is not from the drive. Trust neither.
            w.feedback = None
            w.duplicate = True
            self._reject("duplicate_feedback", tick, f"drive {node}: a second answer to SYNC "
                         f"{fb.sync}: another node sends this drive's feedback")
            return
        w.feedback = fb
