"""The self-calibrating traction variant (``variant = "selfcal"``). Pure: no can, no clock.

The governed variant's structure (the stick-slip ramp as a torque ceiling under a velocity
governor, :func:`stickslip_fw.core.traction.governed_step`), plus a per-wheel estimate of the
friction the wheel has, from its own commanded torque and encoder only:

* **Friction torque** at every tick, from eq. 1 (``J dw/dt = tau - B w - r T``) over the
  last velocity difference (unfiltered: eq. 15's filter would smear the friction's drop at a
  breakaway over 10 ms; the encoder's 160,000 counts per revolution keep the difference's
  quantisation at J x 0.39 rad/s^2 ~ 0.02 Nm)::

      f_hat = tau_applied - J (w_{k+1} - w_k) / dt - B (w_{k+1} + w_k) / 2   [Nm]  (~ r T)

  ``tau_applied`` is the mean of the two commands the drive applied while that difference
  was measured (a command acts from the tick after it is computed; the encoder's velocity
  is a mean over a tick).
* **Breakaway estimate** (static friction x N x r): at a detected breakaway
  (``a_hat > alpha_max`` while the ceiling rises) the largest ``f_hat`` of the last
  :data:`PEAK_BEFORE` ticks and of the :data:`PEAK_AFTER` ticks after the detection: the
  friction peaks when the slip passes the static transition, just before the wheel spins
  up (later the friction falls to kinetic).
  While the wheel is stuck (no breakaway, not sliding) a friction torque above the estimate
  raises it: the contact carried that much without breaking away.
* **Kinetic estimate** (kinetic friction x N x r): the mean ``f_hat`` over the ticks of the
  cycle where the wheel slides: its surface speed ``r w`` exceeds the speed it had before the
  breakaway (the lowest ``w`` of the :data:`PEAK_BEFORE` ticks before the detection, at least
  0) by more than ``slide_speed``, for :data:`SLIDE_TICKS` ticks or more.
* A cycle (breakaway to re-stick) updates both estimates when it held at least
  :data:`MIN_SLIDE_SAMPLES` sliding ticks and its kinetic mean is within
  (:data:`MIN_RATIO`, :data:`MAX_RATIO`) of its breakaway peak, and the peak reached
  :data:`PEAK_SHARE` of the torque applied at the detection (otherwise it was no stick-slip
  cycle: a false trigger from body motion, or the wheel leaving the ground); ``cycles``
  counts the accepted ones.

Adaptation of the ceiling from the estimates:

* on a breakaway the ceiling drops to ``release`` x the kinetic estimate (below the kinetic
  level, so the wheel decelerates and re-sticks without giving up more traction than needed);
  as soon as this cycle has its own plausible sliding samples, to ``release`` x their mean.
  Before any estimate exists the first release is :data:`FIRST_RELEASE` x the breakaway
  torque;
* re-stick as in the governed variant (the deceleration ended, ``restick_alpha``, or
  ``hold_time``); the ceiling then ramps at ``k_i`` up to ``slow_band`` x the breakaway
  estimate and at ``k_slow`` above it, so it spends its time near the breakaway level,
  where the traction is the largest the contact gives.

State in the controller's (direction-mirrored) frame, like the other variants.
"""

from __future__ import annotations

from dataclasses import dataclass

from stickslip_fw.core.governor import governor
from stickslip_fw.core.params import TractionParams

__all__ = ["FIRST_RELEASE", "MAX_RATIO", "MIN_RATIO", "MIN_SLIDE_SAMPLES", "PEAK_AFTER",
           "PEAK_BEFORE", "PEAK_SHARE",
           "SLIDE_TICKS", "SelfcalState", "selfcal_step"]

PEAK_BEFORE = 4  # [ticks] f_hat history searched for the breakaway peak at the detection
PEAK_AFTER = 3  # [ticks] ... and after it
SLIDE_TICKS = 2  # [ticks] consecutive sliding ticks before f_hat is a kinetic sample
MIN_SLIDE_SAMPLES = 1  # kinetic samples a cycle needs to count
MIN_RATIO = 0.5  # [-] smallest kinetic / breakaway ratio of a cycle that counts
MAX_RATIO = 0.9  # [-] ... and the largest (a real breakaway drops the friction: tyres with
#                   a kinetic / static ratio above it never calibrate, and keep the first release)
PEAK_SHARE = 0.7  # [-] a cycle's peak must reach this fraction of the torque at its detection
#                   (the contact carried that torque: else the wheel moved with the body)
FIRST_RELEASE = 0.5  # [-] the first release, of the breakaway torque (no kinetic estimate yet)


