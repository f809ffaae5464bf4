"""The controller node: one tick of read, update, write, with no clock and no bus.

Both the real-time daemon and the lockstep runner drive the same node:

    sync = node.start_tick()            # SYNC message to send
    for msg in received: replies += node.handle(msg)   # feedback, tuning requests
    out = node.finish_tick(t)           # torque commands + telemetry + status

The node owns per-wheel encoder trackers and controllers, counts bad frames,
and applies the stale-feedback safe action. Time is passed in.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import can

from stickslip_fw.core.encoder import COUNTS_PER_REV, EncoderTracker
from stickslip_fw.core.limits import TORQUE_ENCODABLE
from stickslip_fw.core.params import (
    ParameterError,
    PIDParams,
    TractionParams,
    replace_validated,
)
from stickslip_fw.core.pid import PIDVelocityController
from stickslip_fw.core.traction import TractionController, TractionOutput

from .drive_status import STATUS_ENABLED, STATUS_FAULT, STATUS_TIMEOUT
from .frames import (
    MODE_HOLD,
    MODE_TORQUE,
    CanAdapter,
    CtrlRejects,
    Feedback,
    FrameError,
    TuneRequest,
    TuneResponse,
)
from .profile import DriveProfile, NativeProfile
from .screen import BAD_ID, ERROR_FRAME, EXTENDED_ID, REMOTE_FRAME, screen_frame

log = logging.getLogger(__name__)

ControllerKind = Literal["traction", "velocity"]
SafeAction = Literal["hold", "zero"]

Reaction = Literal["warn", "safe_stop"]

#: Every reason a received frame (or a tuning request) is rejected, as counted in
#: ``ControllerNode.rejected``, the exit summary and (grouped) CTRL_REJECTS.
REJECT_REASONS = (
    "malformed",  # our id, payload does not decode (DLC, non-finite float, bad fields)
    "unknown",  # id the DBC does not define, extended or remote frame
    "error_frame",  # CAN error frame
    "late_feedback",  # answer to an older SYNC, or after the collect phase
    "early_feedback",  # answer to a SYNC not sent yet, or received before this SYNC
    "duplicate_feedback",  # a second answer from one drive in one tick (a foreign sender)
    "foreign_sync",  # SYNC from another sender (a second controller)
    "foreign_command",  # DRIVE_COMMAND from another sender
    "foreign_other",  # telemetry, status or tuning response from another sender
    "tune_disabled",  # tuning request while tuning is disabled
    "tune_rate_limited",  # tuning request above the rate limit (no answer)
    "internal",  # an exception caught while handling a frame or computing a tick
)
_GROUP = {  # REJECT_REASONS -> CTRL_REJECTS signal
    "malformed": "malformed", "unknown": "unknown", "error_frame": "error_frames",
    "late_feedback": "feedback", "early_feedback": "feedback", "duplicate_feedback": "feedback",
    "foreign_sync": "foreign", "foreign_command": "foreign", "foreign_other": "foreign",
    "tune_disabled": "tuning", "tune_rate_limited": "tuning", "internal": "bus_errors",
}
REJECTS_EVERY = 10  # ticks between CTRL_REJECTS frames


@dataclass(frozen=True, slots=True)
class TuningPolicy:
    """Tuning over CAN: off unless enabled; a token bucket of ``rate`` requests/s, ``burst``."""

    enabled: bool = False
    rate: float = 10.0  # [requests/s]
    burst: int = 10


@dataclass(frozen=True, slots=True)
class IntegrityPolicy:
    """Reactions to a second controller on the bus and to drives not in the commanded state."""

    foreign_controller: Reaction = "warn"
    drive_state: Reaction = "warn"


#: Tunable names (the DBC's ``tune_param`` value table, ids 1..8, then 13..20 for the governed
#: variant's own parameters, which the literal algorithm ignores).
TRACTION_TUNABLE = ("k_i", "k_d", "alpha_max", "alpha_min", "sigma", "tau_v", "tau_max", "tau_min",
                    "release", "restick_alpha", "hold_time", "k_slow", "slow_band", "gov_v_ref",
                    "gov_kp", "gov_ki")
PID_TUNABLE = ("kp", "ki", "kd", "v_ref")
#: Tunable name -> parameter field where they differ: the governor's setpoint is
#: ``TractionParams.v_ref``, but "v_ref" on the bus is the PID's (ids are per name).
TUNE_FIELDS = {"gov_v_ref": "v_ref"}


def tune_field(name: str) -> str:
    """The parameter dataclass field (and config key) a tunable name sets."""
    return TUNE_FIELDS.get(name, name)


@dataclass(frozen=True, slots=True)
class WheelSetup:
    """Configuration of one wheel channel."""

    node: int  # drive node id 1..6
    kind: ControllerKind = "traction"
    traction: TractionParams = field(default_factory=TractionParams)
    pid: PIDParams = field(default_factory=PIDParams)
    stale_limit: float = 0.05  # [s] feedback missing this long -> safe action
    safe_action: SafeAction = "hold"  # command HOLD (brake) or zero torque


@dataclass(slots=True)
class WheelRecord:
    """What one wheel did in one tick (the controller's side of a trace row)."""

    node: int
    omega: float = 0.0  # [rad/s]
    alpha_hat: float = 0.0  # [rad/s^2]
    state: int = 0  # 2/3 traction ramp state, 0 for PID
    torque: float = 0.0  # [Nm] commanded
    stale: bool = False
    safe: bool = False
    limited: bool = False
    slip: bool = False


class RateLimitedLog:
    """Log a repeated condition at most once per ``interval`` ticks, with a count."""

    def __init__(self, logger: logging.Logger, interval_ticks: int = 100) -> None:
        self.logger = logger
        self.interval = interval_ticks
        self._last: dict[str, int] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, key: str, tick: int, msg: str) -> None:
        last = self._last.get(key)
        if last is None or tick - last >= self.interval:
            n = self._suppressed.pop(key, 0)
            self.logger.warning("%s%s", msg, f" (+{n} suppressed)" if n else "")
            self._last[key] = tick
        else:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1


