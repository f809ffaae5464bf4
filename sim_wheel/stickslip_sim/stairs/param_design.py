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

from stickslip_fw.core.params import PIDParams, TractionParams, Variant

__all__ = ["FREE_PARAMS", "DesignValue", "FreeParam", "SelfcalDesign", "TractionDesign",
           "derive_selfcal", "design_traction", "selfcal_params", "wheel_loads"]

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


# --------------------------------------------------------------------------- selfcal variant

#: [m/s^2]
GRAVITY = 9.81
#: the light end of a wheel's load, as a fraction of its static share (m g / 3): eq. 8 is
#: checked there (on the stairs the load moves between the wheels)
LIGHT_LOAD = 0.5
#: the friction range the derived parameters must work over without knowing it (the
#: scenario suite's pairs 0.6/0.4 ... 1.0/0.8): the self-calibration measures the rest
MU_S_MAX = 1.0
MU_K_MIN = 0.4
DMU_MIN = 0.2
#: [m] the ceiling's fast ramp climbs to MU_S_MAX x the static load within the time the robot
#: needs to move this fraction of a wheel radius at v_ref
RAMP_TRAVEL = 0.25
#: [m/s] sliding: the surface speed above the stuck speed where the friction is kinetic (the
#: tyre's kinetic transition speed, Fig. 6: v_k = 20 mm/s)
SLIDE_SPEED = 0.02


@dataclass(frozen=True)
class FreeParam:
    """A parameter the design rules leave open: tuned on the training set, within ``bounds``."""

    name: str
    default: float
    bounds: tuple[float, float]
    unit: str
    meaning: str


#: The selfcal variant's free parameters (at most 4): everything else follows from the robot
#: file by :func:`derive_selfcal`.
FREE_PARAMS: tuple[FreeParam, ...] = (
    FreeParam("alpha_margin", 1.0, (0.2, 6.0), "rad/s^2",
              "eq. 7's epsilon: alpha_max = kinematic incompatibility + this (capped by eq. 8)"),
    FreeParam("release", 0.85, (0.5, 0.98), "-",
              "ceiling after a breakaway, fraction of the wheel's kinetic estimate"),
    FreeParam("slow_band", 0.95, (0.6, 1.0), "-",
              "the ceiling ramps slowly above this fraction of the wheel's breakaway estimate"),
    FreeParam("gov_gain", 1.0, (0.4, 3.0), "-",
              "the governor's crossover, x the derived one (gov_kp x gov_gain, gov_ki x "
              "gov_gain^2)"),
)
FREE_DEFAULTS: dict[str, float] = {f.name: f.default for f in FREE_PARAMS}


@dataclass
class SelfcalDesign:
    """The result of :func:`derive_selfcal`: the parameters and why."""

    params: TractionParams
    values: list[DesignValue]
    free: dict[str, float]
    inputs: dict[str, Any]
    notes: list[str] = field(default_factory=list)

    def table(self) -> dict[str, Any]:
        """The ``[traction]`` keys of a config file (or ``stickslip sim stairs --params``)."""
        out: dict[str, Any] = {"variant": "selfcal"}
        out.update({v.name: v.value for v in self.values})
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"params": {v.name: {"value": v.value, "unit": v.unit, "reason": v.reason}
                           for v in self.values},
                "free": self.free, "inputs": self.inputs, "notes": self.notes}


def _robot(robot: Any) -> Any:
    """A robot geometry from a geometry, a geometry TOML path, or None (the shipped robot)."""
    from stickslip_sim.stairs.geometry import RobotGeometry, default_robot, load_robot

    if isinstance(robot, RobotGeometry):
        return robot
    return default_robot() if robot is None else load_robot(robot)


