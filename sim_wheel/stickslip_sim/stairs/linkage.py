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

Issue 22: each stairs is climbed over ``seeds`` jitter seeds (the drives sample the plant up
to ``jitter`` late each tick, as ``sim stairs --jitter``), the design's score the mean over
stairs and seeds; what a builder would change (wheel radius up to 100 mm, ground clearance,
wider axle spacing) joins the design space only when asked (:func:`space`); the designs of a
population can be scored on an executor (same scores as in this process).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from stickslip_fw.config import ROBOT_VELOCITY
from stickslip_fw.core.params import PIDParams
from stickslip_fw.core.pid import PIDVelocityController

from stickslip_sim.plants.climb import STUCK_TIME, ClimbWatch, FinishRule
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.design import fourbar
from stickslip_sim.stairs.geometry import GeometryError, RobotGeometry, Stairs

__all__ = ["BUILDER", "JITTER", "SEARCH_SEEDS", "SEARCH_STAIRS", "SHIPPED_SEARCH", "SPACE",
           "START", "ClimbOutcome", "Evaluation", "Param", "build", "climb", "decode",
           "design_point", "encode", "evaluate", "read_history", "robot_header", "robot_toml",
           "search", "search_command", "search_friction", "search_stairs", "space"]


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

#: What a builder would change (issue 22), each only behind its option of :func:`space`:
#: the wheel radius (Table 1's 60 mm up to 100 mm; masses and J kept) and the chassis body's
#: ground clearance; ``spacing`` widens the axle positions' bounds (x2, arm) to these.
BUILDER: dict[str, Param] = {
    "r": Param("r", 0.06, 0.10, "m", "wheel radius"),
    "ground_clearance": Param("ground_clearance", 0.02, 0.15, "m",
                              "chassis underside above the floor (flat start pose)"),
    "x2": Param("x2", 0.30, 0.70, "m", "middle axle x"),
    "arm": Param("arm", 0.15, 0.50, "m", "front arm: front axle x - middle axle x"),
}


def space(radius: bool = False, clearance: bool = False,
          spacing: bool = False) -> tuple[Param, ...]:
    """The design space: :data:`SPACE` (r = 60 mm), with the wheel radius, the ground
    clearance as dimensions and the axle spacing's wider bounds (:data:`BUILDER`) if asked."""
    base = tuple(BUILDER[q.name] if spacing and q.name in ("x2", "arm") else q for q in SPACE)
    extra = tuple(BUILDER[n] for n, on in (("r", radius), ("ground_clearance", clearance))
                  if on)
    return base + extra


#: [s] the search climbs' SYNC sample jitter bound (the convergence study's) and the jitter
#: seeds each stairs is climbed over (issue 22: >= 3)
JITTER = 1e-3
SEARCH_SEEDS = 3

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


def decode(u: Sequence[float], params: Sequence[Param] = SPACE) -> dict[str, float]:
    """A point of ``params`` (default :data:`SPACE`) from unit-cube coordinates (clipped to
    [0, 1])."""
    if len(u) != len(params):
        raise ValueError(f"design: needs {len(params)} coordinates, got {len(u)}")
    return {q.name: q.lo + min(1.0, max(0.0, float(x))) * (q.hi - q.lo)
            for q, x in zip(params, u, strict=True)}


def encode(p: dict[str, float], params: Sequence[Param] = SPACE) -> list[float]:
    """Unit-cube coordinates of a point of ``params`` (KeyError names a missing one)."""
    return [(p[q.name] - q.lo) / (q.hi - q.lo) for q in params]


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
    seed: int = 0  # the jitter's random sequence (no jitter: 0)
    x_end: float = 0.0  # [m] the rear axle's last x (where a stuck climb stuck)


