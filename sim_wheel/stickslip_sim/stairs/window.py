"""Is the stuck rule's window long enough? The suite's climbs at window W and 2 W.

:func:`window_study` runs every contender on every scenario and perturbation seed twice,
with :class:`.climb.FinishRule`'s ``stuck_time`` at W and at 2 W (``stickslip bench window``),
and lists the climbs whose outcome differs; :func:`markdown` prints the table of
``docs/robot.md``. No outcome moving means no timer decides a climb at W: a climb stopped
as ``stuck`` at W would not have got anywhere in twice the time.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import replace
from typing import Any

from stickslip_sim.stairs.compare import Progress, run_many
from stickslip_sim.stairs.generalize import Contender
from stickslip_sim.stairs.suite import Scenario

__all__ = ["markdown", "window_study"]


def window_study(scenarios: Sequence[Scenario], contenders: Sequence[Contender], window: float,
                 executor: Executor, seeds: int | None = None,
                 progress: Progress | None = None) -> dict[str, Any]:
    """Every climb of ``contenders`` on ``scenarios`` (each over its seeds, or ``seeds``) at
    stuck window ``window`` [s] and ``2 window``. Returns ``window``, ``rows`` (per
    contender, scenario, seed: the outcome and end time [s] at each window), ``changed``
    (the rows whose outcome differs) and ``climbs``."""
    if not window > 0.0:
        raise ValueError(f"window: must be > 0 s, got {window!r}")
    wins = (window, 2.0 * window)
    jobs = [(c, sc, s) for c in contenders for sc in scenarios
            for s in range(seeds if seeds is not None else sc.seeds)]
    specs = []
    for c, sc, s in jobs:
        base = c.spec(sc, s)
        for w in wins:
            specs.append(replace(base, scenario=replace(base.scenario, stuck_time=w),
                                 label=f"{base.label}|{w:g}"))
    res = run_many(specs, executor, progress)
    rows: list[dict[str, Any]] = []
    for k, (c, sc, s) in enumerate(jobs):
        a, b = res[2 * k], res[2 * k + 1]
        rows.append({"contender": c.name, "scenario": sc.name, "seed": s,
                     "outcome": [a["outcome"], b["outcome"]], "time": [a["time"], b["time"]]})
    changed = [r for r in rows if r["outcome"][0] != r["outcome"][1]]
    return {"window": list(wins), "climbs": len(specs), "rows": rows, "changed": changed}


def markdown(study: dict[str, Any]) -> str:
    """One line per scenario: each contender's outcomes at W and 2 W (counts over seeds)."""
    w1, w2 = study["window"]
    names = list(dict.fromkeys(r["contender"] for r in study["rows"]))
    head = "| scenario | " + " | ".join(
        f"{n}: W = {w1:g} s | {n}: 2W = {w2:g} s" for n in names) + " |"
    lines = [head, "|" + "---|" * (1 + 2 * len(names))]

    def counts(rs: list[dict[str, Any]], i: int) -> str:
        out: dict[str, int] = {}
        for r in rs:
            out[r["outcome"][i]] = out.get(r["outcome"][i], 0) + 1
        return ", ".join(f"{k} {v}" for k, v in sorted(out.items()))

    for sc in dict.fromkeys(r["scenario"] for r in study["rows"]):
        cells = []
        for n in names:
            rs = [r for r in study["rows"] if (r["contender"], r["scenario"]) == (n, sc)]
            cells += [counts(rs, 0), counts(rs, 1)]
        lines.append(f"| {sc} | " + " | ".join(cells) + " |")
    ch = study["changed"]
    lines.append("")
    lines.append(f"{len(study['rows'])} climbs at each window; outcome changed by doubling the "
                 f"window: {len(ch)}" + ("" if not ch else ": " + "; ".join(
                     f"{r['contender']} {r['scenario']} seed {r['seed']} "
                     f"{r['outcome'][0]} -> {r['outcome'][1]}" for r in ch)))
    return "\n".join(lines) + "\n"
