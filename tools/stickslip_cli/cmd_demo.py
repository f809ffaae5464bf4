"""``stickslip demo``: the README's main command."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import click

from stickslip_cli.common import Progress, domain_errors, require_extra
from stickslip_cli.inputs import TOML_FILE, sim_seconds


@click.command("demo", short_help="Emulator, daemon and logger: velocity vs traction control.")
@click.option("--plant", type=click.Choice(["stairs", "wheel"]), default="stairs",
              show_default=True,
              help="stairs: the robot climbing the stairs (Table 3: velocity control at the "
                   "paper's and at the tuned gains, then traction control, each to the finish "
                   "line); wheel: the single-wheel plant, velocity then traction control for "
                   "--duration each.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("demo-out"), show_default=True,
              help="Folder for bus logs, traces, summaries and plots (created).")
@click.option("--duration", type=sim_seconds(1.0), default=10.0, show_default=True,
              help="Seconds per phase (velocity control, then traction control; --plant "
                   "wheel only: a stairs climb ends at the finish line).")
@click.option("-i", "--interface", "prefer", default="auto", show_default=True,
              help="python-can interface of the demo's own bus: socketcan (a vcan* channel), "
                   "udp_multicast (in a private network namespace, created here), or lockstep "
                   "(in-process); auto: vcan0 if present, else udp_multicast, else lockstep. "
                   "Never a real bus (the emulator plays the drives).")
@click.option("-c", "--channel", default=None,
              help="Bus channel: socketcan's vcan* (default vcan0) or udp_multicast's group "
                   "(default 239.74.163.2).")
@click.option("--config", "config_path",
              type=TOML_FILE,
              default=None, help="Robot config (default: built-in, as config/robot.toml).")
@click.option("--log-format", type=click.Choice([".blf", ".log", ".asc", ".csv"]), default=".blf",
              show_default=True, help="Bus log format (python-can writer).")
@click.option("--max-time", type=sim_seconds(0.01), default=None,
              help="Stairs, lockstep fallback only: give up a climb after this much plant "
                   "time [s] (default 120; a short value makes a quick check).")
@click.option("--no-animation", is_flag=True,
              help="Stairs: skip the GIF of the traction climb (saves ~10 s).")
@click.pass_context
@domain_errors
def demo(ctx: click.Context, plant: str, out_dir: Path, duration: float, prefer: str,
         channel: str | None, config_path: Path | None, log_format: str, max_time: float | None,
         no_animation: bool) -> None:
    """Emulator + daemon on a virtual bus: velocity control against traction control.

    --plant stairs (default): three climbs of the robot to the finish line (velocity control
    at the paper's gains kp 3, ki 30, at the tuned gains, and traction control with the
    shipped parameters), each as the emulator, a bus logger and the daemon in separate
    processes; prints Table 3 from the emulator's plant truth over the bus next to the
    lockstep figures of the same climbs, and writes bus logs, traces, summary.json, Fig. 12
    snapshots, Figs. 13 and 15 and an animation of the traction climb to --out.

    --plant wheel: the single-wheel plant, velocity then traction control for --duration
    seconds each; prints the comparison table and writes logs, traces and plots.
    """
    from stickslip_sim.harness.launch import choose_transport, ensure_transport

    require_extra("matplotlib", *(["mujoco"] if plant == "stairs" else []))  # plots, robot
    src = ctx.get_parameter_source("duration")
    if plant == "stairs" and src is not None and src.name == "COMMANDLINE":
        raise click.BadParameter("is for --plant wheel (a stairs climb ends at the finish "
                                 "line or stuck)", param_hint="'--duration'")
    if plant == "wheel" and (max_time is not None or no_animation):
        raise click.UsageError("--max-time and --no-animation are for --plant stairs")
    try:
        t = choose_transport(prefer, channel)
    except ValueError as exc:
        hint = "'--channel'" if str(exc).startswith("channel") else "'--interface'"
        raise click.BadParameter(str(exc), param_hint=hint) from None
    except RuntimeError as exc:
        raise click.ClickException(str(exc)) from None
    if plant == "stairs" and max_time is not None and t.interface != "lockstep":
        raise click.BadParameter("applies to the lockstep fallback only (--interface "
                                 "lockstep); the emulator ends a climb itself",
                                 param_hint="'--max-time'")
    ensure_transport(t)  # may re-exec this command inside a private network namespace
    click.echo(f"bus: {t.interface} {t.channel} ({t.reason})")
    out_dir.mkdir(parents=True, exist_ok=True)
    if plant == "stairs":
        _demo_stairs(t, out_dir, config_path, log_format, max_time, not no_animation)
        return
    _demo_wheel(t, out_dir, duration, config_path, log_format)


def _demo_wheel(t: Any, out_dir: Path, duration: float, config_path: Path | None,
                log_format: str) -> None:
    """The single-wheel demo (velocity then traction control, ``duration`` [s] each)."""
    from stickslip_sim.demo import wheel as d

    phases = {}
    for c in d.PHASES:
        click.echo(f"phase {c} control: {duration:g} s")
        try:
            if t.interface == "lockstep":
                phases[c] = d.run_phase_lockstep(c, duration, out_dir, config_path)
            else:
                phases[c] = d.run_phase_realtime(
                    t, c, duration, out_dir, config_path, log_format,
                    progress=Progress(f"  {c}", unit="s"))
        except RuntimeError as exc:
            raise click.ClickException(f"{c} phase failed: {exc}") from None
    cmp = d.comparison(phases)
    click.echo("")
    click.echo(d.table(cmp))
    from stickslip_sim.figures.log import load_plot_data, plot_trace

    plots = []
    for c, ph in phases.items():
        png = out_dir / f"{c}.png"
        plot_trace(load_plot_data(ph["log"] or ph["trace"]), png, title=f"{c} control")
        plots.append(png)
    cmp_png = out_dir / "comparison.png"
    d.plot_comparison(phases, cmp_png)
    plots.append(cmp_png)
    (out_dir / "summary.json").write_text(json.dumps(
        {"transport": t.__dict__, "comparison": cmp, "phases": phases}, indent=2, default=str))
    click.echo("")
    click.echo(f"wrote {out_dir}/: " + ", ".join(p.name for p in plots)
               + ", summary.json, per-phase bus logs, traces and summaries")


def _demo_stairs(t: Any, out_dir: Path, config_path: Path | None, log_format: str,
                 max_time: float | None, gif: bool) -> None:
    """The stairs demo: three climbs over the bus (or in lockstep), Table 3, pictures."""
    from stickslip_sim.demo import stairs as ds
    from stickslip_sim.stairs.compare import load_baseline

    t_start = time.monotonic()
    cfg = ds.load_robot_config(config_path)
    scn = ds.scenario_of(cfg, max_time)
    climbs = ds.climbs_of(cfg, scn, load_baseline())
    realtime = t.interface != "lockstep"
    phases: dict[str, dict[str, Any]] | None = None
    if realtime:
        phases = {}
        for i, c in enumerate(climbs, 1):
            click.echo(f"climb {i}/{len(climbs)}: {c.title} (daemon --controller "
                       f"{c.controller}, [velocity] kp {c.pid.kp:g} ki {c.pid.ki:g}): "
                       f"emulator + logger + daemon")
            try:
                ph = ds.run_realtime(t, c, out_dir, config_path, log_format, progress=Progress(
                    f"  {c.name:<18} climbing", unit="s wall"))
            except RuntimeError as exc:
                raise click.ClickException(f"{c.name} climb failed: {exc}") from None
            r, dm = ph["run"], ph["daemon"]
            click.echo(f"  {r['outcome']} at {r['time']:.2f} s plant time, {ph['wall_s']:.1f} s "
                       f"wall; {dm.get('ticks')} ticks, {dm.get('overruns')} overruns, "
                       f"{dm.get('skipped')} skipped; frames {ph['frames_sent']} sent, "
                       f"{ph['frames_logged']} logged")
            phases[c.name] = ph
    click.echo("lockstep: the same climbs" + (" (for the figures beside them and the "
                                              "pictures)" if realtime else ""))
    try:
        lock, written = ds.lockstep_and_figures(
            climbs, scn, cfg.traction, out_dir, phases, gif=gif, log=click.echo,
            progress=Progress("demo: lockstep climbs and figures [steps]"))
    except ValueError as exc:
        raise click.ClickException(f"figures: {str(exc).splitlines()[0]}") from None
    bus = {n: ph["run"] for n, ph in phases.items()} if phases is not None else None
    click.echo("")
    click.echo(ds.table(bus, lock))
    wall = time.monotonic() - t_start
    summary = {
        "transport": t.__dict__, "plant": "stairs",
        "climbs": {c.name: {"controller": c.controller, "title": c.title,
                            "velocity_gains": {"kp": c.pid.kp, "ki": c.pid.ki, "kd": c.pid.kd}}
                   for c in climbs},
        "bus": bus, "lockstep": lock,
        "reductions": {"bus": ds.reductions(bus) if bus is not None else None,
                       "lockstep": ds.reductions(lock)},
        "phases": phases, "finish_x": scn.finish_x, "wall_s": round(wall, 1)}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    click.echo("")
    click.echo(f"wrote {out_dir}/: " + ", ".join(p.name for p in written)
               + ", summary.json; per climb: "
               + ("config.toml, bus log, daemon trace, " if realtime else "")
               + f"lockstep_trace.csv ({wall:.0f} s wall)")


COMMANDS: list[click.Command] = [demo]