def _tread_height(s: Stairs, x: float, z_axle: float, r: float) -> float:
    """[m] the tread a wheel at (x, z_axle) stands on or above (0 if below the first)."""
    h = 0.0
    for i, xr in enumerate(s.risers()):
        if x >= xr and z_axle >= (i + 1) * s.rise + 0.5 * r:
            h = (i + 1) * s.rise
    return h


def climb(g: RobotGeometry, s: Stairs, friction: FrictionParams, pid: PIDParams | None = None,
          stuck_time: float = STUCK_TIME, max_time: float = 60.0, jitter: float = 0.0,
          seed: int = 0) -> ClimbOutcome:
    """A screening climb: every wheel PID at v_ref on the true wheel speed (10 ms, one tick of
    command delay), as :func:`.design.quick_climb`; ends at the finish line (rear axle past the
    last riser by r), when stuck, or unstable (MuJoCo's warnings, or a wheel above the
    landing by a metre). ``jitter`` [s] > 0: each tick the wheel speeds are sampled up to that
    late (uniform on the plant's step grid, drawn from ``seed`` as ``sim stairs --jitter``
    draws them; the command still applies at the next tick). The score: 1 + 0.2 x (ideal
    time / time) at the top, else 0.8 x the mean over wheels of the height reached / the
    top."""
    from stickslip_sim.stairs.multibody import SimulationUnstableError
    from stickslip_sim.stairs.robot import RobotPlant

    pp = pid if pid is not None else PIDParams(kp=ROBOT_VELOCITY.kp, ki=ROBOT_VELOCITY.ki,
                                               radius=g.r)
    plant = RobotPlant(g, s, friction=friction, sides=1)
    d = plant.data
    ctl = {n: PIDVelocityController(pp) for n in (1, 2, 3)}
    pending = {n: 0.0 for n in (1, 2, 3)}
    steps = round(pp.period / plant.dt)
    jsteps = round(jitter / plant.dt)
    if not 0 <= jsteps < steps:
        raise ValueError(f"jitter: must be in [0, period = {pp.period:g}) s, got {jitter!r}")
    offs = None
    if jsteps > 0:
        import numpy as np

        n_off = math.ceil(max_time / pp.period) + 2
        offs = [int(k) for k in np.random.default_rng(seed).integers(0, jsteps + 1,
                                                                     size=n_off)]
        offs[0] = 0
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
        late = offs[ticks] if offs is not None and ticks < len(offs) else 0
        try:
            if late:
                plant.step_held(applied, late)
            pending = {n: ctl[n].step(plant.omega(n)).torque for n in (1, 2, 3)}
            plant.step_held(applied, steps - late)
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
                        touching / max(ticks, 1), pen, score, seed if jsteps else 0,
                        plant.body()[0])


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
                            "max_penetration": c.max_penetration, "score": c.score,
                            "seed": c.seed, "x_end": c.x_end}
                           for c in self.climbs]}


def read_history(path: str | Path) -> list[Evaluation]:
    """The evaluations a search wrote (``design linkage --out``: one JSON object per line, as
    :meth:`Evaluation.as_dict`), in their order; ValueError (one line naming the file and
    line) for a line that is not one, or a file without any."""
    out: list[Evaluation] = []
    with Path(path).open(encoding="utf-8") as fh:
        for k, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
                climbs = [ClimbOutcome(**{**c, "heights": tuple(c["heights"])})
                          for c in d["climbs"]]
                out.append(Evaluation(int(d["index"]), dict(d["point"]), float(d["score"]),
                                      climbs, d.get("error")))
            except (ValueError, KeyError, TypeError) as exc:
                raise ValueError(f"{path}:{k}: not a design linkage --out line "
                                 f"({type(exc).__name__}: {exc})") from None
    if not out:
        raise ValueError(f"{path}: no evaluated design in it")
    return out


#: The search's defaults (`stickslip design linkage`): the shipped design's seed, budget and
#: population (data/robot_building.toml's header names its exact command).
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