class _Wheel:
    __slots__ = ("bad_frame", "cmd_ticks", "ctl", "duplicate", "enc", "feedback", "last_torque",
                 "mismatch", "mismatch_ticks", "rec", "resync", "setup", "stale_limit_ticks",
                 "stale_ticks")

    def __init__(self, setup: WheelSetup, counts_per_rev: int, period: float) -> None:
        self.setup = setup
        # stale for longer than stale_limit = more than this many ticks without feedback
        self.stale_limit_ticks = math.floor(setup.stale_limit / period + 1e-9)
        self.enc = EncoderTracker(counts_per_rev)
        self.ctl: TractionController | PIDVelocityController
        if setup.kind == "traction":
            self.ctl = TractionController(setup.traction)
        else:
            self.ctl = PIDVelocityController(setup.pid)
        self.feedback: Feedback | None = None
        self.stale_ticks = 0
        self.last_torque = 0.0
        self.bad_frame = False
        self.duplicate = False  # a second answer this tick: feedback not trusted
        self.cmd_ticks = 0  # consecutive ticks commanded enabled
        self.mismatch = False  # drive not in the commanded state this tick
        self.mismatch_ticks = 0
        self.resync = 0  # 2: next sample primes the encoder; 1: next step resumes bumplessly
        self.rec = WheelRecord(setup.node)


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
        self.adapter = adapter if adapter is not None else CanAdapter()
        #: the drive protocol (SYNC, feedback, commands, drive faults); native by default
        self.profile: DriveProfile = profile if profile is not None else NativeProfile(
            self.adapter)
        self.period = period
        nodes = [w.node for w in wheels]
        if len(set(nodes)) != len(nodes):
            raise ValueError(f"wheels: duplicate node ids {nodes}")
        for n in nodes:
            if n not in self.profile.nodes:
                raise ValueError(f"wheels: node {n} has no frames in the DBC")
        self.wheels = {w.node: _Wheel(w, counts_per_rev, period) for w in wheels}
        self._wheel_list = list(self.wheels.values())
        self.counter = 0  # SYNC counter of the current tick
        self.tick = -1
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)
        self.tune_requests = 0
        self.tune_changes = 0
        self.lateness_us = 0
        self.compute_us = 0
        self.overruns = 0
        self.bus_errors = 0  # set by the daemon (send + receive errors), for CTRL_REJECTS
        #: wall-clock time [s] the current SYNC was sent (set by the daemon): feedback with an
        #: earlier receive timestamp was sent before the SYNC and answers nothing
        self.not_before: float | None = None
        self.tuning = tuning if tuning is not None else TuningPolicy()
        self.integrity = integrity if integrity is not None else IntegrityPolicy()
        self._tokens = float(self.tuning.burst)
        self._token_rate = self.tuning.rate * period
        self.foreign_seen = 0  # foreign SYNC/DRIVE_COMMAND frames
        self.safe_stop_reason: str | None = None
        self._collecting = False
        self._log = RateLimitedLog(log, rate_limit_ticks)
        a = self.adapter
        self._result = a.choices("TUNE_RESPONSE", "tune_result")
        self._param_names = {v: k for k, v in a.choices("TUNE_REQUEST", "tune_param").items()}
        pr = self.profile
        self._sync_id = pr.sync_id
        self._tune_id = a.tune_req.frame_id
        self._fb_ids = {fid: n for fid, n in pr.feedback_ids.items() if n in self.wheels}
        self._cmd_ids = set(pr.command_ids)
        # Frames only a controller sends: from anyone else they mean a second controller.
        self._ctrl_ids = {fc.frame_id for fc in a.telemetry.values()} | {
            a.status.frame_id, a.rejects.frame_id, a.tune_resp.frame_id}
        # Drive frames the profile reads besides feedback (heartbeats, emergencies).
        self._passive_ids = set(pr.passive_ids)
        # Frames this node does not consume: other drives' feedback, and the emulator's
        # simulation-only PLANT_TRUTH (a HIL rig's, for figures from its bus log).
        self._ignore_ids = (set(pr.feedback_ids) - set(self._fb_ids)) | {
            fc.frame_id for fc in a.truth.values()}
        self.drive_events = 0  # drive frames (emergencies) the profile reported
        self._reply_wheels = {0, *a.nodes}

    @property
    def feedback_ids(self) -> Mapping[int, int]:
        """Arbitration id -> node of the feedback frames this node's wheels consume."""
        return self._fb_ids

    # -- counters ---------------------------------------------------------------
    @property
    def dropped_malformed(self) -> int:
        return self.rejected["malformed"]

    @property
    def dropped_unknown(self) -> int:
        return self.rejected["unknown"]

    @property
    def error_frames(self) -> int:
        return self.rejected["error_frame"]

    @property
    def late_feedback(self) -> int:
        return self.rejected["late_feedback"]

    def reject(self, reason: str, msg: str) -> None:
        """Count a rejection by reason and log it (rate-limited per reason)."""
        self.rejected[reason] += 1
        self._log.warn(reason, self.tick, f"rejected ({reason}): {msg}")

    def rejects_frame(self) -> CtrlRejects:
        """The CTRL_REJECTS content now (counters grouped by signal, wrapping)."""
        g = dict.fromkeys(("malformed", "unknown", "error_frames", "feedback", "foreign",
                           "tuning", "bus_errors"), 0)
        for k, v in self.rejected.items():
            g[_GROUP[k]] += v
        g["bus_errors"] += self.bus_errors
        mism = 0
        for w in self._wheel_list:
            if w.mismatch and 1 <= w.setup.node <= 6:
                mism |= 1 << (w.setup.node - 1)
        return CtrlRejects(g["malformed"], g["unknown"], g["error_frames"], g["feedback"],
                           g["foreign"], g["tuning"], g["bus_errors"], mism,
                           self.foreign_seen > 0, self.safe_stop_reason is not None)

    def safe_stop(self, reason: str) -> None:
        """Latch the safe stop: every wheel in its safe action (torque 0, HOLD) from now on."""
        if self.safe_stop_reason is None:
            self.safe_stop_reason = reason
            log.error("safe stop: %s; every wheel commanded its safe action", reason)

    def note_gap(self, seconds: float) -> None:
        """The loop did not run for ``seconds`` (a stall, skipped deadlines).

        Across a gap the drive clock may have wrapped (20 bits: 1.05 s) and the drive has
        probably engaged its watchdog hold: every wheel re-primes its encoder (holding its
        last command for that tick), then resumes its controller bumplessly from that command
        (no torque jump).
        """
        if seconds > 1.5 * self.period:
            for w in self._wheel_list:
                w.resync = 2
            self._log.warn("gap", self.tick, f"loop gap of {seconds * 1e3:.1f} ms: "
                           "encoders re-primed, controllers resume bumplessly")

    @property
    def dropped(self) -> int:
        """Malformed + unknown + error frames dropped so far."""
        r = self.rejected
        return r["malformed"] + r["unknown"] + r["error_frame"]

    # -- the tick ------------------------------------------------------------
    def start_tick(self, timestamp: float = 0.0) -> can.Message:
        """Begin a tick: clear the feedback slots and return the SYNC to send."""
        self.tick += 1
        self.counter = self.tick & 0xFF
        self._collecting = True
        self._tokens = min(self._tokens + self._token_rate, float(self.tuning.burst))
        for w in self._wheel_list:
            w.feedback = None
            w.bad_frame = False
            w.duplicate = False
        return self.profile.sync_message(self.counter, timestamp)

    def missing_feedback(self) -> int:
        """Drives whose feedback for the current tick has not arrived (yet)."""
        return sum(1 for w in self._wheel_list if w.feedback is None)

    def handle(self, msg: can.Message) -> list[can.Message]:
        """Take one received message; returns any replies (tuning responses).

        Never raises: whatever the frame (id, DLC, payload, flags, field types), it is taken,
        ignored, or rejected and counted by reason.
        """
        try:
            return self._handle(msg)
        except Exception as exc:  # the guarantee: no frame raises out of the loop
            self.reject("internal", f"handling a frame failed: {type(exc).__name__}: {exc}")
            return []

    def _handle(self, msg: can.Message) -> list[can.Message]:
        fid = msg.arbitration_id
        why = screen_frame(msg)  # BAD_DATA goes on: from_message refuses it (bad_frame flag)
        if why == BAD_ID:
            self.reject("malformed", f"arbitration id {fid!r} is not a CAN id")
            return []
        if why == ERROR_FRAME:
            self.reject("error_frame", f"error frame 0x{fid:X}")
            return []
        if why in (EXTENDED_ID, REMOTE_FRAME):
            self.reject("unknown", f"extended/remote frame 0x{fid:X}")
            return []
        node = self._fb_ids.get(fid)
        if node is not None:
            try:
                fb = self.profile.decode_feedback(node, msg)
            except FrameError as exc:
                self.reject("malformed", f"drive {node}: {exc}")
                self.wheels[node].bad_frame = True
                return []
            self._feedback(node, fb, msg.timestamp)
            return []
        if fid in self._passive_ids:
            note = self.profile.drive_frame(msg)
            if note is not None:
                self.drive_events += 1
                self._log.warn(f"drive{fid}", self.tick, note)
            return []
        if fid in self._ignore_ids:
            return []
        if fid == self._sync_id:
            self._foreign("foreign_sync", f"SYNC 0x{fid:03X} from another sender")
            return []
        if fid in self._cmd_ids:
            self._foreign("foreign_command", f"DRIVE_COMMAND 0x{fid:03X} from another sender")
            return []
        if fid in self._ctrl_ids:
            self.reject("foreign_other", f"controller frame 0x{fid:03X} from another sender")
            return []
        try:
            f = self.adapter.from_message(msg)
        except FrameError as exc:
            self.reject("malformed" if exc.kind == "malformed" else "unknown",
                        f"frame 0x{fid:03X}: {exc}")
            return []
        if isinstance(f, TuneRequest):
            resp = self._tune_gate(f)
            return [] if resp is None else [self.adapter.to_message(resp)]
        return []

    def _feedback(self, node: int, fb: Feedback, timestamp: float) -> None:
        w = self.wheels[node]
        d = (fb.sync - self.counter) & 0xFF
        if d != 0:
            reason = "early_feedback" if d < 128 else "late_feedback"
            self.reject(reason, f"drive {node}: feedback for SYNC {fb.sync} during tick "
                        f"{self.counter}")
            return
        if not self._collecting:
            self.reject("late_feedback", f"drive {node}: feedback after the collect phase")
            return
        nb = self.not_before
        if nb is not None and timestamp and timestamp < nb:
            self.reject("early_feedback", f"drive {node}: feedback for SYNC {fb.sync} received "
                        f"{(nb - timestamp) * 1e3:.2f} ms before that SYNC was sent")
            return
        if w.feedback is not None and w.feedback == fb and not w.duplicate:
            # the same frame twice (a retransmission): harmless, counted
            self.reject("duplicate_feedback", f"drive {node}: the same answer to SYNC "
                        f"{fb.sync} twice")
            return
        if w.feedback is not None or w.duplicate:
            # Two different answers to one SYNC: one is not from the drive. Trust neither.
            w.feedback = None
            w.duplicate = True
            self.reject("duplicate_feedback", f"drive {node}: a second answer to SYNC "
                        f"{fb.sync}: another node sends this drive's feedback")
            return
        w.feedback = fb

    def _foreign(self, reason: str, msg: str) -> None:
        self.foreign_seen += 1
        self.reject(reason, msg + " (a second controller on the bus?)")
        if self.integrity.foreign_controller == "safe_stop":
            self.safe_stop(f"{reason}: {msg}")

    def finish_tick(self, timestamp: float = 0.0) -> list[can.Message]:
        """Compute every wheel; return the torque commands, telemetry and status.

        Never raises: a wheel whose computation fails (or yields a non-finite torque) is
        commanded its safe action for this tick, counted as ``internal``.
        """
        self._collecting = False
        a = self.adapter
        out = []
        tick = self.counter
        stopped = self.safe_stop_reason is not None
        pr = self.profile
        down = {d.node: d.reason for d in pr.drives_down(timestamp)}
        for w in self._wheel_list:
            s = w.setup
            rec = w.rec
            try:
                torque, mode = self._wheel_tick(w)
                if s.node in down:
                    torque, mode = self._drive_down(w, down[s.node])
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
            out.append(pr.command_message(s.node, torque, True, mode, tick, timestamp))
            out.append(a.telemetry_message(
                s.node, rec.omega, rec.alpha_hat, torque, rec.state,
                0 if s.kind == "traction" else 1,
                (rec.stale, rec.safe, rec.slip, rec.limited, w.bad_frame), tick, timestamp))
        st = a.status
        out.append(can.Message(
            timestamp=timestamp, arbitration_id=st.frame_id, is_extended_id=False, check=False,
            data=st.pack(min(max(self.lateness_us, 0), 65535), min(max(self.compute_us, 0), 65535),
                         self.overruns & 0xFFFF, self.dropped & 0xFF, tick)))
        if self.tick % REJECTS_EVERY == 0:
            out.append(a.to_message(self.rejects_frame(), timestamp))
        out.extend(pr.tick_messages(self.tick, timestamp))
        return out

    def _drive_down(self, w: _Wheel, reason: str) -> tuple[float, int]:
        """A drive that cannot take commands (fault, lost heartbeat): its wheel's safe action.

        Torque 0 and HOLD; the controller resumes bumplessly from zero once the drive is back.
        """
        rec = w.rec
        rec.safe = True
        w.mismatch = True
        w.mismatch_ticks += 1
        w.last_torque = 0.0
        w.resync = max(w.resync, 1)
        self._log.warn(f"down{w.setup.node}", self.tick,
                       f"drive {w.setup.node} down ({reason}): safe action")
        return 0.0, MODE_HOLD

    def _wheel_tick(self, w: _Wheel) -> tuple[float, int]:
        s = w.setup
        rec = w.rec
        fb = w.feedback
        mode = MODE_TORQUE
        if fb is not None:
            held = self._check_status(w, fb.status)
            if w.stale_ticks > w.stale_limit_ticks:
                # recovering from the safe action (zero torque): restart cleanly, bumpless
                # from zero
                w.enc.reset()
                w.ctl.reset()
                w.ctl.resume(0.0, 0.0)
                w.resync = 0
                self._log.warn(f"recover{s.node}", self.tick, f"drive {s.node}: feedback back")
            w.stale_ticks = 0
            if w.resync == 2:
                w.enc.reset()
            es = w.enc.update(fb.count, fb.sample_time_us)
            omega = es.omega
            rec.stale = False
            rec.safe = False
            if w.resync == 2:
                # priming sample after a gap: no velocity yet, hold the last command
                w.resync = 1
                return w.last_torque, mode
            rec.omega = omega
            if held:
                # the drive's watchdog holds the wheel: our commands did not reach it. Do not
                # integrate against a held wheel; re-send the last command, resume bumplessly
                # once the drive takes commands again.
                w.resync = 1
                return w.last_torque, mode
            if w.resync == 1:
                w.ctl.resume(omega, w.last_torque)
                w.resync = 0
            # periods the velocity difference spans, from the drive's clock: about 1.5
            # on each side of one missed sample, so the acceleration filter does not see
            # a false jump; 1 (eq. 15 exactly) when nothing was missed
            periods = es.span / self.period if es.span > 1.25 * self.period else 1.0
            r = w.ctl.step(omega, periods)
            torque = r.torque
            rec.limited = r.limited
            if isinstance(r, TractionOutput):
                rec.alpha_hat = r.alpha_hat
                rec.state = int(r.state)
                rec.slip = s.traction.direction * r.alpha_hat > s.traction.alpha_max
            return torque, mode
        w.stale_ticks += 1
        w.mismatch = False
        rec.stale = True
        if w.duplicate:
            w.bad_frame = True
        torque = w.last_torque  # hold the last command while briefly stale
        if w.stale_ticks > w.stale_limit_ticks:
            rec.safe = True
            torque = 0.0
            if s.safe_action == "hold":
                mode = MODE_HOLD
            self._log.warn(f"stale{s.node}", self.tick,
                           f"drive {s.node}: feedback stale, safe action {s.safe_action}")
        return torque, mode

    def _check_status(self, w: _Wheel, status: int) -> bool:
        """Is the drive in the state we command (enabled, no fault, no watchdog hold)?

        True if the drive reports its watchdog hold (after our commands should have reached
        it): the controller then holds still.
        """
        # A command acts at the next SYNC and the status describes the period before the
        # SYNC it answers: only after two ticks of commands must the status show them.
        if w.cmd_ticks < 2 or self.safe_stop_reason is not None:
            w.mismatch = False
            return False
        bad = []
        if not status & STATUS_ENABLED:
            bad.append("disabled")
        if status & STATUS_FAULT:
            bad.append("fault")
        if status & STATUS_TIMEOUT:
            bad.append("watchdog hold")
        w.mismatch = bool(bad)
        if not bad:
            return False
        w.mismatch_ticks += 1
        what = f"drive {w.setup.node} not in the commanded state: {', '.join(bad)}"
        self._log.warn(f"mismatch{w.setup.node}", self.tick, what)
        if self.integrity.drive_state == "safe_stop":
            self.safe_stop(what)
        return bool(status & STATUS_TIMEOUT)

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
    def _tune_gate(self, req: TuneRequest) -> TuneResponse | None:
        """Rate limit (token bucket, also for refusals), then disabled or :meth:`tune`."""
        if self._tokens < 1.0:
            self.reject("tune_rate_limited", "tuning request above the rate limit "
                        f"({self.tuning.rate:g}/s, burst {self.tuning.burst}): not answered")
            return None
        self._tokens -= 1.0
        if not self.tuning.enabled:
            self.reject("tune_disabled", "tuning request refused: tuning is disabled "
                        "([tuning] enabled = false)")
            wheel = req.wheel if req.wheel in self._reply_wheels else 0
            return TuneResponse(self._result["DISABLED"], wheel, req.param & 0xFF,
                                req.seq & 0xFF, 0.0)
        return self.tune(req)

    def tune(self, req: TuneRequest) -> TuneResponse:
        """Answer a get/set request. A refused set changes nothing.

        (Not gated: :meth:`handle` applies the enable switch and the rate limit first.)
        """
        self.tune_requests += 1
        res = self._result
        name = self._param_names.get(req.param)
        # the response echoes the request; a wheel outside the DBC range is answered as 0
        wheel = req.wheel if req.wheel in self._reply_wheels else 0

        def reply(code: str, value: float = 0.0) -> TuneResponse:
            return TuneResponse(res[code], wheel, req.param, req.seq, value)

        if name is None:
            return reply("UNKNOWN_PARAM")
        if req.op not in (0, 1):
            return reply("BAD_REQUEST")
        is_traction = name in TRACTION_TUNABLE
        key = tune_field(name)
        kind = "traction" if is_traction else "velocity"
        if req.wheel == 0:
            targets = [w for w in self._wheel_list if w.setup.kind == kind]
        elif req.wheel in self.wheels:
            targets = [self.wheels[req.wheel]]
        else:
            return reply("BAD_WHEEL")
        if not targets or any(w.setup.kind != kind for w in targets):
            return reply("NOT_APPLICABLE")

        def params_of(w: _Wheel) -> TractionParams | PIDParams:
            return w.setup.traction if is_traction else w.setup.pid

        if req.op == 0:
            return reply("OK", float(getattr(params_of(targets[0]), key)))
        try:
            new = [replace_validated(params_of(w), **{key: req.value}) for w in targets]
        except ParameterError as exc:
            self._log.warn("tune", self.tick, f"tuning refused: {exc}")
            return reply("INVALID_VALUE", float(getattr(params_of(targets[0]), key)))
        old_value = float(getattr(params_of(targets[0]), key))
        for w, p in zip(targets, new, strict=True):
            if is_traction:
                w.setup = _replace_setup(w.setup, traction=p)
            else:
                w.setup = _replace_setup(w.setup, pid=p)
            w.ctl.set_params(p)  # type: ignore[arg-type]
        self.tune_changes += 1
        log.warning("tuning: %s %s -> %s on wheels %s", name, old_value,
                    float(getattr(new[0], key)), [w.setup.node for w in targets])
        return reply("OK", float(getattr(new[0], key)))

    def setups(self) -> list[WheelSetup]:
        """Current per-wheel setups (reflect accepted tuning)."""
        return [w.setup for w in self._wheel_list]


def _replace_setup(s: WheelSetup, **kw: object) -> WheelSetup:
    return replace(s, **kw)  # type: ignore[arg-type]

