"""Sensitivity sweep: where traction control beats the tuned velocity baseline, and where not.

A sweep point (:class:`SweepPoint`) sets six factors of the reference case: static and
kinetic friction ``mu_s``, ``mu_k`` [-], stair ``rise`` [m], robot speed ``v_ref`` [m/s]
(the setpoint of every controller: the PIDs and the traction controller's governor),
wheel inertia ``J`` [kg m^2] and ``payload`` [kg] (extra chassis mass, one side's share).
Each point is two independent climbs (velocity control with the tuned gains, traction
control with the shipped parameters) handed to an executor with every other point's
(:func:`run_sweep`), then reduced to one flat row (:func:`point_row`).

A grid is a union of *slices* through a reference point (:data:`REFERENCE`, or the base
scenario's with :func:`reference_for`): each slice
varies one or two factors over their values and holds the others at the reference, so the
2-D slices are the heatmaps (mu_s x mu_k, rise x J) and the 1-D slices the curves; a full
factorial of six factors is out of reach (5^6 points). Points with ``mu_k >= mu_s`` (no
stick-slip band) are left out.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from stickslip_fw.core.params import PIDParams, TractionParams, replace_validated

from stickslip_sim.stairs.compare import METRICS, ClimbSpec, Progress, reduction, run_many
from stickslip_sim.stairs.scenario import StairsScenario

__all__ = ["AXES", "GRIDS", "REFERENCE", "SweepPoint", "grid_points", "point_row",
           "point_specs", "reference_for", "run_sweep", "summarize", "write_csv", "write_json"]


@dataclass(frozen=True)
class SweepPoint:
    """One set of the six factors (units in the comments)."""

    mu_s: float = 0.7  # [-]
    mu_k: float = 0.5  # [-]
    rise: float = 0.05  # [m] stair riser height
    v_ref: float = 0.06  # [m/s] robot speed: every controller's setpoint
    J: float = 0.06  # [kg m^2] wheel inertia (each wheel)
    payload: float = 0.0  # [kg] extra chassis mass (this side)


AXES = tuple(f.name for f in fields(SweepPoint))
REFERENCE = SweepPoint()
UNITS = {"mu_s": "", "mu_k": "", "rise": "m", "v_ref": "m/s", "J": "kg m^2", "payload": "kg"}

Slice = Mapping[str, Sequence[float]]

#: ``small``: 15 points, what a laptop runs in a minute or two; ``full``: the docs' table.
GRIDS: dict[str, tuple[Slice, ...]] = {
    "small": (
        {"mu_s": (0.6, 0.7, 0.9), "mu_k": (0.4, 0.5)},
        {"rise": (0.04, 0.05), "J": (0.03, 0.06, 0.12)},
        {"v_ref": (0.04, 0.08)},
        {"payload": (2.0, 5.0)},
    ),
    "full": (
        {"mu_s": (0.5, 0.6, 0.7, 0.8, 0.9, 1.0), "mu_k": (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)},
        {"rise": (0.03, 0.04, 0.045, 0.05, 0.055), "J": (0.02, 0.03, 0.06, 0.09, 0.12)},
        {"v_ref": (0.03, 0.04, 0.05, 0.06, 0.08, 0.10)},
        {"payload": (0.0, 1.0, 2.0, 3.5, 5.0, 8.0)},
        {"mu_s": (0.6, 0.7, 0.9), "rise": (0.04, 0.05)},
    ),
}


def reference_for(scenario: StairsScenario, v_ref: float) -> SweepPoint:
    """The reference point of a base scenario: its friction, rise, J, speed ``v_ref`` [m/s],
    no payload (the slices' other factors are held here)."""
    return SweepPoint(scenario.friction.mu_s, scenario.friction.mu_k, scenario.stairs.rise,
                      v_ref, scenario.geometry.J, 0.0)


def grid_points(grid: str | Sequence[Slice], reference: SweepPoint = REFERENCE
                ) -> list[SweepPoint]:
    """The points of a named grid (``small``/``full``) or of a list of slices, deduplicated,
    in slice order, without ``mu_k >= mu_s``. ValueError for an unknown grid or factor."""
    if isinstance(grid, str):
        if grid not in GRIDS:
            raise ValueError(f"grid: must be one of {', '.join(GRIDS)}, got {grid!r}")
        slices: Sequence[Slice] = GRIDS[grid]
    else:
        slices = grid
    out: dict[SweepPoint, None] = {}
    for sl in slices:
        bad = [k for k in sl if k not in AXES]
        if bad:
            raise ValueError(f"grid: unknown factor(s) {', '.join(bad)} (known: {', '.join(AXES)})")
        pts = [reference]
        for k, vals in sl.items():
            pts = [replace(p, **{k: float(v)}) for p in pts for v in vals]
        for p in pts:
            if p.mu_k < p.mu_s:
                out[p] = None
    return list(out)


def point_scenario(point: SweepPoint, base: StairsScenario) -> StairsScenario:
    """The scenario of a point: friction, rise, J and chassis mass replaced in ``base``."""
    g = replace(base.geometry, J=point.J, chassis_mass=base.geometry.chassis_mass + point.payload)
    return replace(base, geometry=g, stairs=replace(base.stairs, rise=point.rise),
                   friction=replace(base.friction, mu_s=point.mu_s, mu_k=point.mu_k))


def point_specs(point: SweepPoint, base: StairsScenario, traction: TractionParams,
                front_pid: PIDParams, tuned_pid: PIDParams) -> tuple[ClimbSpec, ClimbSpec]:
    """(velocity climb with the tuned gains, traction climb with the shipped parameters) at
    the point's speed. Validation errors (ParameterError, ValueError) name the field."""
    scn = point_scenario(point, base)
    v = replace_validated(tuned_pid, v_ref=point.v_ref)
    f = replace_validated(front_pid, v_ref=point.v_ref)
    t = replace_validated(traction, v_ref=point.v_ref)
    return (ClimbSpec("velocity", scn, t, v, "velocity"),
            ClimbSpec("traction", scn, t, f, "traction"))


def point_row(point: SweepPoint, vel: dict[str, Any], tr: dict[str, Any]) -> dict[str, Any]:
    """One flat row: the factors, each run's outcome, time [s], totals and the reductions
    [%] (positive: traction control less); ``wins``: both at the top, less slip and less
    contact work."""
    row: dict[str, Any] = asdict(point)
    for name, r in (("velocity", vel), ("traction", tr)):
        row[f"{name}_outcome"] = r["outcome"]
        row[f"{name}_time"] = r["time"]
        for k in METRICS:
            row[f"{name}_{k}"] = r["totals"][k]
    for k in METRICS:
        row[f"reduction_{k}"] = reduction(tr["totals"][k], vel["totals"][k])
    both = bool(vel["top"] and tr["top"])
    row["both_top"] = both
    row["wins"] = bool(both and tr["totals"]["slip_distance"] < vel["totals"]["slip_distance"]
                       and tr["totals"]["contact_work"] < vel["totals"]["contact_work"])
    return row


def run_sweep(points: Sequence[SweepPoint], base: StairsScenario, traction: TractionParams,
              front_pid: PIDParams, tuned_pid: PIDParams, executor: Executor,
              progress: Progress | None = None) -> list[dict[str, Any]]:
    """Every point's two climbs through ``executor`` (all submitted at once); rows in the
    order of ``points``."""
    specs = [s for p in points for s in point_specs(p, base, traction, front_pid, tuned_pid)]
    res = run_many(specs, executor, progress)
    return [point_row(p, res[2 * i], res[2 * i + 1]) for i, p in enumerate(points)]


def summarize(rows: Sequence[dict[str, Any]], reference: SweepPoint = REFERENCE
              ) -> dict[str, Any]:
    """Counts and the points where traction control does not win (factors off the reference)."""
    def off_ref(r: dict[str, Any]) -> dict[str, float]:
        return {a: r[a] for a in AXES if r[a] != getattr(reference, a)}

    red = [r["reduction_slip_distance"] for r in rows if r["both_top"]
           and r["reduction_slip_distance"] is not None]
    return {"points": len(rows), "wins": sum(r["wins"] for r in rows),
            "both_top": sum(r["both_top"] for r in rows),
            "velocity_top": sum(r["velocity_outcome"] == "top" for r in rows),
            "traction_top": sum(r["traction_outcome"] == "top" for r in rows),
            "slip_reduction_min": min(red) if red else None,
            "slip_reduction_max": max(red) if red else None,
            "slip_reduction_median": sorted(red)[len(red) // 2] if red else None,
            "losses": [{**off_ref(r), "velocity": r["velocity_outcome"],
                        "traction": r["traction_outcome"],
                        "reduction_slip": r["reduction_slip_distance"],
                        "reduction_work": r["reduction_contact_work"]}
                       for r in rows if not r["wins"]]}


def _atomic_write(path: Path, text: str) -> None:
    from stickslip_fw.runtime.files import write_atomic

    write_atomic(path, text, force=True)


def write_csv(path: str | Path, rows: Sequence[dict[str, Any]]) -> None:
    """The rows as CSV (header = keys of the first row; None written empty)."""
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else f"{v:.6g}" if isinstance(v, float) else v)
                        for k, v in r.items()})
    _atomic_write(Path(path), buf.getvalue())


def write_json(path: str | Path, rows: Sequence[dict[str, Any]], meta: dict[str, Any],
               reference: SweepPoint = REFERENCE) -> None:
    """``{"meta": .., "summary": summarize(rows), "rows": rows}`` (non-finite floats as null)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    _atomic_write(Path(path), json.dumps(clean({"meta": meta, "summary": summarize(rows, reference),
                                                "rows": list(rows)}), indent=2) + "\n")