def search_command(seed: int, budget: int, popsize: int | None = None, seeds: int = 1,
                   jitter: float = 0.0, radius: bool = False, clearance: bool = False,
                   spacing: bool = False) -> str:
    """The ``stickslip`` command of a search (what a robot file's header names): every
    option that differs from the CLI's defaults."""
    cmd = f"design linkage --seed {seed} --budget {budget}"
    if popsize is not None and popsize != SHIPPED_SEARCH["popsize"]:
        cmd += f" --popsize {popsize}"
    if seeds != SEARCH_SEEDS:
        cmd += f" --seeds {seeds}"
    if jitter != JITTER:
        cmd += f" --jitter {jitter * 1e3:g}"
    for flag, on in (("--vary-radius", radius), ("--vary-clearance", clearance),
                     ("--wide-spacing", spacing)):
        if on:
            cmd += f" {flag}"
    return cmd


def robot_header(best: Evaluation, seed: int | str, budget: int, friction: FrictionParams,
                 wall: float, r: float = 0.06) -> str:
    """The comment block of a searched robot file: how to reproduce it, its score. ``seed``:
    the CMA-ES seed, or the whole command after ``stickslip`` (:func:`search_command`)."""
    climbs = "; ".join(f"{c.rise * 1e3:.0f}/{c.run * 1e3:.0f} mm {c.outcome}"
                       for c in best.climbs)
    pt = ", ".join(f"{k}={v:.4f}" for k, v in best.point.items())
    cmd = seed if isinstance(seed, str) else f"design linkage --seed {seed} --budget {budget}"
    return (f"The linkage designed for building stairs (issue 15): one side, Table 1's masses, "
            f"r = {r * 1e3:.0f} mm.\nFound by `stickslip {cmd}` "
            f"(CMA-ES, {wall:.0f} s wall): design #{best.index},\nscore {best.score:.6f} at "
            f"mu_s {friction.mu_s:g} / mu_k {friction.mu_k:g} (three-step flights, rise/run: "
            f"{climbs}).\nDesign point: {pt}\nSee docs/robot.md (Building stairs).")


#: [m] the ground clearance a design's linkage is built at before its own is set (below any
#: wheel radius, so the base's centre of mass never decides whether a design can be built)
LOWEST_CLEARANCE = 0.001


def build(point: dict[str, float], base: RobotGeometry | None = None) -> RobotGeometry:
    """The geometry of a design point (GeometryError if it does not close or overlaps); a
    point with ``r`` or ``ground_clearance`` (:func:`space`'s builder dimensions) sets them on
    ``base`` (Table 1's masses and J kept). The clearance is set on the built design, so the
    chassis body's check (its centre of mass above the underside) sees the design's centre of
    mass, not ``base``'s."""
    b = base if base is not None else RobotGeometry()
    gc = point.get("ground_clearance", b.ground_clearance)
    # the lowest clearance while the linkage is built: the underside below any centre of mass
    g = fourbar(base=replace(b, r=point.get("r", b.r), ground_clearance=LOWEST_CLEARANCE),
                **design_point(point))
    return replace(g, ground_clearance=gc)


def evaluate(point: dict[str, float], stairs: Sequence[Stairs], friction: FrictionParams,
             index: int = 0, base: RobotGeometry | None = None,
             pid: PIDParams | None = None, seeds: int = 1, jitter: float = 0.0) -> Evaluation:
    """Score a design on every stairs, each over jitter seeds 0..seeds-1 (``jitter`` [s]; 0:
    one climb per stairs), the mean of the climbs' scores (a design that cannot be built, or
    whose front wheel starts past a first riser, scores -1)."""
    try:
        g = build(point, base)
        front = g.wheels()["w1"][0] + g.r
        for s in stairs:
            if front > s.first_riser - 0.02:
                raise GeometryError(f"w1: the front wheel reaches x = {front:.3f} m, within "
                                    f"2 cm of the first riser at {s.first_riser:.3f} m")
    except GeometryError as exc:
        return Evaluation(index, point, -1.0, error=str(exc))
    if seeds < 1:
        raise ValueError(f"seeds: must be >= 1, got {seeds!r}")
    n = seeds if jitter > 0.0 else 1
    climbs = [climb(g, s, friction, pid, jitter=jitter, seed=k) for s in stairs
              for k in range(n)]
    return Evaluation(index, point, sum(c.score for c in climbs) / len(climbs), climbs)