def derive_selfcal(robot: Any = None, free: dict[str, float] | None = None, *,
                   stairs: Any = None, v_ref: float = 0.06, period: float = 0.01,
                   sigma: float = 100.0, tau_max: float = 10.0,
                   incompatibility: tuple[float, float] | None = None) -> SelfcalDesign:
    """The selfcal variant's full :class:`TractionParams` from a robot geometry.

    ``robot``: a :class:`~.geometry.RobotGeometry` or the path of a robot geometry TOML
    (default the shipped robot). ``free``: values of :data:`FREE_PARAMS` (names, defaults
    and bounds there; missing ones take their default, out-of-bounds ones raise ValueError).
    ``stairs``: for eq. 7's kinematic-incompatibility climb (default the reference stairs);
    ``incompatibility``: its ``(max, p99)`` [rad/s^2] if already known (then no climb is run:
    about 1 s). ``v_ref`` [m/s], ``period`` [s], ``sigma`` [rad/s], ``tau_max`` [Nm]: the
    robot's speed, loop, filter and drive limit.

    No friction value is an input: the wheel measures its own; the rules only assume the
    friction lies within :data:`MU_S_MAX`, :data:`MU_K_MIN`, :data:`DMU_MIN`.
    """
    from stickslip_sim.stairs.design import kinematic_incompatibility
    from stickslip_sim.stairs.geometry import default_stairs

    g = _robot(robot)
    fv = dict(FREE_DEFAULTS)
    for k, val in (free or {}).items():
        spec = next((f for f in FREE_PARAMS if f.name == k), None)
        if spec is None:
            raise ValueError(f"free: unknown parameter {k!r} (free: "
                             f"{', '.join(f.name for f in FREE_PARAMS)})")
        lo, hi = spec.bounds
        if not lo <= float(val) <= hi:
            raise ValueError(f"free: {k} must be within [{lo:g}, {hi:g}], got {val!r}")
        fv[k] = float(val)
    j_w, r, b_w = g.J, g.r, g.B
    notes: list[str] = []

    # -- eq. 7: kinematic incompatibility (a no-slip climb)
    if incompatibility is None:
        inc = kinematic_incompatibility(g, s=stairs if stairs is not None else default_stairs(),
                                        v_ref=v_ref, sigma=sigma, period=period)
        a_inc, body = inc.max_alpha, inc.p99_alpha
    else:
        a_inc, body = incompatibility

    # -- loads: the wheel's static share, and its light end
    n_static = g.total_mass * GRAVITY / 3.0
    n_low = LIGHT_LOAD * n_static

    # -- slopes from the speed
    t_ramp = RAMP_TRAVEL * r / v_ref
    k_i = round(MU_S_MAX * n_static * r / t_ramp, 2)
    # the capacity moves as the load moves between the wheels: by (n_static - n_low) while the
    # robot travels one wheel radius
    k_slow = round(MU_S_MAX * (n_static - n_low) * r * v_ref / r, 2)

    # -- eq. 8: the acceleration a breakaway reaches within t_r at the light load
    t_r = 2.0 * period + 1.0 / sigma
    a_reach = (DMU_MIN * n_low * r + k_i * t_r) / j_w
    alpha_eq7 = a_inc + fv["alpha_margin"]
    alpha_max = round(min(alpha_eq7, 0.9 * a_reach), 2)
    if alpha_eq7 > 0.9 * a_reach:
        notes.append(f"eq. 7 asks alpha_max >= {alpha_eq7:.2f} rad/s^2 but eq. 8 reaches only "
                     f"{a_reach:.2f} at N = {n_low:.1f} N: capped at 0.9 x eq. 8 (body motion "
                     "may trigger false breakaways; the self-calibration rejects those cycles)")

    # -- re-stick: the deceleration after the release at the light load, lowest friction
    decel = (1.0 - fv["release"]) * MU_K_MIN * n_low * r / j_w
    restick = -round(max(0.5 * decel, min(body, 0.9 * decel)), 2)
    slip_speed = (DMU_MIN * n_low * r * t_r + k_i * t_r ** 2 / 2.0) / j_w
    hold = max(round(3.0 * (slip_speed / max(decel, 1e-6) + t_r), 2), 10 * period)
    hold = min(hold, 2.0)

    # -- governor (as design_traction): PI on the wheel speed, pushing 1/3 of the side
    j_eff = j_w + g.total_mass / 3.0 * r * r
    t_d = 2.5 * period
    lag = math.radians(30.0) - math.atan(0.1)
    wc = fv["gov_gain"] * lag / t_d
    gov_kp = round(j_eff * wc, 2)
    gov_ki = round(gov_kp * wc / 10.0, 2)

    def dv(name: str, value: float, unit: str, reason: str) -> DesignValue:
        return DesignValue(name, value, unit, reason)

    values = [
        dv("alpha_max", alpha_max, "rad/s^2",
           f"eq. 7: incompatibility {a_inc:.2f} + alpha_margin {fv['alpha_margin']:g}; "
           f"eq. 8 reaches {a_reach:.2f} at N = {n_low:.1f} N (dmu {DMU_MIN:g})"),
        dv("k_i", k_i, "Nm/s", f"mu_s {MU_S_MAX:g} x N {n_static:.1f} N x r within the time of "
           f"{RAMP_TRAVEL:g} r at v_ref ({t_ramp:.2f} s)"),
        dv("k_slow", k_slow, "Nm/s", f"mu_s {MU_S_MAX:g} x the load's move "
           f"{n_static - n_low:.1f} N x r per wheel radius of travel at v_ref"),
        dv("release", fv["release"], "-", "free: fraction of the kinetic estimate"),
        dv("slow_band", fv["slow_band"], "-", "free: fraction of the breakaway estimate"),
        dv("restick_alpha", restick, "rad/s^2",
           f"half the deceleration after the release ({decel:.2f} at N = {n_low:.1f} N, "
           f"mu_k {MU_K_MIN:g}), beyond the body motion (p99 {body:.2f}) where it can"),
        dv("hold_time", hold, "s", f"3 x (re-stick from {slip_speed:.3f} rad/s + t_r), <= 2 s"),
        dv("sigma", sigma, "rad/s", "eq. 15's filter, Table 2"),
        dv("gov_kp", gov_kp, "Nm s/rad", f"J_eff {j_eff:.3f} x crossover {wc:.1f} rad/s "
           f"(60 deg margin at 2.5 periods of delay, x gov_gain {fv['gov_gain']:g})"),
        dv("gov_ki", gov_ki, "Nm/rad", "gov_kp x crossover / 10"),
        dv("v_ref", v_ref, "m/s", "the climbing speed"),
        dv("radius", r, "m", "the robot file's wheel radius"),
        dv("wheel_j", j_w, "kg m^2", "the robot file's wheel inertia (J alpha correction)"),
        dv("wheel_b", b_w, "N m s", "the robot file's wheel damping (B omega correction)"),
        dv("slide_speed", SLIDE_SPEED, "m/s", "the tyre's kinetic transition speed (Fig. 6)"),
        dv("tau_max", tau_max, "Nm", "the drive limit"),
    ]
    kw: dict[str, Any] = {v.name: v.value for v in values}
    params = TractionParams(variant=Variant.SELFCAL, period=period, **kw)
    inputs = {"J": j_w, "r": r, "B": b_w, "mass": g.total_mass, "n_static": n_static,
              "n_low": n_low, "incompatibility_max": a_inc, "incompatibility_p99": body,
              "t_r": t_r, "a_reach": a_reach, "decel": decel}
    return SelfcalDesign(params, values, fv, inputs, notes)


