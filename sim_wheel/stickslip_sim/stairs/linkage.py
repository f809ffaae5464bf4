"""A linkage designed for building stairs: CMA-ES over the four-bar, scored by climbs.

The design space is :func:`.design.fourbar`'s (axle positions, pin height and spacing, rocker
lengths and leans, centre of mass, rocker a's stop range), Table 1's masses and r = 60 mm
kept: :data:`SPACE` names each parameter with its bounds. A design is scored by
:func:`evaluate`: screening climbs (every wheel PID at 60 mm/s on the plant's true wheel speed,
the robot's shipped velocity gains; :func:`climb`) over a set of stairs of the sweep family
(several risers and runs, not one stairs), each climb worth 1 + a speed bonus at the top and
otherwise 0.8 x how far up its wheels got. :func:`search` runs the ``cma`` package's CMA-ES in
the unit cube of :data:`SPACE`, seeded (same seed and budget: same designs, same scores), and
hands every evaluated design to a callback (the CLI writes them to a JSON-lines file).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from stickslip_fw.config import ROBOT_VELOCITY
from stickslip_fw.core.params import PIDParams
from stickslip_fw.core.pid import PIDVelocityController

from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.climb import STUCK_TIME, ClimbWatch, FinishRule
from stickslip_sim.stairs.design import fourbar
from stickslip_sim.stairs.geometry import GeometryError, RobotGeometry, Stairs

__all__ = ["SEARCH_STAIRS", "SHIPPED_SEARCH", "SPACE", "START", "ClimbOutcome", "Evaluation",
           "Param", "build", "climb", "decode", "design_point", "encode", "evaluate",
           "robot_header", "robot_toml", "search", "search_friction", "search_stairs"]


@dataclass(frozen=True)
class Param:
    """One design parameter: name, bounds [m or rad], unit."""

    name: str
    lo: float
    hi: float
    unit: str
    doc: str


#: The design space (chassis frame: rear axle at the origin, flat pose).
SPACE: tuple[Param, ...] = (
    Param("x2", 0.30, 0.55, "m", "middle axle x"),
    Param("arm", 0.15, 0.40, "m", "front arm: front axle x - middle axle x"),
    Param("pin", 0.0, 1.0, "-", "pin C's place between x2 - 0.05 and x1 - lc"),
    Param("lc", 0.04, 0.16, "m", "coupler |CD|"),
    Param("hc", 0.0, 0.12, "m", "pins' height above the axles"),
    Param("la", 0.05, 0.20, "m", "rocker a |AC|"),
    Param("lb", 0.05, 0.20, "m", "rocker b |BD|"),
    Param("lean_a", -0.9, 0.9, "rad", "rocker a from vertical (+: pivot forward of its pin)"),
    Param("lean_b", -0.9, 0.9, "rad", "rocker b from vertical"),
    Param("com_x", 0.10, 0.60, "m", "chassis centre of mass x"),
    Param("com_z", 0.0, 0.12, "m", "chassis centre of mass z"),
    Param("stop_lo", 0.03, 1.0, "rad", "rocker a's stop below its start angle"),
    Param("stop_hi", 0.03, 1.0, "rad", "rocker a's stop above its start angle"),
)

#: (rise, run) [m] of the search's stairs, three steps each (a flight: with two, the rear
#: wheel climbs only once the others stand level on the landing), from the building family.
SEARCH_STAIRS: tuple[tuple[float, float], ...] = ((0.14, 0.30), (0.16, 0.28), (0.18, 0.26))


def design_point(p: dict[str, float]) -> dict[str, Any]:
    """:func:`.design.fourbar`'s keyword arguments from a point of :data:`SPACE`."""
    x2, x1, lc = p["x2"], p["x2"] + p["arm"], p["lc"]
    lo, hi = x2 - 0.05, x1 - lc
    return dict(x2=x2, x1=x1, xc=lo + p["pin"] * (hi - lo), lc=lc, hc=p["hc"], la=p["la"],
                lb=p["lb"], lean_a=p["lean_a"], lean_b=p["lean_b"],
                com=(p["com_x"], p["com_z"]), stops=(-p["stop_lo"], p["stop_hi"]))