def _submit(ex: Any, x: Sequence[float], params: Sequence[Param], stairs: Sequence[Stairs],
            friction: FrictionParams, pid: PIDParams | None, seeds: int, jitter: float) -> Any:
    return ex.submit(evaluate, decode(list(x), params), stairs, friction, 0, None, pid, seeds,
                     jitter)


def search(stairs: Sequence[Stairs], friction: FrictionParams, seed: int, budget: int,
           popsize: int = 8, sigma0: float = 0.25, start: dict[str, float] | None = None,
           on_eval: Callable[[Evaluation], None] | None = None,
           pid: PIDParams | None = None, seeds: int = 1, jitter: float = 0.0,
           params: Sequence[Param] = SPACE, executor: Any = None) -> list[Evaluation]:
    """CMA-ES (the ``cma`` package) in the unit cube of ``params`` (default :data:`SPACE`;
    :func:`space`), maximising :func:`evaluate`'s score (over ``seeds`` jitter seeds of
    ``jitter`` [s]); stops once ``budget`` climbs are spent (a design costs one climb per
    stairs and seed). ``seed`` >= 0 seeds CMA-ES (as seed + 1: cma takes 0 as "random").
    ``executor``: scores a population's designs in parallel (None: this process); the same
    designs and scores either way. The start: :data:`START`, r = 60 mm and the default ground
    clearance for the builder's dimensions."""
    import cma

    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
    if seeds < 1:
        raise ValueError(f"seeds: must be >= 1, got {seeds!r}")
    cost = len(stairs) * (seeds if jitter > 0.0 else 1)
    if budget < cost:
        raise ValueError(f"budget: must be >= {cost} climbs (one design), got {budget}")
    p0 = dict(START)
    p0.update({"r": RobotGeometry().r, "ground_clearance": RobotGeometry().ground_clearance})
    if start is not None:
        p0.update(start)
    x0 = encode(p0, params)
    x0 = [min(0.99, max(0.01, v)) for v in x0]
    es = cma.CMAEvolutionStrategy(x0, sigma0, {
        "seed": seed + 1, "popsize": popsize, "bounds": [0.0, 1.0], "verbose": -9,
        "tolfun": 0.0, "tolx": 0.0, "tolflatfitness": 1000, "tolstagnation": 10**6})
    from stickslip_sim.stairs.compare import SerialExecutor

    ex = executor if executor is not None else SerialExecutor()
    out: list[Evaluation] = []
    spent = 0
    while spent + cost <= budget:
        xs = es.ask()
        # scored ahead: as many designs as the budget pays for if every one is built (one
        # that cannot be built costs nothing: then its successors are scored on demand)
        futs: dict[int, Any] = {}
        for j in range(min(len(xs), (budget - spent) // cost)):
            futs[j] = _submit(ex, xs[j], params, stairs, friction, pid, seeds, jitter)
        fit = []
        for i in range(len(xs)):
            if spent + cost > budget:
                break
            if i not in futs:
                futs[i] = _submit(ex, xs[i], params, stairs, friction, pid, seeds, jitter)
            ev = futs[i].result()
            ev.index = len(out)
            spent += len(ev.climbs) if ev.error is None else 0
            out.append(ev)
            if on_eval is not None:
                on_eval(ev)
            fit.append(-ev.score)
        for j, f in futs.items():
            if j >= len(fit):
                f.cancel()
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
