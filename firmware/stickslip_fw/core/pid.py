"""PID wheel-velocity controller: the paper's conventional baseline. Pure."""

from __future__ import annotations

from dataclasses import dataclass

from stickslip_fw.core.params import PIDParams


@dataclass(frozen=True, slots=True)
class PIDOutput:
    """One PID step's command."""

    torque: float  # [Nm]
    omega: float  # [rad/s] measured velocity used
    error: float  # [rad/s] omega_ref - omega
    limited: bool  # output saturated at +-tau_max


class PIDVelocityController:
    """PID on wheel angular velocity with conditional-integration anti-windup.

    tau = kp*e + ki*I + kd*d(-w)/dt, clamped to +-tau_max. The integrator only
    moves when that does not push further into saturation, and is itself kept
    within +-tau_max/ki, so it never winds up.
    """

    __slots__ = ("_first", "_omega_prev", "integral", "params")

    def __init__(self, params: PIDParams | None = None) -> None:
        self.params = params if params is not None else PIDParams()
        self.reset()

    def reset(self) -> None:
        """Zero the integrator and the derivative memory."""
        self.integral = 0.0  # [rad] integral of the velocity error
        self._omega_prev = 0.0
        self._first = True

    def resume(self, omega_meas: float, torque: float | None = None) -> None:
        """Continue after a gap (a stall, a drive watchdog hold, the safe action): bumpless.

        The derivative memory starts from ``omega_meas``; with ``torque`` [Nm] (the command in
        force), the integrator is back-calculated so that the output at ``omega_meas`` is
        that torque: the next step moves on from it instead of jumping.
        """
        p = self.params
        self._omega_prev = float(omega_meas)
        self._first = False
        if torque is not None and p.ki > 0.0:
            e = p.omega_ref - float(omega_meas)
            lim = p.tau_max / p.ki
            self.integral = min(max((float(torque) - p.kp * e) / p.ki, -lim), lim)

    def set_params(self, params: PIDParams) -> None:
        """Swap parameters, keeping the integrator (bumpless for small changes)."""
        self.params = params

    def step(self, omega_meas: float, periods: float = 1.0) -> PIDOutput:
        """One period with the measured wheel velocity [rad/s].

        ``periods`` > 1: samples were missed since the previous one, so the derivative
        spans ``periods`` controller periods (the integrator, held meanwhile, takes one).
        """
        p = self.params
        e = p.omega_ref - omega_meas
        d_meas = 0.0 if self._first else (omega_meas - self._omega_prev) / (p.period * periods)
        self._first = False
        self._omega_prev = omega_meas
        integral = self.integral + e * p.period
        if p.ki > 0.0:
            lim = p.tau_max / p.ki
            integral = min(max(integral, -lim), lim)
        raw = p.kp * e + p.ki * integral - p.kd * d_meas
        out = min(max(raw, -p.tau_max), p.tau_max)
        limited = out != raw
        # conditional integration: keep the integrator if it drives deeper into saturation
        if not (limited and (raw > 0.0) == (e > 0.0)):
            self.integral = integral
        return PIDOutput(out, omega_meas, e, limited)