def decode(u: Sequence[float]) -> dict[str, float]:
    """A point of :data:`SPACE` from unit-cube coordinates (clipped to [0, 1])."""
    if len(u) != len(SPACE):
        raise ValueError(f"design: needs {len(SPACE)} coordinates, got {len(u)}")
    return {q.name: q.lo + min(1.0, max(0.0, float(x))) * (q.hi - q.lo)
            for q, x in zip(SPACE, u, strict=True)}


def encode(p: dict[str, float]) -> list[float]:
    """Unit-cube coordinates of a point of :data:`SPACE` (KeyError names a missing one)."""
    return [(p[q.name] - q.lo) / (q.hi - q.lo) for q in SPACE]


#: CMA-ES's start: the reference robot's design point (data/robot.toml's comment), except pin
#: C's place, mid-span here (0.64 in robot.toml).
START: dict[str, float] = {"x2": 0.464, "arm": 0.203, "pin": 0.5, "lc": 0.05, "hc": 0.029,
                           "la": 0.095, "lb": 0.059, "lean_a": 0.044, "lean_b": -0.753,
                           "com_x": 0.259, "com_z": 0.037, "stop_lo": 0.669, "stop_hi": 0.057}


@dataclass
class ClimbOutcome:
    """One screening climb."""

    rise: float  # [m]
    run: float  # [m]
    outcome: str  # top, stuck, timeout, unstable
    time: float  # [s] plant time at the end
    heights: tuple[float, float, float]  # [m] highest tread each wheel w1, w2, w3 reached
    link_contact: float  # [-] fraction of ticks the chassis or a link touched the stairs
    max_penetration: float  # [m] deepest chassis/link contact with the stairs
    score: float


def _tread_height(s: Stairs, x: float, z_axle: float, r: float) -> float:
    """[m] the tread a wheel at (x, z_axle) stands on or above (0 if below the first)."""
    h = 0.0
    for i, xr in enumerate(s.risers()):
        if x >= xr and z_axle >= (i + 1) * s.rise + 0.5 * r:
            h = (i + 1) * s.rise
    return h


def climb(g: RobotGeometry, s: Stairs, friction: FrictionParams, pid: PIDParams | None = None,
          stuck_time: float = STUCK_TIME, max_time: float = 60.0) -> ClimbOutcome:
    """A screening climb: every wheel PID at v_ref on the true wheel speed (10 ms, one tick of
    command delay), as :func:`.design.quick_climb`; ends at the finish line (rear axle past the
    last riser by r), when stuck, or unstable (MuJoCo's warnings, or a wheel above the
    landing by a metre). The score: 1 + 0.2 x (ideal time / time) at the top, else 0.8 x the
    mean over wheels of the height reached / the top."""
    from stickslip_sim.stairs.multibody import SimulationUnstableError
    from stickslip_sim.stairs.robot import RobotPlant

    pp = pid if pid is not None else PIDParams(kp=ROBOT_VELOCITY.kp, ki=ROBOT_VELOCITY.ki,
                                               radius=g.r)
    plant = RobotPlant(g, s, friction=friction, sides=1)
    d = plant.data
    ctl = {n: PIDVelocityController(pp) for n in (1, 2, 3)}
    pending = {n: 0.0 for n in (1, 2, 3)}
    steps = round(pp.period / plant.dt)
    fin = s.last_riser + g.r
    x0 = plant.body()[0]
    watch = ClimbWatch(FinishRule(fin, stuck_time, 0.005, max_time), x0, plant.t,
                       plant.wheel_heights())
    heights = [0.0, 0.0, 0.0]
    touching = ticks = 0
    pen = 0.0
    outcome = "timeout"
    while plant.t < max_time:
        applied = pending
        pending = {n: ctl[n].step(plant.omega(n)).torque for n in (1, 2, 3)}
        try:
            plant.step_held(applied, steps)
        except SimulationUnstableError:
            outcome = "unstable"
            break
        ticks += 1
        if d.ncon:
            touching += 1
            pen = max(pen, max(-float(d.contact[i].dist) for i in range(d.ncon)))
        for i, (x, z) in enumerate(plant.wheel_positions()):
            heights[i] = max(heights[i], _tread_height(s, x, z, g.r))
            if z > s.top + 1.0 or not math.isfinite(z):
                outcome = "unstable"
        if outcome == "unstable":
            break
        done = watch.update(plant.t, plant.body()[0], plant.wheel_heights())
        if done is not None:
            outcome = done
            break
    if outcome == "top":
        ideal = (fin - x0) / pp.v_ref
        score = 1.0 + 0.2 * min(1.0, ideal / max(plant.t, 1e-9))
    elif outcome == "unstable":
        score = 0.0
    else:
        score = 0.8 * sum(heights) / (3.0 * s.top)
    return ClimbOutcome(s.rise, s.run, outcome, plant.t, (heights[0], heights[1], heights[2]),
                        touching / max(ticks, 1), pen, score)


