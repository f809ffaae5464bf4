"""Designing the linkage: a four-bar from intuitive parameters, a quick climb, a random search.

The lost link lengths are found by search (Sect. 2 keeps only fragments). ``fourbar()`` turns
design parameters (axle positions, pin height and spacing, rocker lengths and leans, centre
of mass, stops) into a :class:`RobotGeometry`; ``quick_climb()`` drives it up the stairs
under plain per-wheel PID velocity control on the plant's true wheel speed (no bus, no
encoder: a screening run; the accepted geometry is re-checked through the full lockstep);
``search()`` samples the space and keeps the climbs.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

from stickslip_fw.core.params import PIDParams
from stickslip_fw.core.pid import PIDVelocityController

from stickslip_sim.plants.climb import STUCK_TIME, ClimbWatch, FinishRule
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.geometry import GeometryError, RobotGeometry, Stairs

__all__ = ["ClimbResult", "Incompatibility", "finish_x", "fourbar", "kinematic_incompatibility",
           "quick_climb", "sample", "search"]


def fourbar(
    x2: float = 0.45, x1: float = 0.61, xc: float = 0.50, lc: float = 0.10, hc: float = 0.05,
    la: float = 0.10, lb: float = 0.10, lean_a: float = 0.0, lean_b: float = 0.0,
    com: tuple[float, float] = (0.33, 0.06), stops: tuple[float, float] = (-0.35, 0.35),
    base: RobotGeometry | None = None,
) -> RobotGeometry:
    """A four-bar bogie: pins C = (xc, hc), D = (xc + lc, hc) above the axles (z = 0), rockers
    of length la, lb rising to the chassis pivots, leaning lean_a, lean_b [rad] from vertical
    (positive = pivot forward of its pin); the chassis body a box round the pivots and the
    centre of mass (``base``'s ground clearance). All lengths [m], chassis frame, flat pose."""
    C = (xc, hc)
    D = (xc + lc, hc)
    A = (C[0] + la * math.sin(lean_a), C[1] + la * math.cos(lean_a))
    B = (D[0] + lb * math.sin(lean_b), D[1] + lb * math.cos(lean_b))
    ang = math.atan2(C[1] - A[1], C[0] - A[0])
    u = (1.0, 0.0)  # C->D along +x, v up
    w2 = ((x2 - C[0]) * u[0], -hc)
    w1 = ((x1 - C[0]) * u[0], -hc)
    # the chassis box: from behind the rear axle to past the pivots and the centre of mass
    # (the battery and boards inside it), its top deck 30 mm above the highest of them
    top = max(A[1], B[1], com[1]) + 0.03
    body_x = (min(-0.07, com[0] - 0.02), max(A[0], B[0], com[0]) + 0.02)
    g = base if base is not None else RobotGeometry()
    for branch in (1, -1):
        try:
            cand = replace(g, A=A, B_pivot=B, rocker_a=la, rocker_b=lb, coupler=lc,
                           rocker_a_angle=ang, branch=branch, w2_uv=w2, w1_uv=w1,
                           chassis_com=com, stops=stops, chassis_x=body_x,
                           chassis_top=top)
        except GeometryError as exc:
            if str(exc).startswith("chassis_com"):  # not the closure: the body's own check
                raise
            continue
        _Cc, Dc = cand.start_pose()
        if math.dist(Dc, D) < 1e-6:
            return cand
    raise GeometryError("fourbar: the linkage does not close")


@dataclass
class ClimbResult:
    top: bool
    stuck: bool
    time: float  # [s]
    progress: float  # [m] rear axle x travelled
    slip: tuple[float, float, float]  # [m] w1, w2, w3
    work: float  # [J] contact dissipation
    max_torque: tuple[float, float, float]  # [Nm]


def finish_x(g: RobotGeometry, s: Stairs) -> float:
    """Rear-axle x [m] of the finish line: the rear wheel fully on the top landing."""
    return s.last_riser + g.r


def quick_climb(
    g: RobotGeometry, s: Stairs, friction: FrictionParams | None = None,
    pid: PIDParams | None = None, max_time: float = 60.0, stuck_time: float = STUCK_TIME,
) -> ClimbResult:
    """Screen a geometry: every wheel PID at v_ref on the true wheel speed, 10 ms, 1 tick delay."""
    from stickslip_sim.stairs.robot import RobotPlant

    plant = RobotPlant(g, s, friction=friction, sides=1)
    pp = pid if pid is not None else PIDParams(radius=g.r)
    ctl = {n: PIDVelocityController(pp) for n in (1, 2, 3)}
    pending = {n: 0.0 for n in (1, 2, 3)}
    applied = dict(pending)
    steps = round(pp.period / plant.dt)
    watch = ClimbWatch(FinishRule(finish_x(g, s), stuck_time, 0.005, max_time),
                       plant.body()[0], plant.t, plant.wheel_heights())
    max_tau = [0.0, 0.0, 0.0]
    t = plant.t
    while watch.outcome is None:
        applied = pending
        pending = {n: ctl[n].step(plant.omega(n)).torque for n in (1, 2, 3)}
        for n in (1, 2, 3):
            max_tau[n - 1] = max(max_tau[n - 1], abs(applied[n]))
        for _ in range(steps):
            plant.step(applied)
        t = plant.t
        watch.update(t, plant.body()[0], plant.wheel_heights())
    top, stuck = watch.outcome == "top", watch.outcome == "stuck"
    tr = [plant.truth(n) for n in (1, 2, 3)]
    e = plant.energy()
    return ClimbResult(top, stuck, t, plant.body()[0],
                       tuple(x.slip_distance for x in tr),  # type: ignore[arg-type]
                       e.contact_tangential + e.contact_normal,
                       tuple(max_tau))  # type: ignore[arg-type]


def sample(rng: random.Random) -> dict[str, object]:
    """One random design point."""
    x2 = rng.uniform(0.30, 0.50)
    x1 = x2 + rng.uniform(0.14, 0.26)
    lc = rng.uniform(0.05, 0.16)
    xc = rng.uniform(x2 - 0.05, x1 - lc)
    return dict(
        x2=x2, x1=x1, xc=xc, lc=lc, hc=rng.uniform(0.0, 0.08),
        la=rng.uniform(0.05, 0.15), lb=rng.uniform(0.05, 0.15),
        lean_a=rng.uniform(-0.9, 0.9), lean_b=rng.uniform(-0.9, 0.9),
        com=(rng.uniform(0.15, 0.50), rng.uniform(0.0, 0.12)),
        stops=(-rng.uniform(0.08, 0.7), rng.uniform(0.08, 0.7)),
    )


def search(s: Stairs, n: int, seed: int = 0, friction: FrictionParams | None = None,
           base: RobotGeometry | None = None) -> list[tuple[dict[str, object], ClimbResult]]:
    """``n`` random design points, each screened by :func:`quick_climb`."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        p = sample(rng)
        try:
            g = fourbar(base=base, **p)  # type: ignore[arg-type]
            res = quick_climb(g, s, friction=friction)
        except GeometryError:
            continue
        out.append((p, res))
    return out


def _feature_key(c: tuple[float, float, float, float, float]) -> tuple[str, float]:
    """Which stair feature a contact is on: tread (by height), riser or nosing (by x)."""
    _, nx, nz, px, pz = c
    if nx == 0.0 and nz == 1.0:
        return ("tread", round(pz, 6))
    if nz == 0.0:
        return ("riser", round(px, 6))
    return ("nosing", round(px, 6))


@dataclass
class Incompatibility:
    """Fig. 11: wheel angular accelerations from kinematic incompatibility alone."""

    t: list[float]  # [s] controller ticks
    x: list[float]  # [m] rear axle x
    alpha: list[tuple[float, float, float]]  # [rad/s^2] eq. 15 filtered, w1, w2, w3
    singular: list[bool]  # a wheel changed contact features within the guard window
    max_alpha: float  # [rad/s^2] largest |alpha| of any wheel outside singular configurations
    max_alpha_all: float  # [rad/s^2] including them
    reached_top: bool
    p99_alpha: float = 0.0  # [rad/s^2] 99th percentile of max |alpha| outside singular ones


def kinematic_incompatibility(
    g: RobotGeometry, s: Stairs, v_ref: float = 0.06, sigma: float = 100.0,
    period: float = 0.01, guard: float = 0.15, no_slip_mu: float = 2.0, max_time: float = 60.0,
) -> Incompatibility:
    """Drive the robot with every wheel's PID at ``v_ref`` [m/s] on a friction that cannot slip
    (mu_s = mu_k = ``no_slip_mu``): no wheel slips, so each wheel turns as rolling on the
    stairs dictates, and what its angular acceleration shows (through the controller's
    filter, eq. 15, cut-off ``sigma`` [rad/s], ``period`` [s]) is kinematic incompatibility
    alone (eq. 7).

    Singular configurations (the paper ignores them): within ``guard`` [s] of a wheel's contact
    set changing (a wheel touching a riser or a nosing, or leaving one).
    """
    from stickslip_sim.stairs.robot import RobotPlant

    # same stick slope as the default law (mu_s / v_s), so the implicit step stays as stiff
    fr = FrictionParams(mu_s=no_slip_mu, mu_k=no_slip_mu * 0.999, v_s=0.006 * no_slip_mu / 0.7,
                        v_k=0.02 * no_slip_mu / 0.7)
    plant = RobotPlant(g, s, friction=fr, sides=1)
    pp = PIDParams(radius=g.r, v_ref=v_ref, period=period)
    pids = [PIDVelocityController(pp) for _ in range(3)]
    steps = round(period / plant.dt)
    fin = finish_x(g, s)
    w_prev = [0.0, 0.0, 0.0]
    a = [0.0, 0.0, 0.0]
    ts: list[float] = []
    xs: list[float] = []
    al: list[tuple[float, float, float]] = []
    changes: list[float] = []
    feats_prev: list[tuple[tuple[str, float], ...]] = [(), (), ()]
    tau_next = {1: 0.0, 2: 0.0, 3: 0.0}
    top = False
    while plant.t < max_time:
        tau = tau_next
        tau_next = {n: pids[n - 1].step(plant.omega(n)).torque for n in (1, 2, 3)}
        for _ in range(steps):
            plant.step(tau)
        w = [plant.omega(n) for n in (1, 2, 3)]
        for i in range(3):
            a[i] = (a[i] + sigma * (w[i] - w_prev[i])) / (1.0 + sigma * period)
        w_prev = w
        ts.append(plant.t)
        xs.append(plant.body()[0])
        al.append((a[0], a[1], a[2]))
        for i, (cx, cz) in enumerate(plant.wheel_positions()):
            f = tuple(sorted(_feature_key(c) for c in plant.features.contacts(cx, cz, g.r)))
            if f != feats_prev[i]:
                changes.append(plant.t)
                feats_prev[i] = f
        if xs[-1] >= fin:
            top = True
            break
    sing = []
    j = 0
    for t in ts:
        while j < len(changes) and changes[j] < t - guard:
            j += 1
        sing.append(j < len(changes) and abs(changes[j] - t) <= guard)
    free = [max(abs(v) for v in row) for row, sg in zip(al, sing, strict=True) if not sg]
    every = [max(abs(v) for v in row) for row in al]
    p99 = sorted(free)[min(len(free) - 1, int(0.99 * len(free)))] if free else 0.0
    return Incompatibility(ts, xs, al, sing, max(free, default=0.0), max(every, default=0.0),
                           top, p99)
