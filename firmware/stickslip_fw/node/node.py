"""The controller node: one tick of read, update, write, with no clock and no bus.

Both the real-time daemon and the lockstep runner drive the same node:

    sync = node.start_tick(t, not_before)          # SYNC message to send
    for msg in received: replies += node.handle(msg)   # feedback, tuning requests
    out = node.finish_tick(t, timing)               # torque commands + telemetry + status

The node runs the tick; its parts do the rest: :class:`~.intake.FrameIntake` routes frames,
:class:`~.supervision.Supervisor` judges drives, gaps and foreign controllers,
:class:`~.tuning.TuningService` answers tuning, :class:`~.rejects.Rejects` counts, and
:mod:`.telemetry` builds the reports. Time and the loop's timing are passed in.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

import can

from stickslip_fw.core.encoder import COUNTS_PER_REV
from stickslip_fw.core.limits import TORQUE_ENCODABLE
from stickslip_fw.node.channel import WheelChannel
from stickslip_fw.node.intake import FrameIntake
from stickslip_fw.node.rejects import REJECTS_EVERY, RateLimitedLog, Rejects
from stickslip_fw.node.setup import IntegrityPolicy, TuningPolicy, WheelRecord, WheelSetup
from stickslip_fw.node.supervision import Supervisor
from stickslip_fw.node.telemetry import (
    TickTiming,
    friction_message,
    rejects_frame,
    sends_friction,
    status_message,
    telemetry_message,
)
from stickslip_fw.node.tuning import TuningService
from stickslip_fw.profiles.base import DriveProfile, NativeProfile
from stickslip_fw.wire.frames import (
    MODE_HOLD,
    CanAdapter,
    CtrlRejects,
    Feedback,
    TuneRequest,
    TuneResponse,
)

__all__ = ["ControllerNode"]

log = logging.getLogger("stickslip_fw.node")

_NO_TIMING = TickTiming()


class ControllerNode:
    """Per-tick controller logic for up to six wheels. No clock, no bus."""

    def __init__(
        self,
        wheels: Sequence[WheelSetup],
        adapter: CanAdapter | None = None,
        period: float = 0.01,
        counts_per_rev: int = COUNTS_PER_REV,
        rate_limit_ticks: int = 100,
        *,
        tuning: TuningPolicy | None = None,
        integrity: IntegrityPolicy | None = None,
        profile: DriveProfile | None = None,
    ) -> None:
        if not wheels:
            raise ValueError("wheels: at least one wheel is needed")
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f"period: must be > 0, got {period}")
        for w in wheels:  # one loop period: the node's, which its owner hands out
            if not math.isclose(w.period, period, rel_tol=1e-9):
                raise ValueError(f"wheels: node {w.node}'s controller period {w.period} s is "
                                 f"not the loop period {period} s")
        self.adapter = adapter if adapter is not None else CanAdapter()
        #: the drive protocol (SYNC, feedback, commands, drive faults); native by default
        self.profile: DriveProfile = profile if profile is not None else NativeProfile(
            self.adapter)
        if self.profile.period is not None and not math.isclose(self.profile.period, period,
                                                                 rel_tol=1e-9):
            raise ValueError(f"profile: built for a {self.profile.period} s period, not the loop "
                             f"period {period} s")
        self.period = period
        nodes = [w.node for w in wheels]
        if len(set(nodes)) != len(nodes):
            raise ValueError(f"wheels: duplicate node ids {nodes}")
        for n in nodes:
            if n not in self.profile.nodes:
                raise ValueError(f"wheels: node {n} has no frames in the DBC")
        self.wheels = {w.node: WheelChannel(w, counts_per_rev, period) for w in wheels}
        self._wheel_list = list(self.wheels.values())
        self.counter = 0  # SYNC counter of the current tick
        self.tick = -1
        self._log = RateLimitedLog(log, rate_limit_ticks)
        self.rejects = Rejects(self._log)
        self.supervisor = Supervisor(integrity if integrity is not None else IntegrityPolicy(),
                                     period, self.rejects)
        self.tuning = TuningService(tuning if tuning is not None else TuningPolicy(),
                                    self.adapter, period, self.wheels, self.rejects)
        self.intake = FrameIntake(self.profile, self.adapter, self.wheels, self.rejects,
                                  self.supervisor, self.tuning)
        self._bus_errors = 0

    # -- what the parts count ---------------------------------------------------
    @property
    def feedback_ids(self) -> Mapping[int, int]:
        """Arbitration id -> node of the feedback frames this node's wheels consume."""
        return self.intake.feedback_ids

    @property
    def rejected(self) -> dict[str, int]:
        """Rejections so far by reason (:data:`~.rejects.REJECT_REASONS`)."""
        return self.rejects.counts

    @property
    def dropped(self) -> int:
        """Malformed + unknown + error frames dropped so far."""
        return self.rejects.dropped

    @property
    def dropped_malformed(self) -> int:
        return self.rejects.counts["malformed"]

    @property
    def dropped_unknown(self) -> int:
        return self.rejects.counts["unknown"]

    @property
    def error_frames(self) -> int:
        return self.rejects.counts["error_frame"]

    @property
    def late_feedback(self) -> int:
        return self.rejects.counts["late_feedback"]

    @property
    def tune_requests(self) -> int:
        return self.tuning.requests

    @property
    def tune_changes(self) -> int:
        return self.tuning.changes

    @property
    def foreign_seen(self) -> int:
        """Foreign SYNC / DRIVE_COMMAND frames seen."""
        return self.supervisor.foreign_seen

    @property
    def safe_stop_reason(self) -> str | None:
        return self.supervisor.safe_stop_reason

    @property
    def drive_events(self) -> int:
        """Drive frames (emergencies) the profile reported."""
        return self.intake.drive_events

    def reject(self, reason: str, msg: str) -> None:
        """Count a rejection by reason and log it (rate-limited per reason)."""
        self.rejects(reason, self.tick, msg)

    def rejects_frame(self, bus_errors: int | None = None) -> CtrlRejects:
        """The CTRL_REJECTS content now (counters grouped by signal, wrapping)."""
        return rejects_frame(self.rejects, self._bus_errors if bus_errors is None else bus_errors,
                             self._wheel_list, self.foreign_seen, self.safe_stop_reason is not None)

    def safe_stop(self, reason: str) -> None:
        """Latch the safe stop: every wheel in its safe action (torque 0, HOLD) from now on."""
        self.supervisor.safe_stop(reason)

    def note_gap(self, seconds: float) -> None:
        """The loop did not run for ``seconds``: see :meth:`Supervisor.note_gap`."""
        self.supervisor.note_gap(seconds, self._wheel_list, self.tick)

    # -- the tick ------------------------------------------------------------
    def start_tick(self, timestamp: float = 0.0, not_before: float | None = None
                   ) -> can.Message:
        """Begin a tick: clear the feedback slots and return the SYNC to send.

        ``not_before``: the wall-clock time [s] of the SYNC's sending (the daemon's; None in
        lockstep): feedback received before it answers nothing.
        """
        return self.profile.sync_message(self.begin_tick(not_before), timestamp)

    def begin_tick(self, not_before: float | None = None) -> int:
        """:meth:`start_tick` without the SYNC message: the tick's state; its SYNC counter.

        For the core-only lockstep path (no frames), which hands the drives' answers in with
        :meth:`take_feedback`.
        """
        self.tick += 1
        self.counter = self.tick & 0xFF
        self.intake.open(self.tick, self.counter, not_before)
        self.tuning.refill()
        for w in self._wheel_list:
            w.begin()
        return self.counter

    def missing_feedback(self) -> int:
        """Drives whose feedback for the current tick has not arrived (yet)."""
        return sum(1 for w in self._wheel_list if w.feedback is None)

    def handle(self, msg: can.Message) -> list[can.Message]:
        """Take one received message; returns any replies (tuning responses). Never raises."""
        return self.intake.handle(msg)

    def take_feedback(self, fb: Feedback, timestamp: float = 0.0) -> None:
        """A drive's decoded answer to this tick's SYNC, without its frame (the core-only
        lockstep path): judged as the content of a feedback frame received at ``timestamp``
        [s] is (counter, collect phase, duplicates). ``fb.node`` must be one of the wheels."""
        self.intake.take_feedback(fb.node, fb, timestamp)

    def finish_tick(self, timestamp: float = 0.0, timing: TickTiming | None = None
                    ) -> list[can.Message]:
        """Compute every wheel; return the torque commands, telemetry and status.

        ``timing``: the loop's own figures for CTRL_STATUS (zeros when not given). Never
        raises: a wheel whose computation fails (or yields a non-finite torque) is commanded
        its safe action for this tick, counted as ``internal``.
        """
        tm = timing if timing is not None else _NO_TIMING
        commands = self.compute_tick(timestamp, tm)
        a = self.adapter
        out = []
        tick = self.counter
        pr = self.profile
        for w, torque, mode in commands:
            out.append(pr.command_message(w.setup.node, torque, True, mode, tick, timestamp))
            out.append(telemetry_message(a, w, tick, timestamp))
        out.append(status_message(a, tm, self.dropped, tick, timestamp))
        if self.tick % REJECTS_EVERY == 0:
            # the selfcal wheels' friction estimates, at the CTRL_REJECTS rate
            out.extend(friction_message(a, w, tick, timestamp) for w in self._wheel_list
                       if sends_friction(a, w))
            out.append(a.to_message(self.rejects_frame(), timestamp))
        out.extend(pr.tick_messages(self.tick, timestamp))
        return out

    def compute_tick(self, timestamp: float = 0.0, timing: TickTiming | None = None
                     ) -> list[tuple[WheelChannel, float, int]]:
        """:meth:`finish_tick` without the frames: every wheel's (channel, torque [Nm],
        mode) of this tick, in wheel order, each commanded enabled (the core-only lockstep
        path hands them to the drive models itself). Never raises (see :meth:`finish_tick`).
        """
        tm = timing if timing is not None else _NO_TIMING
        self._bus_errors = tm.bus_errors
        self.intake.close()
        out = []
        sup = self.supervisor
        stopped = sup.stopped
        pr = self.profile
        pr.hold_all = stopped
        down = {d.node: d.reason for d in pr.drives_down(timestamp)}

        def check(w: WheelChannel, status: int) -> bool:
            return sup.check_status(w, status, self.tick)

        for w in self._wheel_list:
            s = w.setup
            rec = w.rec
            try:
                if s.node in down:  # (its controller not stepped: no wind-up while down)
                    torque, mode = w.drive_down(down[s.node], self.tick, self._log)
                else:
                    torque, mode = w.tick(self.tick, self._log, check)
            except Exception as exc:  # defence in depth: never an exception, never NaN
                self.reject("internal", f"drive {s.node}: tick failed: {type(exc).__name__}: "
                            f"{exc}")
                torque, mode = 0.0, MODE_HOLD
                rec.safe = True
            if not math.isfinite(torque):
                self.reject("internal", f"drive {s.node}: non-finite torque {torque!r}")
                torque, mode = 0.0, MODE_HOLD
                rec.safe = True
            elif torque > TORQUE_ENCODABLE or torque < -TORQUE_ENCODABLE:
                torque = TORQUE_ENCODABLE if torque > 0 else -TORQUE_ENCODABLE
                rec.limited = True
            if stopped:
                torque, mode = 0.0, MODE_HOLD
                rec.safe = True
            w.last_torque = torque
            rec.torque = torque
            w.cmd_ticks += 1
            out.append((w, torque, mode))
        return out

    def records(self) -> list[WheelRecord]:
        """This tick's per-wheel records (reused objects: copy what you keep)."""
        return [w.rec for w in self._wheel_list]

    def shutdown_messages(self, timestamp: float = 0.0, step: int = -1) -> list[can.Message]:
        """Zero torque and the profile's shutdown step ``step`` (default: the last, disable)
        to every drive the profile knows."""
        enable, mode = self.profile.shutdown_steps[step]
        return [self.profile.command_message(n, 0.0, enable, mode, self.counter, timestamp)
                for n in self.profile.nodes]

    # -- tuning ----------------------------------------------------------------
    def tune(self, req: TuneRequest) -> TuneResponse:
        """Answer a get/set request (not gated; see :meth:`TuningService.tune`)."""
        return self.tuning.tune(req, self.tick)

    def setups(self) -> list[WheelSetup]:
        """Current per-wheel setups (reflect accepted tuning)."""
        return [w.setup for w in self._wheel_list]
