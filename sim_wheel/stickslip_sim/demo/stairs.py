"""``stickslip demo`` on the stairs: Table 3 over the bus, next to its lockstep twin.

Three climbs of the robot on the shipped stairs, each to the finish line (or stuck):

* ``velocity_default``: every wheel PID at the paper's default gains (kp 3, ki 30);
* ``velocity_tuned``: every wheel PID at the gains tuned for this robot
  (``sim_wheel/stickslip_sim/stairs/data/baseline.toml``);
* ``traction``: the shipped controllers (front wheels PID, middle and rear wheels the
  traction controller).

Real-time path (vcan0, or udp_multicast in a private network namespace): each climb is the
drive emulator (``--plant stairs --until-finish``), a bus logger and the daemon as three
processes (:func:`stickslip_sim.harness.launch.run_climb`); the gains reach the daemon through a
config file written into the output folder (``<climb>/config.toml``: the robot config with
its ``[velocity]`` gains replaced). The figures of the table are the emulator's plant truth,
reported over the bus run's exit summary. Afterwards the same three climbs run in lockstep
(the ``compare stairs`` library: :class:`~stickslip_sim.stairs.compare.ClimbSpec`,
:func:`~stickslip_sim.stairs.compare.reduction`) for the figures beside them and for the
pictures that need the robot's pose (Fig. 12 snapshots, the animation). Figs. 13 and 15 are
drawn from the bus logs (Fig. 13 from the emulator's PLANT_TRUTH frames), and Fig. 13 from
the lockstep twins beside it (``fig13_lockstep.png``).

Fallback path (no cross-process bus): the three climbs in lockstep only.

All figures are one side of the robot (planar wheels 1 front, 2 middle, 3 rear; drives
n and n + 3 read the same planar wheel).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from stickslip_fw.config import RobotConfig, default_config, load_config
from stickslip_fw.core.params import PIDParams, TractionParams

from stickslip_sim.harness.launch import Transport

__all__ = ["CLIMBS", "EMU_OPTS", "Climb", "bus_run", "climbs_of", "lockstep_and_figures",
           "lockstep_climb", "reductions", "run_realtime", "scenario_of", "table",
           "write_climb_config"]

#: The climbs, in the order they run: name -> (daemon --controller, title).
CLIMBS: dict[str, tuple[str, str]] = {
    "velocity_default": ("velocity", "velocity, paper gains"),
    "velocity_tuned": ("velocity", "velocity, tuned gains"),
    "traction": ("traction", "traction, shipped"),
}
#: Emulator options of the real-time climbs (as the HIL stairs tests): frames placed at
#: their kernel receive time, SCHED_FIFO when permitted (a warning in emulate.err if not).
EMU_OPTS: Mapping[str, Any] = {"kernel_rx_time": True, "rt_priority": 70}
#: Per-wheel figures (the ``compare stairs`` metrics) and the emulator summary's key of each.
_EMU_KEYS = {"slip_distance": "slip_distance", "slip_sliding": "slip_distance_sliding",
             "contact_work": "contact_work", "motor_energy": "motor_energy"}
PLANAR = ("1", "2", "3")
#: [s] wall time one real-time climb may take (21 s of plant time, plus start-up)
MAX_WALL = 120.0


@dataclass(frozen=True)
class Climb:
    """One climb of the demo: its name, the daemon's controller mode and the PID gains.

    ``pid``: every wheel's PID (velocity climbs) or the front wheels' PID (traction).
    """

    name: str
    controller: str  # "velocity" | "traction"
    pid: PIDParams
    title: str


def scenario_of(cfg: RobotConfig, max_time: float | None = None) -> Any:
    """The lockstep twin of the emulator's stairs plant for ``cfg`` (a ``StairsScenario``).

    The emulator builds the robot with ``[emulator]`` J, B, friction and its step
    (:func:`stickslip_sim.stairs.plant_step`); the same values go into the scenario, with
    the daemon's loop period. ``max_time`` [s] of plant time overrides the 120 s limit.
    """
    from stickslip_sim.config import emulator_config_of
    from stickslip_sim.stairs import plant_step
    from stickslip_sim.stairs.geometry import default_robot
    from stickslip_sim.stairs.scenario import StairsScenario

    e = emulator_config_of(cfg)
    scn = StairsScenario(geometry=replace(default_robot(), J=e.wheel.J, B=e.wheel.B),
                         friction=e.friction, plant_dt=plant_step(e), period=cfg.loop.period)
    return scn if max_time is None else replace(scn, max_time=max_time)


def climbs_of(cfg: RobotConfig, scn: Any, tuned: PIDParams) -> list[Climb]:
    """The three climbs: paper-gain and tuned-gain velocity control, shipped traction."""
    from stickslip_sim.stairs.compare import default_pid

    paper = replace(cfg.velocity, kp=default_pid(scn).kp, ki=default_pid(scn).ki,
                    kd=default_pid(scn).kd)
    tuned_pid = replace(cfg.velocity, kp=tuned.kp, ki=tuned.ki, kd=tuned.kd)
    pids = {"velocity_default": paper, "velocity_tuned": tuned_pid, "traction": cfg.velocity}
    return [Climb(n, c, pids[n], t) for n, (c, t) in CLIMBS.items()]


def write_climb_config(path: Path, base: Path | None, pid: PIDParams) -> Path:
    """Write the robot config ``base`` (None: the built-in defaults) with ``[velocity]`` kp,
    ki, kd [Nm s/rad, Nm/rad, Nm s] set from ``pid`` to ``path`` (the stairs plant's step is
    its own unless ``base`` sets ``[emulator] plant_dt``); validated by loading it."""
    import tomlkit

    doc = tomlkit.parse(base.read_text(encoding="utf-8")) if base is not None else \
        tomlkit.document()
    if base is None:
        doc.add(tomlkit.comment("written by stickslip demo: the built-in robot config with "
                                "these velocity-control gains"))
    if "velocity" not in doc:
        doc.add("velocity", tomlkit.table())
    vel = doc["velocity"]
    for k in ("kp", "ki", "kd"):
        vel[k] = float(getattr(pid, k))
    if base is not None and "loop" in doc and "trace" in doc["loop"]:
        doc["loop"]["trace"] = ""  # the demo passes --trace itself
    path.write_text(tomlkit.dumps(doc), encoding="utf-8")
    load_config(path)  # ConfigError (one line) if the result is not a valid config
    return path


# --------------------------------------------------------------------------- over the bus


def bus_run(name: str, controller: str, emu: dict[str, Any]) -> dict[str, Any]:
    """A real-time climb's figures from the emulator's exit summary (plant truth), in the
    format of :func:`stickslip_sim.stairs.compare.run_climb`: ``outcome``, ``top``, ``time``
    [s], ``wheels`` {"1".."3": {metric: value}} and ``totals``."""
    climb = emu.get("climb") or {}
    wheels = {n: {k: float(emu["drives"][n].get(src, 0.0)) for k, src in _EMU_KEYS.items()}
              for n in PLANAR}
    totals = {k: sum(w[k] for w in wheels.values()) for k in _EMU_KEYS}
    outcome = climb.get("outcome") or emu.get("stop_reason") or "none"
    t = climb.get("time")
    return {"label": name, "controller": controller, "outcome": outcome,
            "top": outcome == "top", "time": float(t if t is not None else emu["plant_time_s"]),
            "top_reached": bool(climb.get("passed_finish")), "wheels": wheels,
            "totals": totals, "ticks": emu.get("syncs_answered")}


def run_realtime(t: Transport, climb: Climb, out: Path, base: Path | None,
                 log_suffix: str = ".blf",
                 emu_opts: Mapping[str, Any] = EMU_OPTS,
                 progress: Callable[[float, float | None], None] | None = None,
                 ) -> dict[str, Any]:
    """One climb as logger + emulator + daemon processes on ``t``; into ``out/<name>/``: the
    config, bus log, daemon trace and the process outputs. Returns the phase record (the
    daemon's and the emulator's summaries, paths, frame counts, wall time [s]).
    ``progress(wall_s, None)`` while it climbs (its end is the finish line, not a known
    time), ``progress(wall_s, wall_s)`` at the end."""
    from stickslip_fw.buslog.logio import iter_log

    from stickslip_sim.harness.launch import run_climb

    d = out / climb.name
    d.mkdir(parents=True, exist_ok=True)
    cfg_path = write_climb_config(d / "config.toml", base, climb.pid)
    log_path = d / f"bus{log_suffix}"
    trace = d / "trace.csv"
    t0 = time.monotonic()
    run_s, emu_s = run_climb(t, d, log_path, cfg_path,
                             daemon_opts={"controller": climb.controller, "trace": trace},
                             emu_opts=emu_opts, max_wall=MAX_WALL,
                             progress=None if progress is None
                             else lambda el: progress(el, None))
    wall = time.monotonic() - t0
    if progress is not None:
        progress(wall, wall)
    return {"name": climb.name, "controller": climb.controller, "config": str(cfg_path),
            "daemon": run_s, "emulator": emu_s, "log": str(log_path), "trace": str(trace),
            "frames_logged": sum(1 for _ in iter_log(log_path)),
            "frames_sent": run_s["frames_sent"] + emu_s["frames_sent"],
            "wall_s": round(wall, 2), "run": bus_run(climb.name, climb.controller, emu_s)}


# --------------------------------------------------------------------------- lockstep


def lockstep_climb(spec: Any) -> tuple[dict[str, Any], tuple[str, ...], list[tuple[Any, ...]]]:
    """One lockstep climb of a ``ClimbSpec``: (the ``compare stairs`` run dict, trace
    columns, trace rows). The run dict is :func:`stickslip_sim.stairs.compare.run_climb`'s,
    from the same :func:`run_stairs` call (so the trace is that run's)."""
    from stickslip_sim.stairs.compare import METRICS
    from stickslip_sim.stairs.scenario import run_stairs

    r = run_stairs(spec.controller, spec.scenario, spec.traction, spec.pid, spec.pid)
    run = {"label": spec.label, "controller": spec.controller, "outcome": r.outcome,
           "top": r.top, "time": r.time, "top_reached": r.top,
           "wheels": {str(n): {k: w[k] for k in METRICS} for n, w in r.wheels.items()},
           "totals": r.totals(), "ticks": r.lockstep.ticks}
    return run, r.columns, r.rows


def lockstep_specs(climbs: Sequence[Climb], scn: Any, traction: TractionParams) -> list[Any]:
    """``ClimbSpec`` of each climb (the daemon's parameters, the emulator's plant)."""
    from stickslip_sim.stairs.compare import ClimbSpec

    return [ClimbSpec(c.controller, scn, traction, replace(c.pid, period=scn.period),  # type: ignore[arg-type]
                      c.name) for c in climbs]


# --------------------------------------------------------------------------- Table 3


def reductions(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Traction against each baseline: ``{"vs_default"|"vs_tuned": {"totals": {metric: %},
    "time_change": % (+: traction later; None unless both arrived), "both_top": bool}}``;
    reductions are ``100 * (1 - traction / baseline)`` [%] (positive: traction less)."""
    from stickslip_sim.stairs.compare import METRICS, reduction

    tr = runs["traction"]
    out: dict[str, Any] = {}
    for key, base in (("vs_default", "velocity_default"), ("vs_tuned", "velocity_tuned")):
        b = runs[base]
        both = bool(tr["top"] and b["top"])
        out[key] = {"totals": {k: reduction(tr["totals"][k], b["totals"][k]) for k in METRICS},
                    "time_change": (100.0 * (tr["time"] / b["time"] - 1.0)
                                    if both and b["time"] else None),
                    "both_top": both}
    return out


_ROWS = (("slip distance [m]", "slip_distance", "{:.3f}"),
         ("contact work [J]", "contact_work", "{:.2f}"),
         ("motor energy |P| [J]", "motor_energy", "{:.2f}"))
_HEAD = {"velocity_default": "vel. paper", "velocity_tuned": "vel. tuned", "traction": "traction"}


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:+.1f}%"


def table(bus: dict[str, dict[str, Any]] | None, lockstep: dict[str, dict[str, Any]]) -> str:
    """Table 3 as text: per climb, the bus figures (``bus``; None on the lockstep fallback)
    beside the lockstep ones, per planar wheel and total; arrival, top; reductions."""
    names = [n for n in CLIMBS if n in lockstep]
    srcs: list[tuple[str, dict[str, dict[str, Any]]]] = []
    if bus is not None:
        srcs.append(("bus", bus))
    srcs.append(("lockstep", lockstep))
    w = 10
    head1 = f"{'':22}" + "".join(f"{_HEAD[n]:>{w * len(srcs)}}" for n in names)
    head2 = f"{'':22}" + "".join(f"{s:>{w}}" for _n in names for s, _ in srcs)
    lines = ["Table 3 on the stairs (one side: wheel 1 front, 2 middle, 3 rear)", head1, head2]

    def row(label: str, cell: Callable[[dict[str, Any]], str]) -> None:
        lines.append(f"{label:22}" + "".join(f"{cell(src[n]):>{w}}" for n in names
                                              for _s, src in srcs))

    def figure(where: str, wh: str | None, key: str, fmt: str) -> Callable[[dict[str, Any]], str]:
        def cell(r: dict[str, Any]) -> str:
            return fmt.format(r[where][wh][key] if wh is not None else r[where][key])
        return cell

    for label, key, fmt in _ROWS:
        lines.append(label)
        for wh in PLANAR:
            row(f"  wheel {wh}", figure("wheels", wh, key, fmt))
        row("  total", figure("totals", None, key, fmt))
    row("end of climb [s]", lambda r: f"{r['time']:.2f}")
    row("outcome", lambda r: str(r["outcome"]))
    lines.append("")
    lines.append("traction control vs each baseline (reduction of the totals; + = less):")
    lines.append(f"{'':26}" + "".join(f"{h:>14}" for h in ("slip", "contact work",
                                                           "motor energy", "arrival")))
    for s, src in srcs:
        red = reductions(src)
        for key, lab in (("vs_default", "vs paper gains"), ("vs_tuned", "vs tuned gains")):
            r = red[key]
            t = r["totals"]
            lines.append(f"{f'{lab} ({s})':26}" + "".join(
                f"{_pct(t[m]):>14}" for m in ("slip_distance", "contact_work", "motor_energy"))
                + f"{_pct(r['time_change']):>14}" + ("" if r["both_top"] else "  (not both top)"))
    lines.append("(arrival: change of the arrival time, + = traction later)")
    return "\n".join(lines)


# --------------------------------------------------------------------------- the demo


def lockstep_and_figures(climbs: Sequence[Climb], scn: Any, traction: TractionParams,
                         out: Path, phases: dict[str, dict[str, Any]] | None,
                         gif: bool = True, log: Callable[[str], None] = print,
                         progress: Callable[[int, int], None] | None = None) -> tuple[
                             dict[str, dict[str, Any]], list[Path]]:
    """The climbs in lockstep on two worker processes, then the pictures.

    Lockstep traces go to ``out/<name>/lockstep_trace.csv``. While a worker renders the
    traction climb's animation (``traction_climb.gif``), this process draws Fig. 12
    snapshots of it, Figs. 13 and 15 from the bus logs of ``phases`` (Fig. 13 from the
    emulator's PLANT_TRUTH frames in them; ``fig13_lockstep.png`` from the lockstep traces
    beside it), or from the lockstep traces when ``phases`` is None (the fallback). Returns
    the run dicts (``compare stairs`` format) and the files drawn. ``progress(done, total)``
    after each climb and each picture (e.g. the CLI's progress bar).
    """
    from stickslip_fw.runtime.trace import write_trace

    from stickslip_sim.figures import robot as rf
    from stickslip_sim.figures import stairs as sf

    specs = lockstep_specs(climbs, scn, traction)
    has_traction = any(c.controller == "traction" for c in climbs)
    # climbs, Fig. 12, Fig. 13, Fig. 13 lockstep (with bus logs), Fig. 15, the animation
    total = len(climbs) + 3 + (phases is not None) + (gif and has_traction)
    done = [0]

    def step() -> None:
        done[0] += 1
        if progress is not None:
            progress(min(done[0], total), total)

    if progress is not None:
        progress(0, total)
    runs: dict[str, dict[str, Any]] = {}
    traces: dict[str, Any] = {}
    robot: tuple[Any, Any] | None = None
    gif_f: Future[int] | None = None
    t0 = time.monotonic()
    with ProcessPoolExecutor(max_workers=2) as ex:
        futs = {s.label: ex.submit(lockstep_climb, s) for s in specs}
        for c in climbs:
            run, cols, rows = futs[c.name].result()
            runs[c.name] = run
            d = out / c.name
            d.mkdir(parents=True, exist_ok=True)
            write_trace(d / "lockstep_trace.csv", cols, rows)
            traces[c.name] = sf.trace_from_rows(cols, rows, f"{c.name} (lockstep)")
            log(f"  lockstep {c.name:<17} {run['outcome']} at {run['time']:.2f} s "
                f"({time.monotonic() - t0:.1f} s wall)")
            step()
            if c.controller == "traction":
                robot = (cols, rows)
                if gif:
                    gif_f = ex.submit(rf.animate, cols, rows, scn.geometry, scn.stairs,
                                      out / "traction_climb.gif", 8, 3.0, 60)
        labels = {c.name: c.title + (f" (kp {c.pid.kp:g}, ki {c.pid.ki:g})"
                                     if c.controller == "velocity" else "") for c in climbs}
        written = []
        if robot is not None:
            written.append(out / "fig12_snapshots.png")
            rf.snapshots(robot[0], robot[1], scn.geometry, scn.stairs, written[-1],
                         title="traction control (shipped) on the stairs, lockstep twin "
                               "(cf. Fig. 12)")
        step()
        src = {labels[c.name]: traces[c.name] for c in climbs}
        if phases is not None:
            src = {labels[c.name]: sf.load_source(phases[c.name]["log"]) for c in climbs}
        if all(tr.truth for tr in src.values()):  # the emulator's PLANT_TRUTH in the bus logs
            title13 = ("Fig. 13: slip and dissipation per wheel (from the bus logs)"
                       if phases is not None else
                       "Fig. 13: slip and dissipation per wheel (lockstep)")
            written.append(out / "fig13.png")
            sf.plot_fig13(src, written[-1], title=title13)
        step()
        if phases is not None:
            written.append(out / "fig13_lockstep.png")
            sf.plot_fig13({labels[c.name]: traces[c.name] for c in climbs}, written[-1],
                          title="Fig. 13: slip and dissipation per wheel (lockstep twins)")
            step()
            title = "Fig. 15: applied torque per wheel (from the bus logs)"
        else:
            src = {labels[c.name]: traces[c.name] for c in climbs}
            title = "Fig. 15: applied torque per wheel (lockstep)"
        written.append(out / "fig15.png")
        sf.plot_fig15(src, written[-1], title=title)
        step()
        if gif_f is not None:
            n = gif_f.result()
            step()
            written.append(out / "traction_climb.gif")
            log(f"  pictures and animation ({n} frames): {time.monotonic() - t0:.1f} s wall")
    return runs, written


def load_robot_config(path: Path | None) -> RobotConfig:
    """The robot config (``path``, or the built-in defaults)."""
    return load_config(path) if path is not None else default_config()
