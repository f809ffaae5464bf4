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
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import can

from stickslip_fw.core.encoder import COUNTS_PER_REV, EncoderTracker
from stickslip_fw.core.params import (
    ParameterError,
    PIDParams,
    TractionParams,
    replace_validated,
)
from stickslip_fw.core.pid import PIDVelocityController
from stickslip_fw.core.traction import TractionController

from .frames import (
    MODE_HOLD,
    MODE_TORQUE,
    CanAdapter,
    Command,
    Feedback,
    FrameError,
    TuneRequest,
    TuneResponse,
)

log = logging.getLogger(__name__)

ControllerKind = Literal["traction", "velocity"]
SafeAction = Literal["hold", "zero"]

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
    __slots__ = ("bad_frame", "ctl", "enc", "feedback", "last_torque", "rec", "setup",
                 "stale_limit_ticks", "stale_ticks")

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
    ) -> None:
        if not wheels:
            raise ValueError("wheels: at least one wheel is needed")
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f"period: must be > 0, got {period}")
        self.adapter = adapter if adapter is not None else CanAdapter()
        self.period = period
        nodes = [w.node for w in wheels]
        if len(set(nodes)) != len(nodes):
            raise ValueError(f"wheels: duplicate node ids {nodes}")
        for n in nodes:
            if n not in self.adapter.feedback:
                raise ValueError(f"wheels: node {n} has no frames in the DBC")
        self.wheels = {w.node: _Wheel(w, counts_per_rev, period) for w in wheels}
        self._wheel_list = list(self.wheels.values())
        self.counter = 0  # SYNC counter of the current tick
        self.tick = -1
        self.dropped_malformed = 0
        self.dropped_unknown = 0
        self.late_feedback = 0
        self.error_frames = 0
        self.tune_requests = 0
        self.lateness_us = 0
        self.compute_us = 0
        self.overruns = 0
        self._log = RateLimitedLog(log, rate_limit_ticks)
        a = self.adapter
        self._result = a.choices("TUNE_RESPONSE", "tune_result")
        self._param_names = {v: k for k, v in a.choices("TUNE_REQUEST", "tune_param").items()}
        self._sync_id = a.sync.frame_id
        self._fb_ids = {fc.frame_id: n for n, fc in a.feedback.items() if n in self.wheels}
        # DBC frames this node does not consume: our own (echoed) frames, heartbeats,
        # other drives' feedback. They are ignored, not counted as errors.
        self._ignore_ids = {
            fc.frame_id
            for fam in (a.command, a.telemetry, a.heartbeat, a.feedback)
            for fc in fam.values()
        } - set(self._fb_ids) | {a.status.frame_id, a.tune_resp.frame_id, self._sync_id}

    @property
    def dropped(self) -> int:
        """Malformed + unknown + error frames dropped so far."""
        return self.dropped_malformed + self.dropped_unknown + self.error_frames

    # -- the tick ------------------------------------------------------------
    def start_tick(self, timestamp: float = 0.0) -> can.Message:
        """Begin a tick: clear the feedback slots and return the SYNC to send."""
        self.tick += 1
        self.counter = self.tick & 0xFF
        for w in self._wheel_list:
            w.feedback = None
            w.bad_frame = False
        sync = self.adapter.sync
        return can.Message(timestamp=timestamp, arbitration_id=sync.frame_id, is_extended_id=False,
                           check=False, data=sync.pack(self.counter))

    def missing_feedback(self) -> int:
        """Drives whose feedback for the current tick has not arrived (yet)."""
        return sum(1 for w in self._wheel_list if w.feedback is None)

    def handle(self, msg: can.Message) -> list[can.Message]:
        """Take one received message; returns any replies (tuning responses)."""
        fid = msg.arbitration_id
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            # none of our frames is extended or remote; error frames are bus events
            if msg.is_error_frame:
                self.error_frames += 1
            else:
                self.dropped_unknown += 1
            self._log.warn("odd", self.tick, f"dropped {'error' if msg.is_error_frame else 'extended/remote'} frame 0x{fid:X}")
            return []
        node = self._fb_ids.get(fid)
        try:
            if node is not None:
                fb = self.adapter.from_message(msg)
                assert isinstance(fb, Feedback)
                if fb.sync != self.counter:
                    self.late_feedback += 1
                    self._log.warn("late", self.tick, f"drive {node}: late feedback for SYNC {fb.sync}")
                    return []
                self.wheels[node].feedback = fb
                return []
            if fid in self._ignore_ids:
                return []
            f = self.adapter.from_message(msg)
            if isinstance(f, TuneRequest):
                return [self.adapter.to_message(self.tune(f))]
            return []
        except FrameError as exc:
            if exc.kind == "malformed":
                self.dropped_malformed += 1
                if node is not None:
                    self.wheels[node].bad_frame = True
            else:
                self.dropped_unknown += 1
            self._log.warn(exc.kind, self.tick, f"dropped frame 0x{fid:03X}: {exc}")
            return []

    def finish_tick(self, timestamp: float = 0.0) -> list[can.Message]:
        """Compute every wheel; return the torque commands, telemetry and status."""
        a = self.adapter
        out = []
        tick = self.counter
        for w in self._wheel_list:
            s = w.setup
            rec = w.rec
            fb = w.feedback
            mode = MODE_TORQUE
            if fb is not None:
                if w.stale_ticks > w.stale_limit_ticks:
                    # recovering from the safe action: restart cleanly
                    w.enc.reset()
                    w.ctl.reset()
                    self._log.warn(f"recover{s.node}", self.tick, f"drive {s.node}: feedback back")
                w.stale_ticks = 0
                es = w.enc.update(fb.count, fb.sample_time_us)
                omega = es.omega
                # periods the velocity difference spans, from the drive's clock: about 1.5
                # on each side of one missed sample, so the acceleration filter does not see
                # a false jump; 1 (eq. 15 exactly) when nothing was missed
                periods = es.span / self.period if es.span > 1.25 * self.period else 1.0
                r = w.ctl.step(omega, periods)
                torque = r.torque
                rec.omega = omega
                rec.limited = r.limited
                if s.kind == "traction":
                    rec.alpha_hat = r.alpha_hat
                    rec.state = int(r.state)
                    rec.slip = s.traction.direction * r.alpha_hat > s.traction.alpha_max
                rec.stale = False
                rec.safe = False
            else:
                w.stale_ticks += 1
                rec.stale = True
                torque = w.last_torque  # hold the last command while briefly stale
                if w.stale_ticks > w.stale_limit_ticks:
                    rec.safe = True
                    torque = 0.0
                    if s.safe_action == "hold":
                        mode = MODE_HOLD
                    self._log.warn(f"stale{s.node}", self.tick,
                                   f"drive {s.node}: feedback stale, safe action {s.safe_action}")
            w.last_torque = torque
            rec.torque = torque
            out.append(a.command_message(s.node, torque, True, mode, tick, timestamp))
            out.append(a.telemetry_message(
                s.node, rec.omega, rec.alpha_hat, torque, rec.state,
                0 if s.kind == "traction" else 1,
                (rec.stale, rec.safe, rec.slip, rec.limited, w.bad_frame), tick, timestamp))
        st = a.status
        out.append(can.Message(
            timestamp=timestamp, arbitration_id=st.frame_id, is_extended_id=False, check=False,
            data=st.pack(min(self.lateness_us, 65535), min(self.compute_us, 65535),
                         self.overruns & 0xFFFF, self.dropped & 0xFF, tick)))
        return out

    def records(self) -> list[WheelRecord]:
        """This tick's per-wheel records (reused objects: copy what you keep)."""
        return [w.rec for w in self._wheel_list]

    def shutdown_messages(self, timestamp: float = 0.0) -> list[can.Message]:
        """Zero torque and disable, to every drive the DBC knows."""
        return [
            self.adapter.to_message(Command(n, 0.0, False, MODE_HOLD, self.counter), timestamp)
            for n in self.adapter.nodes
        ]

    # -- tuning ----------------------------------------------------------------
    def tune(self, req: TuneRequest) -> TuneResponse:
        """Answer a get/set request. A refused set changes nothing."""
        self.tune_requests += 1
        res = self._result
        name = self._param_names.get(req.param)

        def reply(code: str, value: float = 0.0) -> TuneResponse:
            return TuneResponse(res[code], req.wheel, req.param, req.seq, value)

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
        for w, p in zip(targets, new, strict=True):
            if is_traction:
                w.setup = _replace_setup(w.setup, traction=p)
            else:
                w.setup = _replace_setup(w.setup, pid=p)
            w.ctl.set_params(p)  # type: ignore[arg-type]
        log.info("tuned %s = %s on wheels %s", name, req.value, [w.setup.node for w in targets])
        return reply("OK", float(getattr(new[0], key)))

    def setups(self) -> list[WheelSetup]:
        """Current per-wheel setups (reflect accepted tuning)."""
        return [w.setup for w in self._wheel_list]


def _replace_setup(s: WheelSetup, **kw: object) -> WheelSetup:
    return replace(s, **kw)  # type: ignore[arg-type]

