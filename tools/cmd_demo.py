"""``stickslip demo``: the README's main command."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .common import domain_errors


@click.command("demo")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("demo-out"), show_default=True,
              help="Folder for bus logs, traces, summaries and plots (created).")
@click.option("--duration", type=click.FloatRange(min=1.0), default=10.0, show_default=True,
              help="Seconds per phase (velocity control, then traction control).")
@click.option("--interface", "prefer",
              type=click.Choice(["auto", "socketcan", "udp_multicast", "lockstep"]),
              default="auto", show_default=True,
              help="auto: vcan0 if present, else udp_multicast in a private network namespace "
                   "(created here), else in-process lockstep.")
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              default=None, help="Robot config (default: built-in, as config/robot.toml).")
@click.option("--log-format", type=click.Choice([".blf", ".log", ".asc", ".csv"]), default=".blf",
              show_default=True, help="Bus log format (python-can writer).")
@domain_errors
def demo(out_dir: Path, duration: float, prefer: str, config_path: Path | None,
         log_format: str) -> None:
    """Emulator + daemon on a virtual bus: velocity control, then traction control.

    Starts the six-drive emulator, a bus logger and the daemon as separate processes, runs
    each phase for --duration seconds, prints the comparison table and writes bus logs,
    traces, summaries and plots to --out.
    """
    from . import demo as d
    from .launch import choose_transport, ensure_transport

    try:
        t = choose_transport(prefer)
    except RuntimeError as exc:
        raise click.ClickException(str(exc)) from None
    ensure_transport(t)  # may re-exec this command inside a private network namespace
    click.echo(f"bus: {t.interface} {t.channel} ({t.reason})")
    out_dir.mkdir(parents=True, exist_ok=True)
    phases = {}
    for c in d.PHASES:
        click.echo(f"phase {c} control: {duration:g} s")
        try:
            if t.interface == "lockstep":
                phases[c] = d.run_phase_lockstep(c, duration, out_dir, config_path)
            else:
                phases[c] = d.run_phase_realtime(t, c, duration, out_dir, config_path, log_format)
        except RuntimeError as exc:
            raise click.ClickException(f"{c} phase failed: {exc}") from None
    cmp = d.comparison(phases)
    click.echo("")
    click.echo(d.table(cmp))
    from .logtools import load_plot_data, plot_trace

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


COMMANDS: list[click.Command] = [demo]
