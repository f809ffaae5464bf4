"""Pure model of one Maxon drive on top of a :class:`~stickslip_sim.wheel.WheelPlant`.

What the controller sees of a drive, without any bus:

* an incremental encoder: ``counts_per_rev`` counts per wheel revolution (500 pulses x4
  quadrature x 80:1 = 160 000), floor-quantised, int32 two's-complement wraparound, with an
  optional initial count so tests can start next to +-2^31;
* a free-running microsecond sample clock of ``time_bits`` (20) bits that wraps, with an
  optional initial offset;
* synchronous command application (CANopen RPDO, transmission type 1): ``set_command``
  only stores a pending command; ``on_sync(t)`` samples encoder, clock and status at ``t``
  and *then* makes the pending command the applied one. A command sent after SYNC k-1 acts
  on the plant from SYNC k on: one tick of delay, by construction;
* a command watchdog in plant time: if no *valid* command reaches ``set_command`` for
  ``command_timeout`` seconds, the drive engages its ``timeout_action`` (default HOLD),
  drops any stale pending command and sets status bit 2; the next valid command clears it
  when it takes effect at the next SYNC. The watchdog runs from construction, so a drive
  that never hears from a controller holds too;
* a torque limit: commanded torque is clamped to +-``torque_limit`` (status bit 3).

Modes (the DBC's ``mode`` values): 0 TORQUE, 1 HOLD (viscous brake down to
``hold_latch_speed``, then a PD position hold of the angle reached there; torque updated
every plant step and saturated at the limit), 2 FREEWHEEL (zero torque).
``enable = False`` switches the power stage off and engages the holding brake, modelled as
HOLD (as the DBC says: a disabled drive holds/brakes; a robot on stairs must not roll).

Status bits (sampled at SYNC, i.e. they describe the period that just ended):
bit0 power stage enabled, bit1 fault, bit2 command-timeout action engaged, bit3 torque
limited at some time since the previous SYNC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from .wheel import WheelPlant, WheelState

__all__ = [
    "STATUS_ENABLED",
    "STATUS_FAULT",
    "STATUS_TIMEOUT",
    "STATUS_TORQUE_LIMITED",
    "DriveCommand",
    "DriveFeedback",
    "DriveMode",
    "DriveModel",
    "DriveParams",
    "wrap_int32",
]

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1

STATUS_ENABLED = 1 << 0
STATUS_FAULT = 1 << 1
STATUS_TIMEOUT = 1 << 2
STATUS_TORQUE_LIMITED = 1 << 3

_EPS_T = 1e-9  # [s] time comparisons (plant time is a float sum of steps)


class DriveMode(IntEnum):
    """Command mode, as in the DBC ``mode`` signal."""

    TORQUE = 0
    HOLD = 1
    FREEWHEEL = 2


def wrap_int32(x: int) -> int:
    """Wrap an integer into the int32 range (two's complement)."""
    return ((x - INT32_MIN) & 0xFFFFFFFF) + INT32_MIN


class DriveFeedback(NamedTuple):
    """What the drive answers to a SYNC."""

    count: int  # type: ignore[assignment]  # [counts] int32 encoder count (shadows tuple.count)
    sample_time_us: int  # [us] drive clock at the sample, wraps at 2**time_bits
    status: int  # status bits, see module docstring


@dataclass(frozen=True, slots=True)
class DriveCommand:
    """A command as the drive holds it (pending or applied)."""

    torque: float  # [Nm] at the wheel, as commanded (before the limit)
    enable: bool
    mode: DriveMode


@dataclass(frozen=True, slots=True)
class DriveParams:
    """Drive configuration. Hold gains are tuned for J in 0.005..0.2 kg m^2 at dt = 1 ms."""

    counts_per_rev: int = 160_000  # [counts/rev] 500 pulses x4 quadrature x 80:1
    time_bits: int = 20  # [bits] width of the sample timestamp
    count_offset: int = 0  # [counts] encoder count at theta = 0 (wrapped to int32)
    time_offset_us: int = 0  # [us] drive clock at plant time 0
    torque_limit: float = 10.0  # [Nm] at the wheel, symmetric
    command_timeout: float = 0.05  # [s] watchdog on valid commands
    timeout_action: DriveMode = DriveMode.HOLD  # HOLD or FREEWHEEL
    hold_kp: float = 40.0  # [Nm/rad] position gain of the hold
    hold_kd: float = 2.0  # [Nm s/rad] velocity gain of brake and hold (< 2 J / dt: stable)
    hold_latch_speed: float = 0.5  # [rad/s] the hold latches the angle below this speed
    dt: float = 1e-3  # [s] plant integration step

    def __post_init__(self) -> None:
        for name in ("counts_per_rev", "time_bits", "count_offset", "time_offset_us"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{name}: must be an integer, got {v!r}")
        if self.counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev: must be > 0, got {self.counts_per_rev!r}")
        if not 1 <= self.time_bits <= 64:
            raise ValueError(f"time_bits: must be in 1..64, got {self.time_bits!r}")
        if self.time_offset_us < 0:
            raise ValueError(f"time_offset_us: must be >= 0, got {self.time_offset_us!r}")
        for name in (
            "torque_limit",
            "command_timeout",
            "hold_kp",
            "hold_kd",
            "hold_latch_speed",
            "dt",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{name}: must be a finite number, got {v!r}")
            if v <= 0:
                raise ValueError(f"{name}: must be > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        try:
            action = DriveMode(self.timeout_action)
        except ValueError:
            raise ValueError(
                f"timeout_action: must be HOLD or FREEWHEEL, got {self.timeout_action!r}"
            ) from None
        if action is DriveMode.TORQUE:
            raise ValueError("timeout_action: must be HOLD or FREEWHEEL, got TORQUE")
        object.__setattr__(self, "timeout_action", action)


_OFF = DriveCommand(0.0, False, DriveMode.FREEWHEEL)


class DriveModel:
    """One drive: encoder, clock, synchronous command, watchdog, hold, around a plant.

    Mutable (it is the emulator's node state); the plant itself stays pure. Plant time
    is the drive's time base.
    """

    def __init__(
        self,
        plant: WheelPlant,
        params: DriveParams | None = None,
        state: WheelState | None = None,
    ) -> None:
        self.plant = plant
        self.params = params if params is not None else DriveParams()
        self._state = state if state is not None else plant.initial_state()
        self._pending: DriveCommand | None = None
        self._applied: DriveCommand = _OFF
        self._last_valid_t = self._state.t  # watchdog runs from construction
        self._timed_out = False
        self._fault = False
        self._limited = False  # torque limited since the previous SYNC
        self._hold_anchor: float | None = None  # [rad] latched angle of the current hold
        self.rejected_commands = 0  # invalid commands seen (they do not feed the watchdog)
        self.syncs = 0

    # ------------------------------------------------------------------ inspection

    @property
    def plant_state(self) -> WheelState:
        """Plant truth (the latest :class:`WheelState`)."""
        return self._state

    @property
    def t(self) -> float:
        """Plant time [s]."""
        return self._state.t

    @property
    def applied(self) -> DriveCommand:
        """The command in force."""
        return self._applied

    @property
    def pending(self) -> DriveCommand | None:
        """The command that takes effect at the next SYNC, if any."""
        return self._pending

    @property
    def timed_out(self) -> bool:
        """True while the command-timeout action is engaged."""
        return self._timed_out

    @property
    def fault(self) -> bool:
        """True while a fault is latched (zero torque)."""
        return self._fault

    def count(self) -> int:
        """Encoder count [counts, int32] at the current plant angle."""
        p = self.params
        raw = math.floor(self._state.theta * p.counts_per_rev / (2.0 * math.pi))
        return wrap_int32(p.count_offset + raw)

    def sample_time_us(self) -> int:
        """Drive clock [us] at the current plant time, wrapped to ``time_bits``."""
        p = self.params
        us = p.time_offset_us + round(self._state.t * 1e6)
        return us & ((1 << p.time_bits) - 1)

    def status(self) -> int:
        """Status bits now (bit3 covers the time since the previous SYNC)."""
        s = 0
        if self._fault:
            s |= STATUS_FAULT
        elif self._timed_out:
            if self.params.timeout_action is DriveMode.HOLD:
                s |= STATUS_ENABLED
        elif self._applied.enable:
            s |= STATUS_ENABLED
        if self._timed_out:
            s |= STATUS_TIMEOUT
        if self._limited:
            s |= STATUS_TORQUE_LIMITED
        return s

    # ------------------------------------------------------------------ inputs

    def set_command(self, torque: float, enable: bool, mode: int) -> bool:
        """Store a pending command (applied at the next SYNC); feed the watchdog.

        ``torque`` [Nm] at the wheel. Returns False, and changes nothing but
        ``rejected_commands``, for an invalid command (non-finite torque, unknown mode,
        non-boolean enable): those do not feed the watchdog.
        """
        if (
            isinstance(torque, bool)
            or not isinstance(torque, float | int)
            or not math.isfinite(torque)
            or enable not in (True, False)
            or isinstance(mode, bool)
            or mode not in (0, 1, 2)
        ):
            self.rejected_commands += 1
            return False
        self._pending = DriveCommand(float(torque), bool(enable), DriveMode(mode))
        self._last_valid_t = self._state.t
        return True

    def inject_fault(self) -> None:
        """Latch a fault: zero torque, status bit1, until :meth:`clear_fault`."""
        self._fault = True

    def clear_fault(self) -> None:
        """Clear a latched fault."""
        self._fault = False

    def on_sync(self, t: float | None = None) -> DriveFeedback:
        """SYNC at plant time ``t`` [s] (default: now): sample, then apply the pending command.

        If ``t`` is ahead of the plant, the plant is advanced to ``t`` first with the
        command in force; ``t`` behind the plant is an error.
        """
        if t is not None:
            if not math.isfinite(t):
                raise ValueError(f"t: must be finite, got {t!r}")
            ahead = t - self._state.t
            if ahead < -_EPS_T:
                raise ValueError(f"t: {t!r} is before the plant time {self._state.t!r}")
            if ahead > _EPS_T:
                self.advance(ahead)
        self._check_watchdog()
        fb = DriveFeedback(self.count(), self.sample_time_us(), self.status())
        self._limited = False
        self.syncs += 1
        if self._pending is not None:
            self._applied = self._pending
            self._pending = None
            self._timed_out = False
        return fb

    # ------------------------------------------------------------------ plant

    def advance(self, duration: float) -> WheelState:
        """Run the plant for ``duration`` [s] under the drive's current behaviour."""
        if not duration >= 0.0 or not math.isfinite(duration):
            raise ValueError(f"duration: must be finite and >= 0, got {duration!r}")
        end = self._state.t + duration
        while end - self._state.t > _EPS_T:
            self._check_watchdog()
            chunk = end - self._state.t
            if not self._timed_out:
                to_deadline = self._last_valid_t + self.params.command_timeout - self._state.t
                if to_deadline < chunk - _EPS_T:
                    chunk = max(to_deadline, 0.0)
            if chunk > _EPS_T:
                self._run(chunk)
            else:
                self._check_watchdog(force=True)
        return self._state

    def _check_watchdog(self, force: bool = False) -> None:
        if self._timed_out:
            return
        elapsed = self._state.t - self._last_valid_t
        if force or elapsed >= self.params.command_timeout - _EPS_T:
            self._timed_out = True
            self._pending = None  # stale: it arrived before the timeout

    def _behaviour(self) -> DriveMode | None:
        """Mode in force now; None means zero torque (fault)."""
        if self._fault:
            return None
        if self._timed_out:
            return self.params.timeout_action
        if not self._applied.enable:
            return DriveMode.HOLD  # power stage off, holding brake on
        return self._applied.mode

    def _run(self, duration: float) -> None:
        p = self.params
        mode = self._behaviour()
        if mode is DriveMode.HOLD:
            self._run_hold(duration)
            return
        self._hold_anchor = None  # the next hold latches afresh
        if mode is DriveMode.TORQUE:
            tau = self._applied.torque
            lim = p.torque_limit
            if tau > lim:
                tau = lim
                self._limited = True
            elif tau < -lim:
                tau = -lim
                self._limited = True
        else:
            tau = 0.0
        self._state = self.plant.advance(self._state, tau, duration, p.dt)

    def _run_hold(self, duration: float) -> None:
        """Brake, then hold: torque updated every plant step, saturated at the limit.

        Until the wheel is slower than ``hold_latch_speed`` the drive is a viscous brake
        (``-hold_kd * omega``); then it latches the angle and holds it with a PD
        (``-hold_kp * (theta - latched) - hold_kd * omega``). So a hold engaged at speed
        stops the wheel instead of driving it back to where the hold began.
        """
        p = self.params
        plant = self.plant
        anchor = self._hold_anchor
        lim = p.torque_limit
        kp = p.hold_kp
        kd = p.hold_kd
        latch = p.hold_latch_speed
        n = max(1, math.ceil(duration / p.dt - 1e-9))
        h = duration / n
        st = self._state
        for _ in range(n):
            w = st.omega
            if anchor is None and -latch <= w <= latch:
                anchor = st.theta
            tau = -kd * w if anchor is None else -kp * (st.theta - anchor) - kd * w
            if tau > lim:
                tau = lim
                self._limited = True
            elif tau < -lim:
                tau = -lim
                self._limited = True
            st = plant.step(st, tau, h)
        self._state = st
        self._hold_anchor = anchor
