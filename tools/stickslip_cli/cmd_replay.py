"""``stickslip replay LOG``: a recorded bus log's feedback through the controller, offline."""

from __future__ import annotations

import json
from pathlib import Path

import click

from stickslip_cli.common import adapter_from, domain_errors, force_option, out_path_option
from stickslip_cli.inputs import TOML_FILE, InputFile

__all__ = ["COMMANDS", "replay"]

PLOT_SUFFIXES = (".png", ".svg", ".pdf")


@click.command("replay", short_help="Replay a bus log through the controller and compare.")
@click.argument("log", type=InputFile(None))
@click.option("--config", "config_path", default=None,
              type=TOML_FILE,
              help="The robot config the recorded run used (default: the built-in one, as "
                   "`stickslip run` without --config).")
@click.option("--params", "params_path", default=None,
              type=TOML_FILE,
              help="TOML whose tables are merged over the config key by key, to replay with "
                   "other parameters (e.g. [traction] k_i = 5).")
@click.option("--controller", type=click.Choice(["traction", "velocity"]), default=None,
              help="As `run --controller` of the recorded run (velocity: every wheel PID).")
@click.option("--tolerance", type=click.FloatRange(0.0, 100.0), default=0.0, show_default=True,
              help="Torque difference [Nm] that counts as a divergence (commands are compared "
                   "at the DBC's resolution, 0.001 Nm).")
@force_option
@out_path_option("Plot recorded and replayed torque per wheel and their difference "
                 "(.png, .svg or .pdf).", name="--plot")
@click.option("--profile", type=click.Choice(["native", "cia402"]), default=None,
              help="Drive profile of LOG (default: told from the log).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--check", is_flag=True, help="Exit 1 if the replay diverges.")
@click.pass_context
@domain_errors
def replay(ctx: click.Context, log: Path, config_path: Path | None, params_path: Path | None,
           controller: str | None, tolerance: float, plot: Path | None, profile: str | None,
           as_json: bool,
           check: bool) -> None:
    """Feed LOG's drive feedback through the controller node and compare its commands.

    The same ControllerNode as the daemon and lockstep runs, tick by tick from the recorded
    SYNCs, with no bus and no clock. Prints the first tick where a replayed torque command
    (or mode) differs from the recorded DRIVE_COMMAND and the largest difference, up to the
    recorded controller's shutdown.

    \b
    Examples:
      stickslip replay run.blf
      stickslip replay run.blf --config robot.toml --params softer.toml --plot diff.png
      stickslip replay run.blf --json --check
    """
    from stickslip_fw.buslog import logio
    from stickslip_fw.buslog import replay as rp

    if plot is not None and plot.suffix.lower() not in PLOT_SUFFIXES:
        raise click.BadParameter(f"{plot.name}: name it {', '.join(PLOT_SUFFIXES)}",
                                 param_hint="--plot")
    logio.check_log_suffix(log, mode="read")
    cfg = rp.load_replay_config(config_path, params_path)
    adapter = adapter_from(ctx)
    tol = max(tolerance, 1e-9)
    res = rp.replay_log(log, cfg, controller=controller, adapter=adapter, tolerance=tol,
                        profile=profile)
    if res.ticks == 0:
        raise click.ClickException(f"{log.name}: no SYNC frames: not a log of a controller run")
    if res.compared == 0:
        raise click.ClickException(f"{log.name}: no DRIVE_COMMAND frames to compare with")
    if plot is not None:
        rp.plot_replay(res, plot, title=f"replay of {log.name}")
    if as_json:
        d = res.as_dict()
        d["log"] = str(log)
        if plot is not None:
            d["plot"] = str(plot)
        click.echo(json.dumps(d, indent=2))
    else:
        for line in res.lines():
            click.echo(line)
        if plot is not None:
            click.echo(f"wrote {plot}")
    if check and res.diverged:
        raise click.exceptions.Exit(1)


COMMANDS: list[click.Command] = [replay]
