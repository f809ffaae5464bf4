"""``stickslip demo``: emulator + daemon (+ logger) on a virtual bus, velocity then traction.

Real-time path (vcan0, or udp_multicast in a private network namespace): for each
controller mode the drive emulator, a bus logger and the daemon run as separate
processes; the daemon runs ``duration`` seconds, then the others are stopped.
Each phase leaves in the output folder: the bus log (python-can writer), the
daemon's trace CSV, both exit summaries, and a plot. At the end: the comparison
table (plant truth from the emulator, loop statistics from the daemon, frames
counted at the senders vs in the log) and a comparison plot.

Fallback path (no cross-process bus possible): the same two phases in lockstep.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from stickslip_sim.harness.launch import Transport, run_system

PHASES = ("velocity", "traction")


def run_phase_realtime(t: Transport, controller: str, duration: float, out: Path,
                       config: Path | None, log_suffix: str = ".blf",
                       progress: Callable[[float, float | None], None] | None = None,
                       ) -> dict[str, Any]:
    """One phase with three processes; returns the summaries. ``progress(elapsed, duration)``
    [s] while the daemon runs (e.g. the CLI's progress bar)."""
    from stickslip_fw.buslog.logio import iter_log

    d = out / controller
    d.mkdir(parents=True, exist_ok=True)
    log_path = d / f"bus{log_suffix}"
    trace = d / "trace.csv"
    def bar(done: float, total: float | None) -> None:
        if progress is not None:
            progress(done, total)

    run_s, emu_s = run_system(
        t, d, duration, log_path, config,
        daemon_opts={"controller": controller, "trace": trace},
        progress=lambda el: bar(el, duration))
    bar(duration, duration)
    logged = sum(1 for _ in iter_log(log_path))
    return {"controller": controller, "daemon": run_s, "emulator": emu_s, "log": str(log_path),
            "trace": str(trace), "frames_logged": logged,
            "frames_sent": run_s["frames_sent"] + emu_s["frames_sent"],
            "drives": {int(k): v for k, v in emu_s["drives"].items()}}


def run_phase_lockstep(controller: str, duration: float, out: Path,
                       config: Path | None) -> dict[str, Any]:
    """The same phase in one process on the simulated clock (fallback)."""
    from stickslip_fw.config import default_config, load_config, wheel_setups
    from stickslip_fw.runtime.trace import write_trace

    from stickslip_sim.config import build_drives, build_plant, emulator_config_of
    from stickslip_sim.harness.lockstep import LockstepRunner

    cfg = load_config(config) if config is not None else default_config()
    emu = emulator_config_of(cfg)
    setups = wheel_setups(cfg, controller_override=controller)
    nodes = [s.node for s in setups]
    runner = LockstepRunner(setups, build_plant(emu, nodes), build_drives(emu, nodes),
                            cfg.loop.period)
    res = runner.run(duration)
    d = out / controller
    d.mkdir(parents=True, exist_ok=True)
    trace = d / "trace.csv"
    write_trace(trace, res.columns, res.rows)
    drives = {n: {"slip_distance": m.slip_distance, "contact_work": m.contact_work,
                  "work_in": m.work_in, "distance": m.distance} for n, m in res.metrics.items()}
    return {"controller": controller, "daemon": {"ticks": res.ticks, "overruns": 0},
            "trace": str(trace), "frames_logged": None, "frames_sent": res.frames,
            "drives": drives, "log": None}


def comparison(phases: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Totals over all wheels and over the wheels whose controller differs (2, 3, 5, 6)."""
    out: dict[str, Any] = {}
    for name, ph in phases.items():
        dr = ph["drives"]
        tot = {k: sum(float(v.get(k, 0.0)) for v in dr.values())
               for k in ("slip_distance", "contact_work", "work_in")}
        diff = {k: sum(float(dr[n].get(k, 0.0)) for n in dr if n not in (1, 4))
                for k in ("slip_distance", "contact_work")}
        d = ph["daemon"]
        out[name] = {
            "slip_distance_all_m": tot["slip_distance"],
            "slip_distance_mid_rear_m": diff["slip_distance"],
            "contact_work_all_J": tot["contact_work"],
            "contact_work_mid_rear_J": diff["contact_work"],
            "drive_work_all_J": tot["work_in"],
            "ticks": d.get("ticks"), "overruns": d.get("overruns"),
            "lateness_p99_us": (d.get("lateness_us") or {}).get("p99"),
            "frames_sent": ph["frames_sent"], "frames_logged": ph["frames_logged"],
        }
    return out


def table(cmp: dict[str, Any]) -> str:
    rows = [
        ("slip distance, all wheels [m]", "slip_distance_all_m", "{:.3f}"),
        ("slip distance, middle+rear [m]", "slip_distance_mid_rear_m", "{:.3f}"),
        ("contact work, all wheels [J]", "contact_work_all_J", "{:.1f}"),
        ("contact work, middle+rear [J]", "contact_work_mid_rear_J", "{:.1f}"),
        ("drive work, all wheels [J]", "drive_work_all_J", "{:.1f}"),
        ("ticks", "ticks", "{}"),
        ("overruns", "overruns", "{}"),
        ("tick lateness p99 [us]", "lateness_p99_us", "{:.1f}"),
        ("frames sent (daemon+emulator)", "frames_sent", "{}"),
        ("frames in the bus log", "frames_logged", "{}"),
    ]
    names = list(cmp)
    lines = [f"{'':34}" + "".join(f"{n:>14}" for n in names)]
    for label, key, fmt in rows:
        cells = []
        for n in names:
            v = cmp[n][key]
            cells.append(f"{'-' if v is None else fmt.format(v):>14}")
        lines.append(f"{label:34}" + "".join(cells))
    if len(names) == 2:
        a, b = cmp[names[0]], cmp[names[1]]
        for label, key in (("slip distance, middle+rear", "slip_distance_mid_rear_m"),
                           ("contact work, middle+rear", "contact_work_mid_rear_J")):
            if a[key]:
                change = 100 * (b[key] / a[key] - 1)
                lines.append(f"{names[1]} vs {names[0]}, {label}: {change:+.1f} %")
    return "\n".join(lines)


def plot_comparison(phases: dict[str, dict[str, Any]], path: Path) -> None:
    """Bar chart of slip distance and contact work per wheel, both modes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    wheels = sorted(next(iter(phases.values()))["drives"])
    x = np.arange(len(wheels))
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for i, (name, ph) in enumerate(phases.items()):
        dr = ph["drives"]
        for j, key in enumerate(("slip_distance", "contact_work")):
            ax[j].bar(x + (i - 0.5) * 0.38, [float(dr[w].get(key, 0.0)) for w in wheels], 0.38,
                      label=name)
    for a, lab in zip(ax, ("slip distance [m]", "contact work [J]"), strict=True):
        a.set_xticks(x, [f"wheel {w}" for w in wheels])
        a.set_ylabel(lab)
        a.legend()
    fig.suptitle("demo: velocity control vs traction control (front wheels 1, 4 PID in both)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
