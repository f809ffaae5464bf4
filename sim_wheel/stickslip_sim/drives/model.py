"""Pure model of one Maxon drive, and the bank that puts drives in front of one plant.

A :class:`DriveModel` is what the controller sees of a drive, without any bus and without a
plant (it never steps one; see :class:`DriveBank` and :mod:`stickslip_sim.plants.base`):

* an incremental encoder: ``counts_per_rev`` counts per wheel revolution (500 pulses x4
  quadrature x 80:1 = 160 000), floor-quantised, int32 two's-complement wraparound, with an
  optional initial count so tests can start next to +-2^31;
* a free-running microsecond sample clock of ``time_bits`` (20) bits that wraps, with an
  optional initial offset;
* synchronous command application (CANopen RPDO, transmission type 1): ``set_command``
  only stores a pending command; ``on_sync(t, theta)`` samples encoder, clock and status and
  *then* makes the pending command the applied one. A command sent after SYNC k-1 acts on the
  plant from SYNC k on: one tick of delay, by construction;
* a command watchdog in plant time: if no *valid* command reaches ``set_command`` for
  ``command_timeout`` seconds, the drive engages its ``timeout_action`` (default HOLD),
  drops any stale pending command and sets status bit 2; the next valid command clears it
  when it takes effect at the next SYNC. The watchdog runs from construction, so a drive
  that never hears from a controller holds too. It is checked at every plant step (and at
  SYNC), so its resolution is one plant step ``dt``: it engages at the first step that starts
  at or after the deadline;
* a torque limit: commanded torque is clamped to +-``torque_limit`` (status bit 3).

:meth:`DriveModel.torque` gives the torque [Nm] the drive applies during the next plant step
from the wheel's angle and speed at its start.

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
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

from stickslip_fw.core.encoder import COUNTS_PER_REV
from stickslip_fw.core.numbers import NumberError, positive_float
from stickslip_fw.wire.drive_status import (
    STATUS_ENABLED,
    STATUS_FAULT,
    STATUS_TIMEOUT,
    STATUS_TORQUE_LIMITED,
)
from stickslip_fw.wire.frames import DriveMode

from stickslip_sim.plants.base import Plant

__all__ = [
    "DriveBank",
    "DriveCommand",
    "DriveFeedback",
    "DriveMode",
    "DriveModel",
    "DriveParams",
    "wrap_int32",
]

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1

_EPS_T = 1e-9  # [s] time comparisons (plant time is a float sum of steps)
_TWO_PI = 2.0 * math.pi  # [rad] one revolution (the encoder's)
_tuple_new = tuple.__new__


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
    """Drive configuration. Hold gains are tuned for J in 0.005..0.2 kg m^2 at a 1 ms plant step.

    The plant step itself is the plant's (:attr:`stickslip_sim.plants.base.Plant.dt`).
    """

    #: [counts/rev] default 500 lines x4 quadrature x 80:1; the robot config's
    #: ``[drives]`` counts_per_rev through :func:`stickslip_sim.config.emulator_config_of`
    counts_per_rev: int = COUNTS_PER_REV
    time_bits: int = 20  # [bits] width of the sample timestamp
    count_offset: int = 0  # [counts] encoder count at theta = 0 (wrapped to int32)
    time_offset_us: int = 0  # [us] drive clock at plant time 0
    torque_limit: float = 10.0  # [Nm] at the wheel, symmetric
    command_timeout: float = 0.05  # [s] watchdog on valid commands
    timeout_action: DriveMode = DriveMode.HOLD  # HOLD or FREEWHEEL
    hold_kp: float = 40.0  # [Nm/rad] position gain of the hold
    hold_kd: float = 2.0  # [Nm s/rad] velocity gain of brake and hold (< 2 J / dt: stable)
    hold_latch_speed: float = 0.5  # [rad/s] the hold latches the angle below this speed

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
        ):
            v = getattr(self, name)
            try:
                f = positive_float(v)
            except NumberError as exc:
                raise ValueError(f"{name}: {exc}") from None
            object.__setattr__(self, name, f)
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


_MODES = frozenset(DriveMode)
#: a valid mode (an int or a DriveMode) -> its DriveMode (``DriveMode(mode)``, without the
#: enum's call: the commands' hot path)
_MODE_OF: dict[int, DriveMode] = {int(m): m for m in DriveMode}


def _valid_command(torque: float, enable: bool, mode: int) -> bool:
    """A finite torque, a boolean enable and a known mode (see :meth:`DriveModel.set_command`)."""
    return not (
        isinstance(torque, bool)
        or not isinstance(torque, (float, int))
        or not math.isfinite(torque)
        or enable not in (True, False)
        or isinstance(mode, bool)
        or mode not in _MODES
    )


class DriveModel:
    """One drive: encoder, clock, synchronous command, watchdog, hold; no plant inside.

    Mutable (it is the emulator's node state). Time is plant time [s], passed in by the owner
    (:class:`DriveBank`); ``t0`` is the plant time at construction (the watchdog starts then).
    """

    def __init__(self, params: DriveParams | None = None, t0: float = 0.0) -> None:
        self.params = params if params is not None else DriveParams()
        self._t = float(t0)  # [s] latest plant time the drive was told
        self._pending: DriveCommand | None = None
        self._applied: DriveCommand = _OFF
        self._last_valid_t = self._t  # watchdog runs from construction
        self._timed_out = False
        self._fault = False
        self._limited = False  # torque limited since the previous SYNC
        self._hold_anchor: float | None = None  # [rad] latched angle of the current hold
        self._torque = 0.0  # [Nm] torque of the latest plant step
        self.rejected_commands = 0  # invalid commands seen (they do not feed the watchdog)
        self.syncs = 0

    # ------------------------------------------------------------------ inspection

    @property
    def t(self) -> float:
        """Latest plant time [s] the drive was told (SYNC, command or torque request)."""
        return self._t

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

    @property
    def last_torque(self) -> float:
        """Torque [Nm] the drive applied during the latest plant step (0 before any)."""
        return self._torque

    def count(self, theta: float) -> int:
        """Encoder count [counts, int32] at wheel angle ``theta`` [rad]."""
        p = self.params
        raw = math.floor(theta * p.counts_per_rev / _TWO_PI)
        return wrap_int32(p.count_offset + raw)

    def sample_time_us(self, t: float) -> int:
        """Drive clock [us] at plant time ``t`` [s], wrapped to ``time_bits``."""
        p = self.params
        us = p.time_offset_us + round(t * 1e6)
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

    def _now(self, t: float | None) -> float:
        if t is None:
            return self._t
        if not math.isfinite(t):
            raise ValueError(f"t: must be finite, got {t!r}")
        if t < self._t - _EPS_T:
            raise ValueError(f"t: {t!r} is before the drive's time {self._t!r}")
        if t > self._t:  # max(self._t, float(t)), the drive's time on a tie
            self._t = float(t)
        return self._t

    def set_command(
        self, torque: float, enable: bool, mode: int, t: float | None = None
    ) -> bool:
        """Store a pending command (applied at the next SYNC); feed the watchdog at ``t`` [s].

        ``torque`` [Nm] at the wheel; ``t`` plant time of receipt (default: the latest time the
        drive was told). Returns False, and changes nothing but ``rejected_commands``, for an
        invalid command (non-finite torque, unknown mode, non-boolean enable): those do not
        feed the watchdog.
        """
        if not _valid_command(torque, enable, mode):
            self.rejected_commands += 1
            return False
        now = self._now(t)
        self._pending = DriveCommand(float(torque), bool(enable), _MODE_OF[mode])
        self._last_valid_t = now
        return True

    def apply_now(
        self, torque: float, enable: bool, mode: int, t: float | None = None
    ) -> bool:
        """Make a command the applied one at once (not at the next SYNC), at ``t`` [s].

        For the drive's own reactions between SYNCs (a CiA 402 drive that quick-stops,
        faults or is disabled brakes at once, it does not wait for the next SYNC). Drops any
        pending command, feeds the watchdog and ends an engaged timeout action. Validation
        and return value as :meth:`set_command`.
        """
        if not _valid_command(torque, enable, mode):
            self.rejected_commands += 1
            return False
        now = self._now(t)
        self._applied = DriveCommand(float(torque), bool(enable), _MODE_OF[mode])
        self._pending = None
        self._last_valid_t = now
        self._timed_out = False
        return True

    def inject_fault(self) -> None:
        """Latch a fault: zero torque, status bit1, until :meth:`clear_fault`."""
        self._fault = True

    def clear_fault(self) -> None:
        """Clear a latched fault."""
        self._fault = False

    def on_sync(self, t: float, theta: float) -> DriveFeedback:
        """SYNC at plant time ``t`` [s], wheel at ``theta`` [rad]: sample, then apply pending.

        ``t`` before the latest time the drive was told is an error.
        """
        self._check_watchdog(self._now(t))
        # (DriveFeedback(count, time, status), built as the tuple it is: the per-SYNC path)
        fb = _tuple_new(DriveFeedback, (self.count(theta), self.sample_time_us(self._t),
                                        self.status()))
        self._limited = False
        self.syncs += 1
        if self._pending is not None:
            self._applied = self._pending
            self._pending = None
            self._timed_out = False
        return fb

    # ------------------------------------------------------------------ output

    def torque(self, t: float, theta: float, omega: float) -> float:
        """Torque [Nm] to apply during the plant step that starts at ``t`` [s].

        ``theta`` [rad], ``omega`` [rad/s]: the wheel at the start of that step. Checks the
        watchdog at ``t`` first. TORQUE: the command clamped to +-``torque_limit``; HOLD (also
        disabled, and the HOLD timeout action): brake, then PD hold of the angle latched
        below ``hold_latch_speed``, saturated; FREEWHEEL and fault: 0.
        """
        self._check_watchdog(self._now(t))
        mode = self._behaviour()
        lim = self.params.torque_limit
        if mode is DriveMode.HOLD:
            tau = self._hold(theta, omega)
        else:
            self._hold_anchor = None  # the next hold latches afresh
            tau = self._applied.torque if mode is DriveMode.TORQUE else 0.0
        if tau > lim:
            tau = lim
            self._limited = True
        elif tau < -lim:
            tau = -lim
            self._limited = True
        self._torque = tau
        return tau

    def held_torque(self, t: float, dt: float, n: int) -> tuple[float, int] | None:
        """The torque of the next ``n`` plant steps of ``dt`` [s] from ``t``, if state-free.

        ``(tau [Nm], m)``: the drive applies ``tau`` during the first ``m`` (1..n) of those
        steps whatever the wheel does (TORQUE, FREEWHEEL, fault), up to the step at which the
        watchdog would fire; None when the torque depends on the wheel (HOLD). Calling it
        has the effect of :meth:`torque` at each of those ``m`` steps (the fast path of
        :class:`DriveBank`; results are bit for bit those of stepping one by one).
        """
        self._check_watchdog(self._now(t))
        mode = self._behaviour()
        if mode is DriveMode.HOLD:
            return None
        self._hold_anchor = None
        tau = self._applied.torque if mode is DriveMode.TORQUE else 0.0
        lim = self.params.torque_limit
        if tau > lim:
            tau = lim
            self._limited = True
        elif tau < -lim:
            tau = -lim
            self._limited = True
        self._torque = tau
        if self._timed_out:
            return tau, n
        # step start times accumulate as the plant's clock does: t, t + dt, t + dt + dt, ...
        last = self._last_valid_t
        limit = self.params.command_timeout - _EPS_T
        if t + n * dt - last < limit - _EPS_T:
            # far from the deadline: every step start (a sum of n - 1 steps onto t, below
            # t + n dt by about dt, far more than its rounding) is before it (the loop's m)
            return tau, n
        m = 1
        tj = t
        while m < n:
            tj += dt
            if tj - last >= limit:
                break
            m += 1
        return tau, m

    def _hold(self, theta: float, omega: float) -> float:
        """Brake, then hold (unsaturated torque [Nm]).

        Until the wheel is slower than ``hold_latch_speed`` the drive is a viscous brake
        (``-hold_kd * omega``); then it latches the angle and holds it with a PD
        (``-hold_kp * (theta - latched) - hold_kd * omega``). So a hold engaged at speed
        stops the wheel instead of driving it back to where the hold began.
        """
        p = self.params
        anchor = self._hold_anchor
        if anchor is None and -p.hold_latch_speed <= omega <= p.hold_latch_speed:
            anchor = self._hold_anchor = theta
        if anchor is None:
            return -p.hold_kd * omega
        return -p.hold_kp * (theta - anchor) - p.hold_kd * omega

    def _check_watchdog(self, now: float) -> None:
        if self._timed_out:
            return
        if now - self._last_valid_t >= self.params.command_timeout - _EPS_T:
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


class DriveBank:
    """One :class:`~stickslip_sim.plants.base.Plant` behind a set of drives; no bus, no clock.

    Per plant step every drive gives its torque from its wheel's ``theta``/``omega`` at the
    start of the step, then the plant steps once with all of them. Plant wheels without a
    drive get 0 Nm. Time is the plant's.
    """

    def __init__(self, plant: Plant, drives: Mapping[int, DriveModel]) -> None:
        for n in drives:
            if n not in plant.nodes:
                raise ValueError(f"drives: node {n} has no wheel in the plant "
                                 f"(plant nodes: {plant.nodes})")
        self.plant = plant
        self.drives = dict(drives)
        self.steps = 0  # plant steps done through this bank

    @property
    def t(self) -> float:
        """Plant time [s]."""
        return self.plant.t

    def step(self, n: int = 1) -> None:
        """``n`` plant steps, each with every drive's torque from the wheel at its start.

        Fast path: if the plant has ``step_held(torques, m)`` (:class:`IndependentWheels
        <stickslip_sim.plants.base.IndependentWheels>`) and no drive's torque depends on the wheel
        for the next ``m`` steps (:meth:`DriveModel.held_torque`), those steps go in one call,
        bit for bit the same as one by one.
        """
        plant = self.plant
        items = tuple(self.drives.items())
        held = getattr(plant, "step_held", None)
        left = n
        while left > 0:
            t = plant.t
            if held is not None:
                m = left
                torques: dict[int, float] = {}
                for k, d in items:
                    r = d.held_torque(t, plant.dt, m)
                    if r is None:
                        break
                    torques[k] = r[0]
                    if r[1] < m:
                        m = r[1]
                else:
                    held(torques, m)
                    left -= m
                    continue
                held = None  # a drive holds (state feedback): step by step for this call
            plant.step({k: d.torque(t, plant.theta(k), plant.omega(k)) for k, d in items})
            left -= 1
        self.steps += n

    def advance_to(self, t: float) -> None:
        """Step until the plant is at the step boundary nearest ``t`` [s] (never backwards)."""
        if not math.isfinite(t):
            raise ValueError(f"t: must be finite, got {t!r}")
        plant = self.plant
        k = round((t - plant.t) / plant.dt)
        if k > 0:
            self.step(k)

    def advance(self, duration: float) -> None:
        """Step for ``duration`` [s], rounded to whole plant steps."""
        if not duration >= 0.0 or not math.isfinite(duration):
            raise ValueError(f"duration: must be finite and >= 0, got {duration!r}")
        self.step(round(duration / self.plant.dt))

    def sync(self, t: float | None = None) -> dict[int, DriveFeedback]:
        """SYNC: bring the plant to ``t`` [s] (default: now), sample every drive, apply pending.

        ``t`` more than half a step before the plant time is an error.
        """
        plant = self.plant
        now = plant.t
        if t is not None:
            if not math.isfinite(t):
                raise ValueError(f"t: must be finite, got {t!r}")
            if t < now - 0.5 * plant.dt:
                raise ValueError(f"t: {t!r} is before the plant time {now!r}")
            k = round((t - now) / plant.dt)  # advance_to(t)
            if k > 0:
                self.step(k)
                now = plant.t
        theta = plant.theta
        return {k: d.on_sync(now, theta(k)) for k, d in self.drives.items()}

    def command(self, node: int, torque: float, enable: bool, mode: int,
                t: float | None = None) -> bool:
        """Pending command for drive ``node``, received now (plant time; ``t``: the plant
        time as the caller read it this instant); False if invalid."""
        return self.drives[node].set_command(torque, enable, mode,
                                             self.plant.t if t is None else t)


class SyncGate:
    """A drive answers at most one SYNC per quarter loop period (its configured cycle, with
    room for jitter): a second SYNC source, or a SYNC flood, is not amplified into feedback.

    ``accept(t_ns)`` for every SYNC heard, in arrival order; a refused one is counted in
    :attr:`ignored` and does not move the reference.
    """

    def __init__(self, period_ns: int) -> None:
        self.min_ns = period_ns // 4
        self.last_ns: int | None = None
        self.ignored = 0

    def accept(self, t_ns: int) -> bool:
        """Whether the SYNC heard at ``t_ns`` [ns] is answered."""
        if self.last_ns is not None and t_ns - self.last_ns < self.min_ns:
            self.ignored += 1
            return False
        self.last_ns = t_ns
        return True