_INCOMPAT_CACHE: dict[tuple[str, str, float, float, float], tuple[float, float]] = {}


def selfcal_params(robot: Any, stairs: Any, v_ref: float, period: float,
                   free: dict[str, float]) -> TractionParams:
    """:func:`derive_selfcal`'s parameters as a scenario suite's deriver
    (``"stickslip_sim.stairs.param_design:selfcal_params"``, the signature of
    :class:`~.generalize.Contender`'s ``derive``): ``robot`` a geometry (or its file),
    ``stairs`` eq. 7's target stairs, ``v_ref`` [m/s], ``period`` [s], ``free`` values of
    :data:`FREE_PARAMS`. Eq. 7's climb is run once per (robot, stairs, v_ref, period) in a
    process and remembered."""
    from stickslip_sim.stairs.design import kinematic_incompatibility
    from stickslip_sim.stairs.geometry import default_stairs

    g = _robot(robot)
    s = stairs if stairs is not None else default_stairs()
    key = (repr(g), repr(s), float(v_ref), float(period), 100.0)
    inc = _INCOMPAT_CACHE.get(key)
    if inc is None:
        res = kinematic_incompatibility(g, s=s, v_ref=v_ref, sigma=100.0, period=period)
        inc = _INCOMPAT_CACHE[key] = (res.max_alpha, res.p99_alpha)
    return derive_selfcal(g, dict(free), stairs=s, v_ref=v_ref, period=period,
                          incompatibility=inc).params