@dataclass
class Evaluation:
    """One evaluated design: its point, the climbs and the score (mean of the climbs')."""

    index: int
    point: dict[str, float]
    score: float
    climbs: list[ClimbOutcome] = field(default_factory=list)
    error: str | None = None  # why the design could not be built

    def as_dict(self) -> dict[str, Any]:
        return {"index": self.index, "score": self.score, "point": self.point,
                "error": self.error,
                "climbs": [{"rise": c.rise, "run": c.run, "outcome": c.outcome,
                            "time": c.time, "heights": list(c.heights),
                            "link_contact": c.link_contact,
                            "max_penetration": c.max_penetration, "score": c.score}
                           for c in self.climbs]}


#: The shipped design's search (data/robot_building.toml): `stickslip design linkage --seed 0`.
SHIPPED_SEARCH: dict[str, int] = {"seed": 1, "budget": 330, "popsize": 10}


def search_friction(mu_s: float | None = None, mu_k: float | None = None) -> FrictionParams:
    """The search climbs' friction: the building stairs' unless given (ValueError if
    mu_k >= mu_s)."""
    from dataclasses import replace

    from stickslip_sim.stairs.catalog import resolve_stairs

    ns = resolve_stairs("building")
    s, k = (mu_s if mu_s is not None else ns.mu_s), (mu_k if mu_k is not None else ns.mu_k)
    if not 0.0 < k < s:
        raise ValueError(f"mu_k: must be in (0, mu_s = {s:g}), got {k:g}")
    return replace(FrictionParams(), mu_s=s, mu_k=k)


def search_stairs(base: Stairs | None = None,
                  pairs: Sequence[tuple[float, float]] = SEARCH_STAIRS, steps: int = 3,
                  landing: float = 0.8) -> list[Stairs]:
    """The search's stairs: ``base`` (default the building stairs) with each (rise, run) [m],
    ``steps`` steps."""
    from dataclasses import replace

    from stickslip_sim.stairs.catalog import resolve_stairs

    b = base if base is not None else resolve_stairs("building").stairs
    return [replace(b, rise=h, run=w, steps=steps, landing=landing) for h, w in pairs]


def robot_header(best: Evaluation, seed: int, budget: int, friction: FrictionParams,
                 wall: float) -> str:
    """The comment block of a searched robot file: how to reproduce it, its score."""
    climbs = "; ".join(f"{c.rise * 1e3:.0f}/{c.run * 1e3:.0f} mm {c.outcome}"
                       for c in best.climbs)
    pt = ", ".join(f"{k}={v:.4f}" for k, v in best.point.items())
    return (f"The linkage designed for building stairs (issue 15): one side, Table 1's masses, "
            f"r = 60 mm.\nFound by `stickslip design linkage --seed {seed} --budget {budget}` "
            f"(CMA-ES, {wall:.0f} s wall): design #{best.index},\nscore {best.score:.6f} at "
            f"mu_s {friction.mu_s:g} / mu_k {friction.mu_k:g} (three-step flights, rise/run: "
            f"{climbs}).\nDesign point: {pt}\nSee docs/robot.md (Building stairs).")


def build(point: dict[str, float], base: RobotGeometry | None = None) -> RobotGeometry:
    """The geometry of a design point (GeometryError if it does not close or overlaps)."""
    return fourbar(base=base, **design_point(point))


def evaluate(point: dict[str, float], stairs: Sequence[Stairs], friction: FrictionParams,
             index: int = 0, base: RobotGeometry | None = None,
             pid: PIDParams | None = None) -> Evaluation:
    """Score a design on every stairs (a design that cannot be built, or whose front wheel
    starts past a first riser, scores -1)."""
    try:
        g = build(point, base)
        front = g.wheels()["w1"][0] + g.r
        for s in stairs:
            if front > s.first_riser - 0.02:
                raise GeometryError(f"w1: the front wheel reaches x = {front:.3f} m, within "
                                    f"2 cm of the first riser at {s.first_riser:.3f} m")
    except GeometryError as exc:
        return Evaluation(index, point, -1.0, error=str(exc))
    climbs = [climb(g, s, friction, pid) for s in stairs]
    return Evaluation(index, point, sum(c.score for c in climbs) / len(climbs), climbs)