@dataclass(frozen=True, slots=True)
class SelfcalState:
    """State of the selfcal variant (direction-mirrored frame)."""

    omega: float = 0.0  # [rad/s] w_k
    alpha_hat: float = 0.0  # [rad/s^2] a_k, eq. 15's filter
    state: int = 3  # RampState of the ceiling (3 increasing, 2 decreasing)
    ceiling: float = 0.0  # [Nm] the stick-slip ramp: upper bound of the torque
    tau_b: float = 0.0  # [Nm] applied torque at the last detected breakaway (0: none yet)
    held: float = 0.0  # [s] time in DECREASING since the breakaway
    integral: float = 0.0  # [rad] governor integral of the speed error
    tau: float = 0.0  # [Nm] the applied torque (command of this step)
    limited: bool = False
    tau_1: float = 0.0  # [Nm] the command of the step before
    tau_2: float = 0.0  # [Nm] ... and the one before that
    f_hat: float = 0.0  # [Nm] friction torque estimate r T of this tick
    f_hist: tuple[float, ...] = ()  # [Nm] f_hat of the last PEAK_BEFORE ticks, newest last
    w_hist: tuple[float, ...] = ()  # [rad/s] w of the last PEAK_BEFORE ticks, newest last
    omega_stuck: float = 0.0  # [rad/s] the speed before the last breakaway (the lowest w of
    #                           the PEAK_BEFORE ticks before its detection)
    peak: float = 0.0  # [Nm] breakaway peak of the current cycle
    peak_left: int = 0  # [ticks] of the peak window after the detection still to come
    slide_run: int = 0  # [ticks] consecutive sliding ticks
    k_sum: float = 0.0  # [Nm] sum of this cycle's kinetic samples
    k_n: int = 0  # number of this cycle's kinetic samples
    tau_s_hat: float = 0.0  # [Nm] breakaway estimate ~ static friction x N x r (0: none yet)
    tau_k_hat: float = 0.0  # [Nm] kinetic estimate ~ kinetic friction x N x r (0: none yet)
    cycles: int = 0  # accepted stick-slip cycles


_INC = 3
_DEC = 2


def selfcal_step(p: TractionParams, x: SelfcalState, omega_meas: float,
                 periods: float = 1.0) -> SelfcalState:
    """One period of the selfcal variant from the measured w_{k+1} [rad/s] (see the module).

    ``periods`` > 1: samples were missed (as :func:`~stickslip_fw.core.traction.traction_step`).
    """
    dt = p.period
    h = dt * periods
    w1 = p.direction * float(omega_meas)
    a1 = (x.alpha_hat + p.sigma * (w1 - x.omega)) / (1.0 + p.sigma * h)
    # -- the friction torque estimate of this tick: eq. 1 over the velocity difference
    applied = 0.5 * (x.tau_1 + x.tau_2)
    f_hat = applied - p.wheel_j * (w1 - x.omega) / h - p.wheel_b * 0.5 * (w1 + x.omega)
    hist = (*x.f_hist, x.f_hat)[-PEAK_BEFORE:]
    w_hist = (*x.w_hist, x.omega)[-PEAK_BEFORE:]

    st, ceiling, tau_b, held = x.state, x.ceiling, x.tau_b, x.held
    tau_s, tau_k, cycles = x.tau_s_hat, x.tau_k_hat, x.cycles
    peak, peak_left, k_sum, k_n = x.peak, x.peak_left, x.k_sum, x.k_n
    omega_stuck, slide_run = x.omega_stuck, x.slide_run

    if st == _INC:
        if a1 > p.alpha_max:
            # breakaway: the peak of the friction torque around it is this cycle's breakaway torque
            tau_b = x.tau
            peak = max(max(hist, default=f_hat), f_hat)
            # never below standing still: a wheel that was turning backwards (the robot
            # rocking) and turns forward again is not sliding
            omega_stuck = max(min(min(w_hist, default=w1), w1), 0.0)
            peak_left = PEAK_AFTER
            k_sum, k_n, slide_run = 0.0, 0, 0
            ceiling = p.release * tau_k if tau_k > 0.0 else FIRST_RELEASE * tau_b
            st, held = _DEC, 0.0
        else:
            if tau_s > 0.0 and f_hat > tau_s:
                tau_s = f_hat  # carried without breaking away: the capacity is at least this
            slope = p.k_slow if tau_s > 0.0 and ceiling >= p.slow_band * tau_s else p.k_i
            ceiling = ceiling + slope * h
    else:
        held += h
        sliding = p.radius * (w1 - omega_stuck) > p.slide_speed
        slide_run = slide_run + 1 if sliding else 0
        if peak_left > 0:
            peak = max(peak, f_hat)
            peak_left -= 1
        if slide_run >= SLIDE_TICKS:
            k_sum += f_hat
            k_n += 1
            if (k_n >= MIN_SLIDE_SAMPLES and MIN_RATIO * peak < k_sum / k_n < MAX_RATIO * peak
                    and peak >= PEAK_SHARE * tau_b):
                ceiling = p.release * (k_sum / k_n)
        if (a1 > p.restick_alpha and x.alpha_hat <= p.restick_alpha) or held >= p.hold_time:
            st = _INC
            if k_n >= MIN_SLIDE_SAMPLES:
                k_mean = k_sum / k_n
                if (MIN_RATIO * peak < k_mean < MAX_RATIO * peak
                        and peak >= PEAK_SHARE * tau_b):
                    tau_s, tau_k, cycles = peak, k_mean, cycles + 1
            k_sum, k_n = 0.0, 0
            slide_run = 0
    ceiling = min(max(ceiling, p.tau_min), p.tau_max)

    # -- the governor under the ceiling (the governed variant's)
    tau, integral, limited = governor(p, w1, x.integral, h, 1.0, ceiling)
    return SelfcalState(w1, a1, st, ceiling, tau_b, held, integral, tau, limited, x.tau, x.tau_1,
                        f_hat, hist, w_hist, omega_stuck, peak, peak_left, slide_run, k_sum,
                        k_n, tau_s, tau_k, cycles)
