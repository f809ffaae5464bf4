"""The contact's convergence table (``stickslip bench contact``).

:func:`convergence` runs the reference climbs over a grid of plant steps and eq. 17 damping
coefficients (``stickslip bench contact``); :func:`markdown` prints the table of
``docs/robot.md``. :func:`study` (``stickslip bench contact --stairs reference,building``)
runs the shipped controllers on shipped stairs over jitter seeds, per step and damping, on an
executor; :func:`study_summary` gives each cell's top fraction, medians and ranges over the
seeds and each step's deviation from its half and quarter; :func:`study_markdown` the table.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, Literal

from stickslip_sim.stairs.contact import law_check

__all__ = ["CLIMBS", "CS", "DTS", "STUDY_TOL", "convergence", "law_check", "markdown", "study",
           "study_markdown", "study_summary"]


#: [s] plant steps of the convergence table
DTS = (1e-3, 5e-4, 2.5e-4)
#: [N s/mm] eq. 17 damping coefficients of the convergence table
CS = (1.0, 2.0, 5.0, 10.0, 20.0)
#: the climbs: Table 3's (``compare stairs``) shipped traction control and its two velocity
#: baselines, and ``velocity`` (every wheel the shipped front-wheel PID: ``sim stairs
#: --controller velocity``)
CLIMBS = ("traction", "velocity_tuned", "velocity_default", "velocity")


def convergence(dts: Sequence[float] = DTS, cs: Sequence[float] = CS,
                controllers: Sequence[str] = CLIMBS[:3],
                progress: Callable[[int, int], None] | None = None,
                max_iter: int | None = None) -> list[dict[str, Any]]:
    """The reference climbs (shipped controllers, reference stairs) for every plant step
    ``dts`` [s] and damping ``cs`` [N s/mm], one after the other in this process
    (``controllers``: names of :data:`CLIMBS`);
    ``max_iter``: the contact's solves per step (default the shipped ``ContactLaw``'s).

    One dict per climb: ``controller``, ``dt`` [s], ``c`` [N s/mm], ``outcome``, ``time``
    [s], ``slip`` [m] and ``work`` [J] (sums over the planar wheels), ``normal_share`` (eq.
    17 damping's part of the contact dissipation), ``residual`` [J] (energy balance),
    ``redone``/``off_law`` (steps), ``law`` (:func:`.contact.law_check` of the trace).
    """
    from stickslip_fw.config import default_config

    from stickslip_sim.stairs.compare import default_pid, load_baseline
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    base = StairsScenario()
    cfg = default_config()
    pids = {"traction": cfg.velocity, "velocity": cfg.velocity,
            "velocity_tuned": load_baseline(), "velocity_default": default_pid(base)}
    for ctrl in controllers:
        if ctrl not in pids:
            raise ValueError(f"controller: one of {', '.join(CLIMBS)}, got {ctrl!r}")
    if max_iter is not None:
        base = replace(base, law=replace(base.law, max_iter=max_iter))
    out: list[dict[str, Any]] = []
    grid = [(ctrl, dt, c) for ctrl in controllers for c in cs for dt in dts]
    if progress is not None:
        progress(0, len(grid))
    for k, (ctrl, dt, c) in enumerate(grid, 1):
        scn = replace(base, plant_dt=dt, law=replace(base.law, c=c * 1000.0))
        kind: Literal["traction", "velocity"] = (
            "traction" if ctrl == "traction" else "velocity")
        r = run_stairs(kind, scn, cfg.traction, pids[ctrl], pids[ctrl])
        e = r.energy
        diss = e["contact_tangential"] + e["contact_normal"]
        out.append({"controller": ctrl, "dt": dt, "c": c, "outcome": r.outcome,
                    "time": r.time, "slip": r.totals()["slip_distance"],
                    "work": r.totals()["contact_work"],
                    "normal_share": e["contact_normal"] / diss if diss > 0.0 else 0.0,
                    "residual": e["residual"], "motor_work": e["motor_work"],
                    "redone": r.contact["redone"], "off_law": r.contact["off_law"],
                    "law": law_check(r.columns, r.rows, scn.friction)})
        if progress is not None:
            progress(k, len(grid))
    return out


def markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The convergence table: one line per controller and c, a column per step."""
    dts = sorted({r["dt"] for r in rows}, reverse=True)
    head = "| controller | c [N s/mm] | " + " | ".join(
        f"dt {dt * 1e3:g} ms: slip [m] / work [J] / arrival [s] / normal share" for dt in dts
    ) + " |"
    lines = [head, "|" + "---|" * (2 + len(dts))]
    keys = dict.fromkeys((r["controller"], r["c"]) for r in rows)
    for ctrl, c in keys:
        cells = []
        for dt in dts:
            m = [r for r in rows if (r["controller"], r["c"], r["dt"]) == (ctrl, c, dt)]
            if not m:
                cells.append("")
                continue
            r = m[0]
            t = f"{r['time']:.2f}" if r["outcome"] == "top" else r["outcome"]
            flag = "" if r["law"]["passed"] else " (law check fails)"
            cells.append(f"{r['slip']:.4f} / {r['work']:.3f} / {t} / "
                         f"{100.0 * r['normal_share']:.0f} %{flag}")
        lines.append(f"| {ctrl} | {c:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


#: [-] the convergence criterion: slip, work and arrival within 2 % of the half and the
#: quarter step (and the same top fraction)
STUDY_TOL = 0.02
#: [-] the seeds' criterion: a figure whose median is off by more than STUDY_TOL still counts
#: as converged when its seeds cannot be told from the finer step's (Mann-Whitney U,
#: two-sided, p >= STUDY_ALPHA): a difference inside the seeds' scatter
STUDY_ALPHA = 0.05


def _study_climb(job: tuple[str, str, float, float, int, float]) -> dict[str, Any]:
    """One climb of :func:`study` (top level: runs in a worker process)."""
    from stickslip_sim.stairs.catalog import resolve_stairs
    from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

    stairs, ctrl, dt, c, seed, jitter = job
    ns = resolve_stairs(stairs)
    scn = StairsScenario(geometry=ns.robot(), stairs=ns.stairs,
                         friction=replace(StairsScenario().friction, mu_s=ns.mu_s,
                                          mu_k=ns.mu_k),
                         plant_dt=dt, law=replace(StairsScenario().law, c=c * 1000.0),
                         jitter=jitter, seed=seed)
    kind: Literal["traction", "velocity"] = "traction" if ctrl == "traction" else "velocity"
    r = run_stairs(kind, scn, path="core")
    tot = r.totals()
    ix = r.columns.index("body_x")
    return {"stairs": stairs, "controller": ctrl, "dt": dt, "c": c, "seed": seed,
            "jitter": jitter, "outcome": r.outcome, "time": r.time,
            "x_end": float(r.rows[-1][ix]) if r.rows else float("nan"),  # type: ignore[arg-type]
            "slip": tot["slip_distance"], "work": tot["contact_work"],
            "residual": r.energy["residual"], "motor_work": r.energy["motor_work"],
            "law_passed": r.law_check()["passed"]}


def study(stairs: Sequence[str] = ("reference", "building"),
          controllers: Sequence[str] = ("traction", "velocity"),
          dts: Sequence[float] = (1e-3, 5e-4, 2.5e-4, 1.25e-4), cs: Sequence[float] = (20.0,),
          seeds: int = 5, jitter: float = 1e-3, executor: Any = None,
          progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """The shipped controllers (``traction``: Table 3's layout; ``velocity``: every wheel
    the shipped PID) on the shipped ``stairs`` with their robot and friction, for every
    plant step ``dts`` [s] and damping ``cs`` [N s/mm], each over jitter seeds 0..seeds-1
    (SYNC sample jitter up to ``jitter`` [s]); on ``executor`` (None: this process).

    One dict per climb: ``stairs``, ``controller``, ``dt``, ``c``, ``seed``, ``outcome``,
    ``time`` [s], ``x_end`` [m] (the rear axle's last x: where a stuck climb stuck),
    ``slip`` [m], ``work`` [J] (planar sums), ``residual``, ``motor_work`` [J],
    ``law_passed``."""
    from stickslip_sim.stairs.compare import SerialExecutor

    for ctrl in controllers:
        if ctrl not in ("traction", "velocity"):
            raise ValueError(f"controller: traction or velocity, got {ctrl!r}")
    if seeds < 1:
        raise ValueError(f"seeds: must be >= 1, got {seeds!r}")
    jobs = [(st, ctrl, dt, c, s, jitter) for st in stairs for ctrl in controllers
            for c in cs for dt in dts for s in range(seeds)]
    ex = executor if executor is not None else SerialExecutor()
    futs = [ex.submit(_study_climb, j) for j in jobs]
    out = []
    if progress is not None:
        progress(0, len(jobs))
    for k, f in enumerate(futs, 1):
        out.append(f.result())
        if progress is not None:
            progress(k, len(jobs))
    return out


def _spread(v: Sequence[float]) -> dict[str, float] | None:
    import statistics

    return None if not v else {"median": statistics.median(v), "min": min(v), "max": max(v)}


def study_summary(rows: Sequence[dict[str, Any]], tol: float = STUDY_TOL,
                  alpha: float = STUDY_ALPHA) -> list[dict[str, Any]]:
    """Per (stairs, controller, c, dt): the top fraction over the seeds, the median and range
    of slip [m], work [J], end x [m] (every climb) and arrival [s] (the climbs that topped),
    and against
    the half and the quarter step (where run): the medians' relative deviations and
    ``converged`` (top fraction equal and every deviation within ``tol``); the seeds' p-values
    of slip, work and arrival against those steps (``p_values``: Mann-Whitney U, two-sided)
    and ``converged_by_seeds`` (top fraction equal, and each of those figures within ``tol``
    or with p >= ``alpha``: a deviation the seeds' scatter explains)."""
    from scipy.stats import mannwhitneyu

    cells: dict[tuple[str, str, float, float], list[dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r["stairs"], r["controller"], r["c"], r["dt"]), []).append(r)
    out = []
    for (st, ctrl, c, dt), rs in cells.items():
        tops = [r for r in rs if r["outcome"] == "top"]
        out.append({"stairs": st, "controller": ctrl, "c": c, "dt": dt, "seeds": len(rs),
                    "top_fraction": len(tops) / len(rs),
                    "outcomes": sorted(r["outcome"] for r in rs),
                    "slip": _spread([r["slip"] for r in rs]),
                    "work": _spread([r["work"] for r in rs]),
                    "arrival": _spread([r["time"] for r in tops]),
                    # [m] where the rear axle ended (a stuck climb: where it stuck)
                    "x_end": _spread([r["x_end"] for r in rs if "x_end" in r]),
                    "law_passed": all(r["law_passed"] for r in rs),
                    "max_residual": max(abs(r["residual"]) for r in rs)})
    by = {(o["stairs"], o["controller"], o["c"], o["dt"]): o for o in out}
    samples = {key: {"slip": [r["slip"] for r in rs], "work": [r["work"] for r in rs],
                     "arrival": [r["time"] for r in rs if r["outcome"] == "top"]}
               for key, rs in cells.items()}
    for o in out:
        dev: dict[str, float] = {}
        pv: dict[str, float] = {}
        ok = True
        ok_seeds = True
        compared = False
        key = (o["stairs"], o["controller"], o["c"], o["dt"])
        for f in (2, 4):
            rkey = (o["stairs"], o["controller"], o["c"], o["dt"] / f)
            ref = by.get(rkey)
            if ref is None:
                continue
            compared = True
            same_top = ref["top_fraction"] == o["top_fraction"]
            ok = ok and same_top
            ok_seeds = ok_seeds and same_top
            for k in ("slip", "work", "arrival", "x_end"):
                a, b = o.get(k), ref.get(k)
                if a is None or b is None:
                    ok = ok and a is None and b is None
                    ok_seeds = ok_seeds and a is None and b is None
                    continue
                d = abs(a["median"] - b["median"]) / max(abs(b["median"]), 1e-12)
                dev[f"{k}_vs_1/{f}"] = d
                ok = ok and d <= tol
                if k == "x_end":
                    ok_seeds = ok_seeds and d <= tol
                    continue
                p = float(mannwhitneyu(samples[key][k], samples[rkey][k],
                                       alternative="two-sided").pvalue)
                pv[f"{k}_vs_1/{f}"] = p
                ok_seeds = ok_seeds and (d <= tol or p >= alpha)
        o["deviation"] = dev
        o["p_values"] = pv
        o["converged"] = ok if compared else None
        o["converged_by_seeds"] = ok_seeds if compared else None
    return out


def study_markdown(summary: Sequence[dict[str, Any]]) -> str:
    """The study's table: one line per stairs, controller, c and step."""
    lines = ["| stairs | controller | c [N s/mm] | dt [ms] | top | slip [m] median (range) | "
             "work [J] median (range) | arrival [s] median (range) | end x [m] median (range) | "
             "worst deviation from dt/2, dt/4 | converged | least p (seeds) | "
             "converged by seeds |", "|" + "---|" * 13]

    def cell(s: dict[str, float] | None, fmt: str) -> str:
        if s is None:
            return "-"
        return (f"{fmt.format(s['median'])} ({fmt.format(s['min'])}-"
                f"{fmt.format(s['max'])})")

    for o in sorted(summary, key=lambda o: (o["stairs"], o["controller"], o["c"], -o["dt"])):
        ntop = round(o["top_fraction"] * o["seeds"])
        dev = max(o["deviation"].values(), default=None)
        word = {None: "-", True: "yes", False: "no"}
        conv = word[o["converged"]]
        pmin = min(o.get("p_values", {}).values(), default=None)
        lines.append(f"| {o['stairs']} | {o['controller']} | {o['c']:g} | {o['dt'] * 1e3:g} | "
                     f"{ntop}/{o['seeds']} | {cell(o['slip'], '{:.4f}')} | "
                     f"{cell(o['work'], '{:.3f}')} | {cell(o['arrival'], '{:.2f}')} | "
                     f"{cell(o.get('x_end'), '{:.3f}')} | "
                     f"{'-' if dev is None else f'{100.0 * dev:.1f} %'} | {conv} | "
                     f"{'-' if pmin is None else f'{pmin:.3f}'} | "
                     f"{word[o.get('converged_by_seeds')]} |")
    return "\n".join(lines) + "\n"
