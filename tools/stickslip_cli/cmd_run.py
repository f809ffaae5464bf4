"""``stickslip run``: the real-time controller daemon on a CAN bus."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click
from stickslip_fw.profiles.registry import PROFILES

from stickslip_cli.busopts import bus_options, open_cli_bus
from stickslip_cli.common import adapter_from, domain_errors, echo_json, out_path_option
from stickslip_cli.inputs import TOML_FILE, run_seconds

__all__ = ["COMMANDS", "config_option", "loop_on_bus", "run"]



def config_option(fn: Callable[..., Any]) -> Callable[..., Any]:
    return click.option(
        "--config", "config_path", type=TOML_FILE,
        default=None,
        help="Robot config TOML (see config/robot.toml); default: the built-in defaults.",
    )(fn)


def duration_option(fn: Callable[..., Any]) -> Callable[..., Any]:
    return click.option("--duration", type=run_seconds(), default=None,
                        help="Stop after this many seconds [s]; default: run until "
                             "SIGTERM/SIGINT/SIGHUP.")(fn)


def load(config_path: Path | None) -> Any:
    """The config from the file, or the defaults (:func:`stickslip_fw.runtime.entry.load`)."""
    from stickslip_fw.runtime.entry import load as load_config

    return load_config(config_path)


def check_outputs(force: bool, *paths: Path | None) -> None:
    """Refuse (one line, exit 1) an output that exists (without --force) or is a symlink,
    before any work starts."""
    from stickslip_fw.files import OutputFileError
    from stickslip_fw.runtime import entry

    try:
        entry.check_outputs(force, *paths)
    except OutputFileError as exc:
        raise click.ClickException(str(exc)) from None


def write_stats(path: Path | None, summary: dict[str, Any], force: bool = False) -> None:
    """The summary as JSON, written atomically (:func:`stickslip_fw.runtime.entry.write_summary`).

    If the file cannot be written (a full disk) the summary is not lost: it is printed on
    stdout, then a one-line error (exit 1); no partial file, no temporary file.
    """
    from stickslip_fw.files import OutputFileError
    from stickslip_fw.runtime.entry import write_summary

    try:
        write_summary(path, summary, force)
    except OutputFileError as exc:
        echo_json(summary)
        raise click.ClickException(f"{exc} (the summary is on stdout)") from None


def force_option(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``--force`` for run and emulate: :func:`stickslip_cli.common.force_option`, exposed."""
    from stickslip_cli.common import force_option as shared

    deco: Callable[[Callable[..., Any]], Callable[..., Any]] = shared(
        expose=True, help_text="Overwrite existing output files (never through a symlink).")
    return deco(fn)


def faults_option(fn: Callable[..., Any]) -> Callable[..., Any]:
    return click.option("--faults", "faults", default=None, metavar="SPEC",
                        help="Testing: wrap the bus in the seeded fault-injecting bus (JSON "
                             "spec, see stickslip_sim.harness.faults.bus.FaultSpec).")(fn)


@contextlib.contextmanager
def loop_on_bus(ctx: click.Context, cfg: Any, interface: str | None,
                channel: str | None,
                bitrate: int | None = None) -> Iterator[tuple[Any, Any, Any]]:
    """(adapter, bus, early signals) for a long-running loop command.

    Signals that arrive during start-up are recorded (forward them with
    ``early.forward_to(loop)``); on exit the bus is shut down and the handlers restored.
    """
    from stickslip_fw.runtime.stop import EarlySignals

    early = EarlySignals()
    try:
        adapter = adapter_from(ctx)
        # the robot config's [bus] (or its built-in defaults) when the options do not say
        bus = open_cli_bus(interface, channel, bitrate, cfg=cfg, fallback_to_cfg=True)
        try:
            yield adapter, bus, early
        finally:
            bus.shutdown()
    finally:
        early.restore()


@click.command("run", short_help="Run the controller daemon (the 10 ms SYNC loop on CAN).")
@config_option
@click.option("--controller", type=click.Choice(["traction", "velocity"]), default=None,
              help="traction: the [wheels] assignment (paper: front wheels PID velocity, "
                   "middle and rear traction control; the default); velocity: every wheel "
                   "PID velocity control (the conventional baseline).")
@bus_options(config=False)
@duration_option
@click.option("--profile", type=click.Choice(PROFILES), default=None,
              help="Drive protocol (default: the config's [drives] profile, native): native "
                   "(the DBC's DRIVE_* frames) or cia402 (CANopen CiA 402 cyclic synchronous "
                   "torque: the drives are booted by NMT and SDO first; see docs/bring-up.md).")
@click.option("--require-rt", is_flag=True,
              help="Refuse to start unless every [rt] setting (SCHED_FIFO, affinity, "
                   "mlockall) is permitted.")
@click.option("--no-rt", is_flag=True, help="Skip all [rt] settings (ordinary scheduling).")
@out_path_option("Per-tick trace CSV (t, wheel, omega, alpha_hat, state, torque); "
                 "default: [loop] trace.", name="--trace")
@out_path_option("Also write the exit summary as JSON to this file.", name="--stats-json")
@force_option
@faults_option
@click.pass_context
@domain_errors
def run(ctx: click.Context, config_path: Path | None, controller: str | None,
        interface: str | None, channel: str | None, bitrate: int | None,
        duration: float | None, profile: str | None, require_rt: bool, no_rt: bool,
        trace: Path | None,
        stats_json: Path | None, force: bool, faults: str | None) -> None:
    """Run the controller daemon: the SYNC-driven loop on CAN (default 10 ms).

    Each tick: SYNC, collect the six drives' feedback until [loop] collect_deadline, compute
    (traction or PID per wheel), send six torque commands, six telemetry frames and a status
    frame. Stops on SIGTERM/SIGINT/SIGHUP (or --duration): zero torque and disable to every drive,
    trace flushed, the summary printed as JSON, exit 0.
    """
    from stickslip_fw.runtime.entry import run_daemon, summary_failures
    from stickslip_fw.runtime.rt import RtError

    if require_rt and no_rt:
        raise click.UsageError("--require-rt and --no-rt exclude each other")
    cfg = load(config_path)
    check_outputs(force, trace if trace is not None else cfg.trace_path(), stats_json)
    with loop_on_bus(ctx, cfg, interface, channel, bitrate) as (adapter, bus, early):
        if faults:
            from stickslip_sim.harness.faults.bus import FaultBus, FaultSpec

            bus = FaultBus(bus, FaultSpec.from_json(faults))
        try:
            summary, trace_path = run_daemon(
                cfg, bus, adapter=adapter, controller=controller, profile=profile,
                trace=trace, rt=not no_rt, require_rt=require_rt, force=force,
                duration=duration, early=early)
        except RtError as exc:
            raise click.ClickException(str(exc)) from None
    if faults:
        import can

        summary["faults"] = bus.counts()
        can.BusABC.shutdown(bus)  # the wrapper; the wrapped bus was shut down above
    write_stats(stats_json, summary, force)
    echo_json(summary)
    failures = summary_failures(summary, trace_path)
    if failures:
        raise click.ClickException(failures[0])

COMMANDS: list[click.Command] = [run]
