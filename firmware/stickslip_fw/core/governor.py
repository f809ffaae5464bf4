"""The velocity governor under a torque ceiling: the governed and selfcal variants' torque
(:mod:`stickslip_fw.core.traction`, :mod:`stickslip_fw.core.selfcal`). Pure."""

from __future__ import annotations

from stickslip_fw.core.params import TractionParams

__all__ = ["governor"]


def governor(p: TractionParams, w1: float, integral0: float, dt: float, periods: float,
             ceiling: float) -> tuple[float, float, bool]:
    """The velocity governor under the ceiling (governed and selfcal variants).

    PI on the speed error ``v_ref / radius - w1`` [rad/s] over ``periods`` of ``dt`` [s]
    (``err * dt * periods``, the governed variant's order; selfcal passes its step length as
    ``dt`` with ``periods`` 1, exactly its ``err * h``), from the integral
    ``integral0`` [rad]; the torque is kept within [tau_min, ``ceiling``] [Nm], with
    conditional integration (no windup against either limit). Returns (torque [Nm],
    integral [rad], limited).
    """
    err = p.v_ref / p.radius - w1
    integral = integral0 + err * dt * periods
    u = p.gov_kp * err + p.gov_ki * integral
    tau = u
    limited = False
    if tau > ceiling:
        tau, limited = ceiling, True
    if tau < p.tau_min:
        tau, limited = p.tau_min, True
    if limited and ((u > tau and err > 0.0) or (u < tau and err < 0.0)):
        integral = integral0  # conditional integration: no windup against the ceiling
    return tau, integral, limited
