"""Traction parameter design from the robot model (eqs. 6-8 of Choi et al. 2007, and ours).

``design_traction()`` runs two climbs of the robot model:

* the kinematic-incompatibility climb (:func:`.design.kinematic_incompatibility`, Fig. 11):
  every wheel PID on a friction that cannot slip, so a wheel's filtered angular acceleration
  is what the body's motion over the stairs alone causes. Eq. 7: ``alpha_max`` must exceed
  its largest value outside singular configurations, plus a margin;
* a lockstep velocity climb (every wheel PID, the shipped friction) for the wheel loads N
  the robot has: the 10th percentile over time in contact (the light end, where a breakaway
  is the hardest to see), and how fast the load changes.

Eq. 8 is then checked: the acceleration a wheel reaches within the response time t_r after
a breakaway, ``((mu_s - mu_k) N r + k_i t_r) / J``, must exceed ``alpha_max`` at the loads
of the traction wheels, or the breakaway is not detected before the wheel spins up. t_r is
one tick (the sample that sees it) + one tick of command delay + the filter's lag 1/sigma
(the mean delay of eq. 15's backward-Euler filter).

The governed variant's other parameters follow from the same numbers; every value comes
with a one-line reason (:class:`DesignValue`). Pure library code: the CLI is
``stickslip design traction``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from stickslip_fw.core.params import PIDParams, TractionParams

__all__ = ["DesignValue", "TractionDesign", "design_traction", "wheel_loads"]

TRACTION_WHEELS = (2, 3)  # planar wheels under traction control (Table 3: front wheel PID)
WHEEL_NAMES = {1: "w1 front", 2: "w2 middle", 3: "w3 rear"}


@dataclass(frozen=True)
class DesignValue:
    """One derived parameter of ``[traction]``."""

    name: str
    value: float
    unit: str
    reason: str
    shipped: float | None = None  # the robot's shipped value (ROBOT_TRACTION)

    @property
    def differs(self) -> bool:
        return self.shipped is not None and not math.isclose(self.value, self.shipped,
                                                             rel_tol=1e-9, abs_tol=1e-12)


@dataclass
class TractionDesign:
    """The result of :func:`design_traction`."""

    values: list[DesignValue]
    inputs: dict[str, Any]  # friction, wheel, timing, the climbs' figures
    eq7: dict[str, float]
    eq8: dict[str, Any]
    ok: bool  # eq. 8 holds for the derived alpha_max
    notes: list[str] = field(default_factory=list)

    def params(self) -> dict[str, Any]:
        """The derived ``[traction]`` values (with ``variant = "governed"``)."""
        out: dict[str, Any] = {"variant": "governed"}
        out.update({v.name: v.value for v in self.values})
        return out

    def traction_params(self, base: TractionParams) -> TractionParams:
        """``base`` with the derived values (validated)."""
        return replace(base, **self.params())

    def as_dict(self) -> dict[str, Any]:
        return {
            "params": {v.name: {"value": v.value, "shipped": v.shipped, "unit": v.unit,
                                "reason": v.reason} for v in self.values},
            "inputs": self.inputs, "eq7": self.eq7, "eq8": self.eq8, "ok": self.ok,
            "notes": self.notes,
        }


def _percentile(xs: list[float], q: float) -> float:
    """Linear-interpolation percentile, ``q`` in [0, 1]."""
    s = sorted(xs)
    if not s:
        raise ValueError("no samples")
    pos = q * (len(s) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def _round_up(x: float, step: float) -> float:
    return round(math.ceil(x / step - 1e-9) * step, 10)


def _round_down(x: float, step: float) -> float:
    return round(math.floor(x / step + 1e-9) * step, 10)


def wheel_loads(columns: tuple[str, ...], rows: list[tuple[object, ...]], period: float,
                quantile: float = 0.1, smooth: float = 0.1) -> dict[int, dict[str, float]]:
    """Per planar wheel 1..3 from a climb's trace: the ``quantile`` and the median of the normal
    force [N] over the ticks in contact, and the 75th percentile of how fast it changes
    [N/s] (the force averaged over ``smooth`` [s] first: contact impacts are not load)."""
    iw, i_n = columns.index("wheel"), columns.index("normal_force")
    out: dict[int, dict[str, float]] = {}
    k = max(1, round(smooth / period))
    for w in (1, 2, 3):
        n = [float(r[i_n]) for r in rows if r[iw] == w]  # type: ignore[arg-type]
        touching = [v for v in n if v > 0.0]
        if not touching:
            raise ValueError(f"wheel {w} never touched the ground in the velocity climb")
        avg = [sum(n[i:i + k]) / k for i in range(len(n) - k + 1)]
        rate = [abs(b - a) / period for a, b in itertools.pairwise(avg)]
        out[w] = {"n_low": _percentile(touching, quantile), "n_median": _percentile(touching, 0.5),
                  "dn_dt_p75": _percentile(rate, 0.75) if rate else 0.0,
                  "contact_fraction": len(touching) / len(n)}
    return out


def design_traction(scenario: Any = None, shipped: TractionParams | None = None,
                    margin: float = 1.0, guard: float = 0.15, quantile: float = 0.1,
                    phase_margin_deg: float = 60.0,
                    progress: Callable[[float, float], None] | None = None) -> TractionDesign:
    """Derive the governed variant's ``[traction]`` parameters for ``scenario`` (a
    :class:`~.scenario.StairsScenario`; default the shipped robot and stairs).

    ``shipped``: the parameters to compare with (default ``ROBOT_TRACTION``); its ``k_i`` and
    ``sigma`` are kept (they are inputs of eq. 8, not outputs). ``margin`` [rad/s^2]: eq. 7's
    epsilon. ``guard`` [s]: singular-configuration window. ``quantile``: which low wheel
    load eq. 8 is checked at. ``phase_margin_deg``: of the governor's loop. ``progress``:
    of the lockstep velocity climb (the long part), as :func:`~.scenario.run_stairs`'s.
    """
    from stickslip_fw.config import ROBOT_TRACTION

    from stickslip_sim.stairs.design import kinematic_incompatibility
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    scn = scenario if scenario is not None else StairsScenario()
    sp = shipped if shipped is not None else ROBOT_TRACTION
    g, fr, dt = scn.geometry, scn.friction, scn.period
    j_w, r = g.J, g.r  # [kg m^2] wheel inertia, [m] radius
    k_i, sigma = sp.k_i, sp.sigma
    dmu = fr.mu_s - fr.mu_k
    if dmu <= 0.0:
        raise ValueError(f"mu_s ({fr.mu_s}) must exceed mu_k ({fr.mu_k}): no stick-slip")

    # -- eq. 7: kinematic incompatibility
    inc = kinematic_incompatibility(g, s=scn.stairs, v_ref=sp.v_ref, sigma=sigma, period=dt,
                                    guard=guard, max_time=scn.max_time)
    alpha_max = _round_up(inc.max_alpha + margin, 0.1)
    body = inc.p99_alpha  # the body-motion accelerations a wheel sees most of the time

    # -- wheel loads from a lockstep velocity climb
    res = run_stairs("velocity", scn, sp, PIDParams(period=dt, radius=r, v_ref=sp.v_ref),
                     progress=progress)
    loads = wheel_loads(res.columns, res.rows, dt, quantile)
    j_low = min(TRACTION_WHEELS, key=lambda w: loads[w]["n_low"])
    n_low = loads[j_low]["n_low"]

    # -- eq. 8: the acceleration reached within t_r after a breakaway
    t_r = 2.0 * dt + 1.0 / sigma
    def reach(n: float, slope: float) -> float:
        return (dmu * n * r + slope * t_r) / j_w

    per_wheel = {w: reach(loads[w]["n_low"], k_i) for w in TRACTION_WHEELS}
    a_reach = min(per_wheel.values())
    ok = a_reach > alpha_max
    notes = []
    if not ok:
        notes.append(f"eq. 8 fails: a breakaway at N = {n_low:.1f} N reaches only "
                     f"{a_reach:.2f} rad/s^2 within t_r = {t_r * 1e3:.0f} ms, below alpha_max "
                     f"{alpha_max:g}: raise k_i, or shorten the loop, or accept late detection")
    if a_reach <= sp.alpha_max:
        notes.append(f"eq. 8 fails for the shipped alpha_max {sp.alpha_max:g}: a breakaway at "
                     f"N = {n_low:.1f} N reaches {a_reach:.2f} rad/s^2 within t_r")

    # -- release: below mu_k / mu_s, deep enough that the deceleration stands out
    ratio = fr.mu_k / fr.mu_s
    d_req = 2.0 * body
    release_raw = (fr.mu_k - d_req * j_w / (n_low * r)) / fr.mu_s
    release = max(0.05, _round_down(min(release_raw, ratio - 1e-6), 0.05))
    if release_raw < 0.05:
        notes.append(f"release: even 0.05 gives less than {d_req:.2f} rad/s^2 of deceleration "
                     f"at N = {n_low:.1f} N")
    decel = n_low * r * (fr.mu_k - release * fr.mu_s) / j_w

    # -- restick_alpha and hold_time from that deceleration
    restick = -_round_down((body + decel) / 2.0, 0.1)
    slip_speed = (dmu * n_low * r * t_r + k_i * t_r ** 2 / 2.0) / j_w
    t_stick = slip_speed / decel
    hold = max(_round_up(3.0 * (t_stick + t_r), 0.05), 10 * dt)

    # -- slow band and k_slow from the wheel loads
    band_raw = min(loads[w]["n_low"] / loads[w]["n_median"] for w in TRACTION_WHEELS)
    slow_band = min(1.0, max(release, _round_down(band_raw, 0.05)))
    dn_dt = max(loads[w]["dn_dt_p75"] for w in TRACTION_WHEELS)
    k_slow = max(_round_up(fr.mu_s * r * dn_dt, 0.05), 0.05)
    recover = (slow_band - release) * fr.mu_s * n_low * r / k_i
    a_reach_slow = reach(n_low, k_slow)
    if a_reach_slow <= alpha_max:
        notes.append(f"a breakaway on the k_slow ramp at N = {n_low:.1f} N reaches only "
                     f"{a_reach_slow:.2f} rad/s^2 (< alpha_max {alpha_max:g}): there the "
                     "governor (the wheel overspeeding v_ref / radius) limits the spin, "
                     "not the breakaway detection")

    # -- governor: PI on the wheel speed, the wheel pushing its share of the robot
    m_side = g.chassis_mass + 3 * g.wheel_mass + 2 * g.rocker_mass + g.bogie_mass
    j_eff = j_w + m_side / 3.0 * r * r
    t_d = 2.0 * dt + dt / 2.0  # tick + command delay + zero-order hold
    ratio_i = 10.0  # integral corner a decade below crossover
    lag = math.radians(90.0 - phase_margin_deg) - math.atan(1.0 / ratio_i)
    wc = lag / t_d
    gov_kp = round(j_eff * wc, 2)
    gov_ki = round(gov_kp * wc / ratio_i, 2)

    def v(name: str, value: float, unit: str, reason: str) -> DesignValue:
        return DesignValue(name, value, unit, reason, getattr(sp, name))

    values = [
        v("alpha_max", alpha_max, "rad/s^2",
          f"eq. 7: kinematic incompatibility {inc.max_alpha:.2f} outside singular configurations "
          f"+ margin {margin:g}; eq. 8 allows up to {a_reach:.2f}"),
        v("k_i", k_i, "Nm/s",
          f"kept (an input of eq. 8): +{k_i * t_r:.2f} Nm within t_r"
          + (f"; recovers release -> slow_band in {recover:.2f} s at N = {n_low:.1f} N"
             if recover > 0 else "")),
        v("sigma", sigma, "rad/s", f"kept: filter lag 1/sigma = {1e3 / sigma:.0f} ms of t_r"),
        v("release", release, "-",
          f"< mu_k/mu_s = {ratio:.3f} so the wheel re-sticks; decelerates it at "
          f"{decel:.2f} rad/s^2 >= 2 x body motion ({body:.2f}) at N = {n_low:.1f} N"),
        v("restick_alpha", restick, "rad/s^2",
          f"between the body motion (-{body:.2f}) and the deceleration after release "
          f"(-{decel:.2f})"),
        v("hold_time", hold, "s",
          f"3 x (re-stick {t_stick * 1e3:.0f} ms: slip {slip_speed:.3f} rad/s at "
          f"{decel:.2f} rad/s^2, + t_r {t_r * 1e3:.0f} ms)"),
        v("slow_band", slow_band, "-",
          f"the load falls to {band_raw:.2f} of its median (p{quantile * 100:.0f}/p50, "
          f"{WHEEL_NAMES[j_low]}): the next breakaway may come that low"
          + ("; kept >= release" if slow_band > _round_down(band_raw, 0.05) else "")),
        v("k_slow", k_slow, "Nm/s",
          f"follows mu_s r dN/dt: wheel loads change at {dn_dt:.1f} N/s (p75, 0.1 s mean)"),
        v("gov_kp", gov_kp, "Nm s/rad",
          f"J_eff {j_eff:.3f} kg m^2 (wheel + 1/3 of the side's mass at r) x crossover "
          f"{wc:.1f} rad/s ({phase_margin_deg:g} deg margin, {t_d * 1e3:.0f} ms loop delay)"),
        v("gov_ki", gov_ki, "Nm/rad",
          f"gov_kp x crossover / {ratio_i:g}: integral corner a decade below crossover"),
        v("v_ref", sp.v_ref, "m/s", "kept: the robot's climbing speed (the front PID's)"),
        v("radius", r, "m", "the wheel radius of the geometry"),
    ]
    eq7 = {"max_alpha": inc.max_alpha, "p99_alpha": inc.p99_alpha,
           "max_alpha_with_singular": inc.max_alpha_all, "margin": margin,
           "alpha_max": alpha_max, "reached_top": inc.reached_top}
    eq8 = {"t_r": t_r, "n_low": n_low, "wheel": j_low, "quantile": quantile,
           "a_reach": a_reach, "a_reach_per_wheel": per_wheel, "a_reach_k_slow": a_reach_slow,
           "ok": ok, "ok_shipped": a_reach > sp.alpha_max, "shipped_alpha_max": sp.alpha_max}
    inputs = {"mu_s": fr.mu_s, "mu_k": fr.mu_k, "J": j_w, "r": r, "period": dt, "k_i": k_i,
              "sigma": sigma, "j_eff": j_eff, "loads": loads,
              "velocity_climb": {"outcome": res.outcome, "time": res.time}}
    return TractionDesign(values, inputs, eq7, eq8, ok, notes)
