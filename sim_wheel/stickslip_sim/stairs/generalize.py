"""Tuning on the training scenarios, judging on the held-out ones (issue 16).

A :class:`Contender` is a controller layout with its parameters: the velocity baseline (a
PID per wheel: front, middle, rear) or traction control (``traction`` with a front PID,
or ``traction-all``). :func:`tune` gives a contender family the same optimizer (CMA-ES, the
``cma`` package, seeded) and the same number of climbs on the training scenarios
(perturbation seed 0 of each); its cost is the mean over the scenarios of
``(slip / slip_ref + work / work_ref) / 2`` (ref: the shipped tuned PID's climb of that
scenario), :data:`STUCK_COST` for a climb that does not reach the top. :func:`judge` runs
contenders on scenarios over their perturbation seeds; :func:`report` pairs a traction
contender with the baseline per scenario and seed (medians over seeds, the fraction of
seeds won, Wilcoxon signed-rank tests over scenarios x seeds of the log ratios).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

from stickslip_fw.core.params import PIDParams, TractionParams, replace_validated

from stickslip_sim.stairs.compare import METRICS, ClimbSpec, Controller, Progress, run_many
from stickslip_sim.stairs.suite import Scenario

__all__ = ["PID_FAMILY", "STUCK_COST", "Contender", "Family", "TuneResult", "judge",
           "pid_contender", "report", "tune"]

#: the cost of a climb that does not reach the top (a reached top costs about 1)
STUCK_COST = 4.0


@dataclass(frozen=True)
class Contender:
    """A controller layout and its parameters (picklable).

    ``wheel_pids``: front, middle, rear wheel PIDs (velocity: all three; traction: the
    front's; traction-all: none used). ``traction``: the traction wheels' parameters, or
    with ``derive`` (``"module:function"``) a function ``f(robot, stairs, v_ref, period,
    free) -> TractionParams`` that makes them from what the design phase knows
    (:meth:`.suite.Scenario.design`: the robot file and its target stairs; the speed) and
    the ``free`` (name, value) pairs.
    """

    name: str
    layout: Controller
    wheel_pids: tuple[PIDParams, ...] = ()
    traction: TractionParams = field(default_factory=TractionParams)
    derive: str = ""
    free: tuple[tuple[str, float], ...] = ()

    def spec(self, sc: Scenario, seed: int) -> ClimbSpec:
        """The climb of this contender on perturbation ``seed`` of ``sc``."""
        scn = sc.stairs_scenario(seed)
        r = scn.geometry.r
        if self.derive:
            robot, stairs = sc.design()
            tp = _deriver(self.derive)(robot, stairs, sc.v_ref, scn.period, dict(self.free))
        else:
            tp = self.traction
        tp = replace_validated(tp, v_ref=sc.v_ref, radius=r, period=scn.period)
        pids = tuple(replace_validated(p, v_ref=sc.v_ref, radius=r, period=scn.period)
                     for p in (self.wheel_pids or (PIDParams(),) * 3))
        return ClimbSpec(self.layout, scn, tp, pids[0], f"{self.name}|{sc.name}|{seed}", pids)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "layout": self.layout}
        if self.layout != "traction-all":
            out["wheel_pids"] = [{"kp": p.kp, "ki": p.ki, "kd": p.kd} for p in self.wheel_pids]
        if self.layout != "velocity":
            if self.derive:
                out["derive"] = self.derive
                out["free"] = dict(self.free)
            else:
                out["traction"] = {k: getattr(getattr(self.traction, k), "value",
                                              getattr(self.traction, k))
                                   for k in self.traction.__dataclass_fields__}
        return out


Deriver = Callable[[Any, Any, float, float, dict[str, float]], TractionParams]


def _deriver(path: str) -> Deriver:
    import importlib

    mod, _, name = path.partition(":")
    try:
        fn: Deriver = getattr(importlib.import_module(mod), name)
    except (ImportError, AttributeError):
        raise ValueError(f"derive: no function {path!r}") from None
    return fn


def pid_contender(name: str, gains: Sequence[tuple[float, float]],
                  base: PIDParams | None = None) -> Contender:
    """The velocity baseline with per-wheel (kp, ki) [Nm s/rad, Nm/rad] (front, middle,
    rear)."""
    b = base if base is not None else PIDParams()
    return Contender(name, "velocity",
                     tuple(replace_validated(b, kp=kp, ki=ki) for kp, ki in gains))


@dataclass(frozen=True)
class Family:
    """A contender family for :func:`tune`: ``names`` with their starting values and
    bounds; ``log``: searched in log space (all positive)."""

    kind: str
    names: tuple[str, ...]
    x0: tuple[float, ...]
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    log: bool = True
    make: Callable[[dict[str, float]], Contender] | None = None

    def encode(self, values: Sequence[float]) -> list[float]:
        """Values -> the unit cube the search runs in."""
        out = []
        for v, lo, hi in zip(values, self.lo, self.hi, strict=True):
            if self.log:
                out.append((math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo)))
            else:
                out.append((v - lo) / (hi - lo))
        return out

    def decode(self, u: Sequence[float]) -> dict[str, float]:
        out = {}
        for n, x, lo, hi in zip(self.names, u, self.lo, self.hi, strict=True):
            x = min(1.0, max(0.0, float(x)))
            v = (math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo))) if self.log
                 else lo + x * (hi - lo))
            out[n] = float(f"{v:.4g}")
        return out

    def contender(self, values: dict[str, float]) -> Contender:
        if self.make is None:
            raise ValueError(f"{self.kind}: no contender maker")
        return self.make(values)


def _pid_make(v: dict[str, float]) -> Contender:
    return pid_contender("velocity_pid", [(v[f"kp{i}"], v[f"ki{i}"]) for i in (1, 2, 3)])


#: per-wheel PID gains (front 1, middle 2, rear 3): kp [Nm s/rad], ki [Nm/rad]; start at the
#: shipped tuned gains (data/baseline.toml: kp 0.74, ki 3)
PID_FAMILY = Family("velocity_pid", ("kp1", "ki1", "kp2", "ki2", "kp3", "ki3"),
                    (0.74, 3.0) * 3, (0.05, 0.1) * 3, (10.0, 60.0) * 3, True, _pid_make)


def climb_cost(r: dict[str, Any], ref: dict[str, Any]) -> float:
    """One climb's cost against the reference climb of its scenario (see the module doc)."""
    if not r["top"]:
        return STUCK_COST
    t, rt = r["totals"], ref["totals"]
    return 0.5 * (float(t["slip_distance"]) / max(float(rt["slip_distance"]), 1e-6)
                  + float(t["contact_work"]) / max(float(rt["contact_work"]), 1e-6))


@dataclass
class TuneResult:
    """What :func:`tune` found: the best contender, its values and cost, every evaluation."""

    family: str
    best: Contender
    values: dict[str, float]
    cost: float
    climbs: int
    history: list[dict[str, Any]]  # {"index", "values", "cost", "costs" per scenario, ...}

    def as_dict(self) -> dict[str, Any]:
        return {"family": self.family, "best": self.best.as_dict(), "values": self.values,
                "cost": self.cost, "climbs": self.climbs, "evaluations": len(self.history)}


def tune(family: Family, scenarios: Sequence[Scenario], refs: Sequence[dict[str, Any]],
         budget: int, seed: int, executor: Executor, *, popsize: int | None = None,
         sigma0: float = 0.2, progress: Progress | None = None,
         on_eval: Callable[[dict[str, Any]], None] | None = None) -> TuneResult:
    """CMA-ES over ``family`` on ``scenarios`` (perturbation seed 0 each), minimising the
    mean :func:`climb_cost` against ``refs`` (one climb per scenario, same order), until
    ``budget`` climbs are spent (an evaluation costs one climb per scenario). A generation's
    climbs go to ``executor`` together."""
    import cma

    n = len(scenarios)
    if n == 0 or len(refs) != n:
        raise ValueError("tune: needs scenarios and one reference climb for each")
    if budget < n:
        raise ValueError(f"budget: must be >= {n} climbs (one evaluation), got {budget}")
    opts: dict[str, Any] = {"seed": seed + 1, "bounds": [0.0, 1.0], "verbose": -9,
                            "tolfun": 0.0, "tolx": 0.0, "tolflatfitness": 1000,
                            "tolstagnation": 10**6}
    if popsize is not None:
        opts["popsize"] = popsize
    es = cma.CMAEvolutionStrategy([min(0.99, max(0.01, u)) for u in family.encode(family.x0)],
                                  sigma0, opts)
    history: list[dict[str, Any]] = []
    spent = 0
    total = (budget // n) * n
    if progress is not None:
        progress(0, total)
    while spent + n <= budget:
        xs = es.ask()
        k = min(len(xs), (budget - spent) // n)
        vals = [family.decode(list(x)) for x in xs[:k]]
        specs = [family.contender(v).spec(sc, 0) for v in vals for sc in scenarios]
        done0 = spent

        def prog(d: int, _t: int, done0: int = done0) -> None:
            if progress is not None:
                progress(done0 + d, total)

        res = run_many(specs, executor, prog)
        spent += len(specs)
        fit = []
        for i, v in enumerate(vals):
            rs = res[i * n:(i + 1) * n]
            costs = [climb_cost(r, ref) for r, ref in zip(rs, refs, strict=True)]
            c = sum(costs) / n
            ev = {"index": len(history), "values": v, "cost": c, "costs": costs,
                  "top": sum(r["top"] for r in rs)}
            history.append(ev)
            if on_eval is not None:
                on_eval(ev)
            fit.append(c)
        if k < len(xs):
            break
        es.tell(xs, fit)
    best = min(history, key=lambda e: e["cost"])
    return TuneResult(family.kind, family.contender(best["values"]), best["values"],
                      best["cost"], spent, history)


def judge(contenders: Sequence[Contender], scenarios: Sequence[Scenario], executor: Executor,
          seeds: int | None = None, progress: Progress | None = None
          ) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """Every contender on every scenario over its perturbation seeds (or ``seeds``):
    ``{contender: {scenario: [run_climb dict per seed]}}``."""
    jobs = [(c.name, sc.name, s) for c in contenders for sc in scenarios
            for s in range(seeds if seeds is not None else sc.seeds)]
    by = {c.name: c for c in contenders}
    scs = {sc.name: sc for sc in scenarios}
    res = run_many([by[c].spec(scs[n], s) for c, n, s in jobs], executor, progress)
    out: dict[str, dict[str, list[dict[str, Any]]]] = {c.name: {} for c in contenders}
    for (c, n, _s), r in zip(jobs, res, strict=True):
        out[c].setdefault(n, []).append(r)
    return out


def _median(v: Sequence[float]) -> float | None:
    return statistics.median(v) if v else None


def _red(t: float | None, b: float | None) -> float | None:
    if t is None or b is None or b <= 0:
        return None
    return 100.0 * (1.0 - t / b)


def _quartiles(v: Sequence[float]) -> list[float] | None:
    """[25th, 75th] percentile (linear interpolation), None without values."""
    if not v:
        return None
    import numpy as np

    q = np.percentile(np.asarray(v, dtype=float), [25.0, 75.0])
    return [float(q[0]), float(q[1])]


def _side(runs: Sequence[dict[str, Any]], idx: Sequence[int]) -> dict[str, Any]:
    """Medians over the seeds ``idx`` (totals, per wheel, arrival), the totals' spread over
    them (``totals_range``: [min, max]) and the outcomes."""
    pick = [runs[i] for i in idx]
    out: dict[str, Any] = {"outcomes": [r["outcome"] for r in runs],
                           "top_fraction": sum(r["top"] for r in runs) / len(runs)}
    out["totals"] = {k: _median([r["totals"][k] for r in pick]) for k in METRICS}
    out["totals_range"] = {k: ([min(r["totals"][k] for r in pick),
                                max(r["totals"][k] for r in pick)] if pick else None)
                           for k in METRICS}
    out["wheels"] = {w: {k: _median([r["wheels"][w][k] for r in pick]) for k in METRICS}
                     for w in ("1", "2", "3")}
    out["arrival"] = _median([r["time"] for r in pick])
    return out


def report(scenarios: Sequence[Scenario], runs: dict[str, dict[str, list[dict[str, Any]]]],
           traction: str, baseline: str, upper: str | None = None) -> dict[str, Any]:
    """The held-out figures of ``traction`` against ``baseline`` (and, reported only, the
    PID re-tuned per scenario ``upper``). Top-level keys: ``scenarios``, ``seeds``,
    ``won_both_fraction`` (of the scenarios where the baseline reaches the top on a seed:
    traction at the top on every such seed and its median slip and median work lower),
    ``median_slip_reduction_pct``, ``median_work_reduction_pct`` (medians over those
    scenarios of the reductions of the medians over seeds), ``stuck_where_baseline_climbs``
    (scenario x seed pairs), ``p_value_slip``, ``p_value_work`` (one-sided Wilcoxon
    signed-rank over the scenario x seed pairs where both reached the top, of
    log(traction / baseline): is traction's figure lower), spreads (``*_iqr_pct``: the 25th
    and 75th percentile over the judged scenarios and over the pairs; per scenario
    ``seeds_reduction_range_pct`` and each side's ``totals_range``), ``per_scenario``,
    ``losses``.
    """
    from scipy.stats import wilcoxon

    rows = []
    pairs_slip: list[float] = []
    pairs_work: list[float] = []
    stuck = 0
    for sc in scenarios:
        t_runs, b_runs = runs[traction][sc.name], runs[baseline][sc.name]
        both = [i for i, (t, b) in enumerate(zip(t_runs, b_runs, strict=True))
                if t["top"] and b["top"]]
        stuck_here = sum(1 for t, b in zip(t_runs, b_runs, strict=True)
                         if b["top"] and not t["top"])
        stuck += stuck_here
        won_seeds = sum(1 for i in both
                        if t_runs[i]["totals"]["slip_distance"]
                        < b_runs[i]["totals"]["slip_distance"]
                        and t_runs[i]["totals"]["contact_work"]
                        < b_runs[i]["totals"]["contact_work"])
        seed_red: dict[str, list[float]] = {"slip": [], "work": []}
        for i in both:
            t, b = t_runs[i]["totals"], b_runs[i]["totals"]
            pairs_slip.append(math.log(t["slip_distance"] / b["slip_distance"]))
            pairs_work.append(math.log(t["contact_work"] / b["contact_work"]))
            seed_red["slip"].append(100.0 * (1.0 - t["slip_distance"] / b["slip_distance"]))
            seed_red["work"].append(100.0 * (1.0 - t["contact_work"] / b["contact_work"]))
        ts, bs = _side(t_runs, both), _side(b_runs, both)
        row: dict[str, Any] = {"name": sc.name, "factors": sc.as_dict(), "traction": ts,
                               "baseline": bs, "both_top_seeds": len(both),
                               "baseline_top_seeds": sum(r["top"] for r in b_runs),
                               "stuck_where_baseline_climbs": stuck_here,
                               "won_seeds_fraction": won_seeds / len(both) if both else None,
                               #: [min, max] over the seeds of the per-seed reductions [%]
                               "seeds_reduction_range_pct": {
                                   k: [min(v), max(v)] if v else None
                                   for k, v in seed_red.items()}}
        row["slip_reduction_pct"] = _red(ts["totals"]["slip_distance"],
                                         bs["totals"]["slip_distance"])
        row["work_reduction_pct"] = _red(ts["totals"]["contact_work"],
                                         bs["totals"]["contact_work"])
        row["wheels_reduction_pct"] = {
            w: {k: _red(ts["wheels"][w][k], bs["wheels"][w][k]) for k in METRICS}
            for w in ("1", "2", "3")}
        row["won_both"] = bool(
            row["baseline_top_seeds"] > 0 and stuck_here == 0 and both
            and (row["slip_reduction_pct"] or 0.0) > 0 and (row["work_reduction_pct"] or 0.0) > 0)
        if upper is not None:
            u_runs = runs[upper][sc.name]
            ub = [i for i, (t, u) in enumerate(zip(t_runs, u_runs, strict=True))
                  if t["top"] and u["top"]]
            us, tu = _side(u_runs, ub), _side(t_runs, ub)
            row["vs_pid_upper"] = {
                "top_fraction": us["top_fraction"],
                "slip_reduction_pct": _red(tu["totals"]["slip_distance"],
                                           us["totals"]["slip_distance"]),
                "work_reduction_pct": _red(tu["totals"]["contact_work"],
                                           us["totals"]["contact_work"])}
        rows.append(row)
    judged = [r for r in rows if r["baseline_top_seeds"] > 0]
    slip_red = [r["slip_reduction_pct"] for r in judged if r["slip_reduction_pct"] is not None]
    work_red = [r["work_reduction_pct"] for r in judged if r["work_reduction_pct"] is not None]

    def p(vals: list[float]) -> float | None:
        if len(vals) < 2 or all(v == 0 for v in vals):
            return None
        return float(wilcoxon(vals, alternative="less").pvalue)

    out: dict[str, Any] = {
        "scenarios": len(scenarios),
        "seeds": max((len(runs[baseline][sc.name]) for sc in scenarios), default=0),
        "judged_scenarios": len(judged),
        "won_both_fraction": (sum(r["won_both"] for r in judged) / len(judged)
                              if judged else None),
        "median_slip_reduction_pct": _median(slip_red),
        "median_work_reduction_pct": _median(work_red),
        "stuck_where_baseline_climbs": stuck,
        "p_value_slip": p(pairs_slip), "p_value_work": p(pairs_work),
        "pairs": len(pairs_slip),
        #: spreads: [25th, 75th] percentile over the judged scenarios of their reductions,
        #: and over the scenario x seed pairs of the per-pair reductions [%]
        "slip_reduction_iqr_pct": _quartiles(slip_red),
        "work_reduction_iqr_pct": _quartiles(work_red),
        "pair_slip_reduction_iqr_pct": _quartiles([100.0 * (1.0 - math.exp(x))
                                                   for x in pairs_slip]),
        "pair_work_reduction_iqr_pct": _quartiles([100.0 * (1.0 - math.exp(x))
                                                   for x in pairs_work]),
        "neither_climbs": [r["name"] for r in rows if r["baseline_top_seeds"] == 0
                           and r["traction"]["top_fraction"] == 0],
        "only_traction_climbs": [r["name"] for r in rows if r["baseline_top_seeds"] == 0
                                 and r["traction"]["top_fraction"] > 0],
        "losses": [{"name": r["name"], "slip_reduction_pct": r["slip_reduction_pct"],
                    "work_reduction_pct": r["work_reduction_pct"],
                    "stuck_where_baseline_climbs": r["stuck_where_baseline_climbs"],
                    "traction_outcomes": r["traction"]["outcomes"],
                    "baseline_outcomes": r["baseline"]["outcomes"]}
                   for r in judged if not r["won_both"]],
        "per_scenario": rows,
    }
    if upper is not None:
        out["vs_pid_upper"] = upper_summary(rows)
    return out


def upper_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Traction control against PID's upper bound over the scenarios where both reached the
    top on a seed: the medians of the reductions [%] and the counts."""
    vu = [r["vs_pid_upper"] for r in rows if r["vs_pid_upper"]["slip_reduction_pct"] is not None]
    return {"scenarios": len(vu),
            "median_slip_reduction_pct": _median([v["slip_reduction_pct"] for v in vu]),
            "median_work_reduction_pct": _median([v["work_reduction_pct"] for v in vu
                                                  if v["work_reduction_pct"] is not None]),
            "won_both": sum(1 for v in vu if v["slip_reduction_pct"] > 0
                            and (v["work_reduction_pct"] or 0.0) > 0),
            "upper_climbs_where_traction_does_not": [
                r["name"] for r in rows if r["vs_pid_upper"]["top_fraction"] > 0
                and r["traction"]["top_fraction"] == 0]}


# --------------------------------------------------------------------------- traction families


def governed_params(robot: Any, stairs: Any, v_ref: float, period: float,
                    free: dict[str, float]) -> TractionParams:
    """The shipped governed traction parameters (the robot config's) with ``free`` set (the
    robot and stairs are not used: they were designed for today's robot)."""
    from stickslip_fw.config import default_config

    tp: TractionParams = replace_validated(default_config().traction, **free)
    return tp


@dataclass(frozen=True)
class _TractionMaker:
    kind: str
    layout: Controller
    derive: str
    front: tuple[float, float] | None  # the front PID's (kp, ki) in the traction layout

    def __call__(self, v: dict[str, float]) -> Contender:
        free = {k: x for k, x in v.items() if k not in ("front_kp", "front_ki")}
        pids: tuple[PIDParams, ...] = ()
        if self.layout == "traction":
            kp = v.get("front_kp", self.front[0] if self.front else 0.74)
            ki = v.get("front_ki", self.front[1] if self.front else 3.0)
            pids = (replace_validated(PIDParams(), kp=kp, ki=ki),) * 3
        return Contender(self.kind, self.layout, pids, derive=self.derive,
                         free=tuple(sorted(free.items())))


#: the governed variant's four most sensitive parameters (issue 16: gov_kp +-20 % moved
#: slip +57 %, k_slow -20 % +40 %), on every wheel; starting at the shipped values
GOVERNED_FAMILY = Family(
    "traction_governed", ("gov_kp", "gov_ki", "k_slow", "release"),
    (1.0, 3.0, 1.0, 0.7), (0.1, 0.3, 0.1, 0.3), (10.0, 30.0, 10.0, 1.0), True,
    _TractionMaker("traction_governed", "traction-all",
                   "stickslip_sim.stairs.generalize:governed_params", None))

def _selfcal_family() -> Family:
    from stickslip_sim.stairs.param_design import FREE_PARAMS

    return Family("traction_selfcal", tuple(f.name for f in FREE_PARAMS),
                  tuple(f.default for f in FREE_PARAMS),
                  tuple(f.bounds[0] for f in FREE_PARAMS),
                  tuple(f.bounds[1] for f in FREE_PARAMS), True,
                  _TractionMaker("traction_selfcal", "traction",
                                 "stickslip_sim.stairs.param_design:selfcal_params", None))


#: The self-calibrating variant (``variant = "selfcal"``): every parameter derived from the
#: robot file (``param_design.derive_selfcal``) but its four free ones, in Table 3's layout
#: (the front wheel on the tuned PID's front gains, so the two contenders differ only on the
#: middle and rear wheels)
SELFCAL_FAMILY = _selfcal_family()

#: the contender families ``design suite-tune`` knows; the default: the PID and selfcal
FAMILIES: dict[str, Family] = {f.kind: f for f in (PID_FAMILY, SELFCAL_FAMILY,
                                                   GOVERNED_FAMILY)}
DEFAULT_FAMILIES = ("velocity_pid", "traction_selfcal")


# --------------------------------------------------------------------------- tuned file


def tuned_toml(results: Sequence[TuneResult], header: str) -> str:
    """The tuned contenders as TOML (one ``[contender.NAME]`` table each), ``header`` as
    comments."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]
    for r in results:
        c = r.best
        lines += ["", f'[contender.{c.name}]', f'family = "{r.family}"',
                  f'layout = "{c.layout}"', f"cost = {r.cost!r}  # mean over the training set",
                  f"climbs = {r.climbs}"]
        lines.append("values = {" + ", ".join(f"{k} = {v!r}" for k, v in r.values.items())
                     + "}")
        if c.layout == "traction" and c.wheel_pids:
            lines.append(f"front = [{c.wheel_pids[0].kp!r}, {c.wheel_pids[0].ki!r}]"
                         "  # the front wheel's PID (kp, ki): the tuned PID's")
    return "\n".join(lines) + "\n"


def load_tuned(path: Any) -> dict[str, Contender]:
    """The contenders of a tuned file (see :func:`tuned_toml`), rebuilt from their family and
    values. ValueError (one line) if bad."""
    from pathlib import Path

    from stickslip_fw.tomlfile import number, numbers, read_toml, table

    p = Path(path)
    data = read_toml(p)
    if "contender" not in data:
        raise ValueError(f"{p}: needs [contender.NAME] tables")
    tables = table(data["contender"], f"{p}: contender")
    if not tables:
        raise ValueError(f"{p}: needs [contender.NAME] tables")
    out = {}
    for name, t in tables.items():
        where = f"{p}: [contender.{name}]"
        t = table(t, where)
        unknown = sorted(set(t) - {"family", "values", "front", "cost", "climbs", "layout"})
        if unknown:
            raise ValueError(f"{where} {unknown[0]}: unknown key (known: family, values, "
                             "front, and the figures cost, climbs, layout)")
        fam = FAMILIES.get(t["family"]) if isinstance(t.get("family"), str) else None
        if fam is None:
            raise ValueError(f"{where} family: must be one of "
                             f"{', '.join(FAMILIES)}, got {t.get('family')!r}")
        vals = table(t.get("values"), f"{where} values")
        if set(vals) != set(fam.names):
            raise ValueError(f"{where} values: must set {', '.join(fam.names)}")
        nums = {k: number(v, f"{where} values.{k}") for k, v in vals.items()}
        if "front" in t:
            kp, ki = numbers(t["front"], 2, f"{where} front", positive=True)
            fam = with_front(fam, (kp, ki))
        try:
            c = fam.contender(nums)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{where} values: {str(exc).splitlines()[0]}") from None
        out[name] = replace_name(c, name)
    return out


def with_front(fam: Family, front: tuple[float, float]) -> Family:
    """A traction family whose front wheel (``traction`` layout) runs the PID ``front``
    (kp [Nm s/rad], ki [Nm/rad])."""
    from dataclasses import replace

    if not isinstance(fam.make, _TractionMaker):
        raise ValueError(f"{fam.kind}: not a traction family")
    return replace(fam, make=replace(fam.make, front=front))


def replace_name(c: Contender, name: str) -> Contender:
    """``c`` under another name."""
    from dataclasses import replace

    return replace(c, name=name)


# --------------------------------------------------------------------------- a suite's run


def run_suite(scenarios: Sequence[Scenario], baseline: Contender, traction: Contender,
              executor: Executor, *, seeds: int | None = None, pid_upper_budget: int = 0,
              tune_seed: int = 1, progress: Progress | None = None) -> dict[str, Any]:
    """:func:`report` of ``traction`` against ``baseline`` on ``scenarios`` over their seeds;
    with ``pid_upper_budget`` > 0 also PID's upper bound: per scenario, the per-wheel PID
    re-tuned on that scenario (seed 0, that many climbs, from the baseline's gains), judged
    on its seeds (reported, not the pass mark)."""
    from dataclasses import replace

    if baseline.name == traction.name:
        raise ValueError("run_suite: the contenders need different names")
    runs = judge([baseline, traction], scenarios, executor, seeds, progress)
    upper_name = None
    uppers: dict[str, dict[str, Any]] = {}
    if pid_upper_budget > 0:
        if baseline.layout != "velocity" or len(baseline.wheel_pids) != 3:
            raise ValueError("pid upper bound: the baseline must be a per-wheel PID")
        x0 = tuple(v for p in baseline.wheel_pids for v in (p.kp, p.ki))
        fam = replace(PID_FAMILY, x0=x0)
        upper_name = "pid_upper"
        runs[upper_name] = {}
        for sc in scenarios:
            ref = runs[baseline.name][sc.name][0]
            t = tune(fam, [sc], [ref], pid_upper_budget, tune_seed, executor)
            c = replace_name(t.best, upper_name)
            uppers[sc.name] = {"values": t.values, "cost": t.cost, "climbs": t.climbs}
            runs[upper_name][sc.name] = judge([c], [sc], executor, seeds)[upper_name][sc.name]
    rep = report(scenarios, runs, traction.name, baseline.name, upper_name)
    rep["contenders"] = {"baseline": baseline.as_dict(), "traction": traction.as_dict()}
    if uppers:
        rep["pid_upper"] = uppers
    return rep


def _f(v: float | None, fmt: str = "{:+.0f}%") -> str:
    return "n/a" if v is None else fmt.format(v)


def _iqr(v: list[float] | None) -> str:
    return "n/a" if not v else f"{v[0]:+.0f} .. {v[1]:+.0f} %"


def _span(row: dict[str, Any], key: str) -> str:
    v = row.get("seeds_reduction_range_pct", {}).get(key)
    return "" if not v else f" ({v[0]:+.0f} .. {v[1]:+.0f})"


def suite_markdown(rep: dict[str, Any]) -> str:
    """The report as a Markdown table (one row per scenario) and its headline."""
    lines = ["| scenario | rise/run/steps | mu_s/mu_k | payload | v | J | c | PID top | "
             "traction top | slip (seeds) | work (seeds) | seeds won | won both |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rep["per_scenario"]:
        f = r["factors"]
        geo = (f"{f.get('rise', 0) * 1e3:.0f}/{f.get('run', 0) * 1e3:.0f}/{f.get('steps', '')}"
               if "rise" in f else f["stairs"])
        mu = f"{f['mu_s']:g}/{f['mu_k']:g}" if "mu_s" in f else "(stairs')"
        n = len(r["baseline"]["outcomes"])
        lines.append(
            f"| {r['name']} | {geo} | {mu} | {f.get('payload', 0):g} | {f.get('v_ref', 0):g} "
            f"| {f.get('J', '')} | {f.get('damping', '')} | {r['baseline_top_seeds']}/{n} | "
            f"{round(r['traction']['top_fraction'] * n)}/{n} | "
            f"{_f(r['slip_reduction_pct'])}{_span(r, 'slip')} | "
            f"{_f(r['work_reduction_pct'])}{_span(r, 'work')} | "
            f"{_f(r['won_seeds_fraction'], '{:.0%}')} | "
            f"{'yes' if r['won_both'] else 'no'} |")
    lines += ["", f"won both (of {rep['judged_scenarios']} scenarios the PID climbs): "
              f"{_f(rep['won_both_fraction'], '{:.0%}')}; median reductions: slip "
              f"{_f(rep['median_slip_reduction_pct'])}, work "
              f"{_f(rep['median_work_reduction_pct'])} (interquartile over the scenarios: "
              f"slip {_iqr(rep.get('slip_reduction_iqr_pct'))}, work "
              f"{_iqr(rep.get('work_reduction_iqr_pct'))}); stuck where the PID climbs: "
              f"{rep['stuck_where_baseline_climbs']}; Wilcoxon p (slip, work): "
              f"{_f(rep['p_value_slip'], '{:.2g}')}, {_f(rep['p_value_work'], '{:.2g}')} "
              f"over {rep['pairs']} scenario x seed pairs"]
    return "\n".join(lines) + "\n"
