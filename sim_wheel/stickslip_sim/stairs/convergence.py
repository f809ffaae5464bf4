"""The contact's convergence table (``stickslip bench contact``).

:func:`convergence` runs the reference climbs over a grid of plant steps and eq. 17 damping
coefficients (``stickslip bench contact``); :func:`markdown` prints the table of
``docs/robot.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, Literal

from stickslip_sim.stairs.contact import law_check

__all__ = ["CLIMBS", "CS", "DTS", "convergence", "law_check", "markdown"]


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