def search(stairs: Sequence[Stairs], friction: FrictionParams, seed: int, budget: int,
           popsize: int = 8, sigma0: float = 0.25, start: dict[str, float] | None = None,
           on_eval: Callable[[Evaluation], None] | None = None,
           pid: PIDParams | None = None) -> list[Evaluation]:
    """CMA-ES (the ``cma`` package) in the unit cube of :data:`SPACE`, maximising
    :func:`evaluate`'s score; stops once ``budget`` climbs are spent (a design costs one climb
    per stairs). ``seed`` >= 0 seeds CMA-ES (as seed + 1: cma takes 0 as "random")."""
    import cma

    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    if budget < len(stairs):
        raise ValueError(f"budget: must be >= {len(stairs)} climbs (one design), got {budget}")
    x0 = encode(start if start is not None else START)
    x0 = [min(0.99, max(0.01, v)) for v in x0]
    es = cma.CMAEvolutionStrategy(x0, sigma0, {
        "seed": seed + 1, "popsize": popsize, "bounds": [0.0, 1.0], "verbose": -9,
        "tolfun": 0.0, "tolx": 0.0, "tolflatfitness": 1000, "tolstagnation": 10**6})
    out: list[Evaluation] = []
    spent = 0
    while spent + len(stairs) <= budget:
        xs = es.ask()
        fit = []
        for x in xs:
            if spent + len(stairs) > budget:
                break
            ev = evaluate(decode(list(x)), stairs, friction, len(out), pid=pid)
            spent += len(ev.climbs) if ev.error is None else 0
            out.append(ev)
            if on_eval is not None:
                on_eval(ev)
            fit.append(-ev.score)
        if len(fit) < len(xs):
            break
        es.tell(xs, fit)
    return out


def _fmt(v: float) -> str:
    return repr(float(v))


def robot_toml(g: RobotGeometry, header: str) -> str:
    """A ``[robot]`` TOML file of a geometry (angles in degrees), ``header`` as comments."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    lines.append("[robot]")
    for name in ("r", "J", "B", "wheel_mass", "chassis_mass"):
        lines.append(f"{name} = {_fmt(getattr(g, name))}")
    lines.append(f"chassis_com = [{_fmt(g.chassis_com[0])}, {_fmt(g.chassis_com[1])}]")
    lines.append(f"chassis_inertia = {_fmt(g.chassis_inertia)}")
    for name in ("w3", "A", "B_pivot"):
        v = getattr(g, name)
        lines.append(f"{name} = [{_fmt(v[0])}, {_fmt(v[1])}]")
    for name in ("rocker_a", "rocker_b", "coupler"):
        lines.append(f"{name} = {_fmt(getattr(g, name))}")
    lines.append(f"rocker_a_angle = {_fmt(math.degrees(g.rocker_a_angle))}  # [deg]")
    lines.append(f"branch = {g.branch}")
    for name in ("w2_uv", "w1_uv"):
        v = getattr(g, name)
        lines.append(f"{name} = [{_fmt(v[0])}, {_fmt(v[1])}]")
    lines.append(f"rocker_mass = {_fmt(g.rocker_mass)}")
    lines.append(f"bogie_mass = {_fmt(g.bogie_mass)}")
    lines.append(f"stops = [{_fmt(math.degrees(g.stops[0]))}, {_fmt(math.degrees(g.stops[1]))}]"
                 "  # [deg]")
    lines.append(f"chassis_x = [{_fmt(g.chassis_x[0])}, {_fmt(g.chassis_x[1])}]")
    lines.append(f"chassis_top = {_fmt(g.chassis_top)}")
    lines.append(f"ground_clearance = {_fmt(g.ground_clearance)}")
    lines.append(f"link_radius = {_fmt(g.link_radius)}")
    lines.append(f"body_mu = {_fmt(g.body_mu)}")
    return "\n".join(lines) + "\n"
