"""One wheel's channel: its encoder, controller and supervision (freshness, resync, the
drive's reported state), and the wheel's part of a tick."""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import Enum

from stickslip_fw.core.encoder import EncoderTracker
from stickslip_fw.core.pid import PIDVelocityController
from stickslip_fw.core.traction import TractionController, TractionOutput
from stickslip_fw.node.rejects import RateLimitedLog
from stickslip_fw.node.setup import WheelRecord, WheelSetup
from stickslip_fw.wire.frames import MODE_HOLD, MODE_TORQUE, Feedback

__all__ = ["Resync", "WheelChannel"]


class Resync(Enum):
    """Where a wheel is in re-synchronising its encoder and controller after a gap."""

    NONE = 0  # in step: the next sample steps the controller
    RESUME = 1  # the next sample resumes the controller bumplessly from the last command
    PRIME = 2  # the next sample only primes the encoder (no velocity yet), then RESUME


class WheelChannel:
    """Per-wheel state of the node and the wheel's computation in a tick."""

    __slots__ = ("bad_frame", "cmd_ticks", "ctl", "duplicate", "enc", "feedback", "last_torque",
                 "mismatch", "mismatch_ticks", "period", "rec", "resync", "setup",
                 "stale_limit_ticks", "stale_ticks")

    def __init__(self, setup: WheelSetup, counts_per_rev: int, period: float) -> None:
        self.setup = setup
        self.period = period  # [s]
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
        self.resync = Resync.NONE
        self.rec = WheelRecord(setup.node)

    def begin(self) -> None:
        """A new tick: empty feedback slot."""
        self.feedback = None
        self.bad_frame = False
        self.duplicate = False

    def drive_down(self, reason: str, tick: int, log: RateLimitedLog) -> tuple[float, int]:
        """A drive that cannot take commands (fault, lost heartbeat): its wheel's safe action.

        Torque 0 and HOLD; the controller is not stepped meanwhile (no wind-up against a
        held wheel): once the drive is back its encoder is primed again and the controller
        resumes bumplessly, as after a gap.
        """
        self.rec.safe = True
        self.rec.stale = self.feedback is None
        self.mismatch = True
        self.mismatch_ticks += 1
        self.last_torque = 0.0
        self.resync = Resync.PRIME
        log.warn(f"down{self.setup.node}", tick, f"drive {self.setup.node} down ({reason}): "
                 "safe action")
        return 0.0, MODE_HOLD

    def tick(self, tick: int, log: RateLimitedLog, check: Callable[[WheelChannel, int], bool]
             ) -> tuple[float, int]:
        """This tick's (torque [Nm], mode) from the feedback slot; ``check`` judges the
        drive's reported status (True: its watchdog holds the wheel)."""
        s = self.setup
        rec = self.rec
        fb = self.feedback
        mode = MODE_TORQUE
        if fb is not None:
            held = check(self, fb.status)
            if self.stale_ticks > self.stale_limit_ticks:
                # recovering from the safe action (zero torque): restart cleanly, bumpless
                # from zero
                self.enc.reset()
                self.ctl.reset()
                self.ctl.resume(0.0, 0.0)
                self.resync = Resync.NONE
                log.warn(f"recover{s.node}", tick, f"drive {s.node}: feedback back")
            self.stale_ticks = 0
            if self.resync is Resync.PRIME:
                self.enc.reset()
            es = self.enc.update(fb.count, fb.sample_time_us)
            omega = es.omega
            rec.stale = False
            rec.safe = False
            if self.resync is Resync.PRIME:
                # priming sample after a gap: no velocity yet, hold the last command
                self.resync = Resync.RESUME
                return self.last_torque, mode
            rec.omega = omega
            if held:
                # the drive's watchdog holds the wheel: our commands did not reach it. Do not
                # integrate against a held wheel; re-send the last command, resume bumplessly
                # once the drive takes commands again.
                self.resync = Resync.RESUME
                return self.last_torque, mode
            if self.resync is Resync.RESUME:
                self.ctl.resume(omega, self.last_torque)
                self.resync = Resync.NONE
            # periods the velocity difference spans, from the drive's clock: about 1.5
            # on each side of one missed sample, so the acceleration filter does not see
            # a false jump; 1 (eq. 15 exactly) when nothing was missed
            periods = es.span / self.period if es.span > 1.25 * self.period else 1.0
            r = self.ctl.step(omega, periods)
            rec.limited = r.limited
            if isinstance(r, TractionOutput):
                rec.alpha_hat = r.alpha_hat
                rec.state = int(r.state)
                rec.slip = s.traction.direction * r.alpha_hat > s.traction.alpha_max
                rec.friction_s = r.friction_s
                rec.friction_k = r.friction_k
                rec.cal_cycles = r.cycles
            return r.torque, mode
        self.stale_ticks += 1
        self.mismatch = False
        rec.stale = True
        if self.duplicate:
            self.bad_frame = True
        torque = self.last_torque  # hold the last command while briefly stale
        if self.stale_ticks > self.stale_limit_ticks:
            rec.safe = True
            torque = 0.0
            if s.safe_action == "hold":
                mode = MODE_HOLD
            log.warn(f"stale{s.node}", tick,
                     f"drive {s.node}: feedback stale, safe action {s.safe_action}")
        return torque, mode

