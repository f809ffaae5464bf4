"""``stickslip emulate``: the six drives in front of one plant, on a CAN bus (wall clock)."""

from __future__ import annotations

from pathlib import Path

import click
from stickslip_fw.profiles.registry import PROFILES

from stickslip_cli.busopts import bus_options
from stickslip_cli.cmd_run import (
    check_outputs,
    config_option,
    duration_option,
    faults_option,
    force_option,
    load,
    loop_on_bus,
    write_stats,
)
from stickslip_cli.common import domain_errors, echo_json, out_path_option


def _nodes(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple[int, ...] | None:
    if value is None:
        return None
    try:
        nodes = tuple(int(v) for v in value.split(",") if v.strip())
    except ValueError:
        raise click.BadParameter(f"not a list of node ids: {value!r}") from None
    bad = [n for n in nodes if n not in range(1, 7)]
    if bad or not nodes or len(set(nodes)) != len(nodes):
        raise click.BadParameter(f"node ids must be distinct, in 1..6: {value!r}")
    return nodes


def _silence(ctx: click.Context, param: click.Parameter,
             value: tuple[str, ...]) -> list[tuple[int, float, float]]:
    out = []
    for v in value:
        try:
            node_s, window = v.split("@", 1)
            a_s, b_s = window.split("-", 1)
            node, a, b = int(node_s), float(a_s), float(b_s)
        except ValueError:
            raise click.BadParameter(f"expected NODE@FROM-TO (e.g. 3@1.0-1.5), got {v!r}") from None
        if node not in range(1, 7) or not 0 <= a < b:
            raise click.BadParameter(f"need a node 1..6 and 0 <= FROM < TO [s], got {v!r}")
        out.append((node, a, b))
    return out


@click.command("emulate", short_help="Play the six drives and their plant on a CAN bus.")
@config_option
@click.option("--plant", type=click.Choice(["wheel", "stairs"]), default=None,
              help="Plant behind the drives; wheel: independent single-wheel plants of "
                   "section 4.1 with the [emulator] parameters; stairs: the robot on stairs "
                   "(default: [emulator] plant).")
@bus_options(config=False)
@duration_option
@click.option("--nodes", callback=_nodes, default=None,
              help="Comma-separated drive node ids to play (default: 1,2,3,4,5,6).")
@click.option("--silence", multiple=True, callback=_silence, metavar="NODE@FROM-TO",
              help="Fault injection: drive NODE sends no feedback from FROM to TO seconds "
                   "after start (repeatable), e.g. 3@1.0-1.5.")
@click.option("--rt-priority", type=click.IntRange(0, 99), default=0, show_default=True,
              help="SCHED_FIFO priority (and mlockall) for the emulator process, so it answers "
                   "promptly on a loaded machine; 0 = ordinary scheduling. A warning if not "
                   "permitted.")
@click.option("--until-finish", is_flag=True,
              help="Stairs plant: stop when the rear axle passes the finish line (last riser "
                   "+ wheel radius) or the robot is stuck (no 5 mm forward progress of body x "
                   "for 6 s of plant time), as the lockstep climbs do; the summary's climb "
                   "outcome is top, stuck or timeout (120 s of plant time).")
@click.option("--kernel-rx-time/--no-kernel-rx-time", default=True, show_default=True,
              help="Place each received frame at its kernel receive timestamp instead of "
                   "when this process reads it, so a briefly descheduled emulator still "
                   "samples at the SYNC's plant step, and commands that queued up while it was "
                   "stalled feed the drives' watchdogs at their arrival times.")
@click.option("--profile", type=click.Choice(PROFILES), default=None,
              help="Drive protocol (default: the config's [drives] profile, native): "
                   "native (the DBC's DRIVE_* frames) or cia402 (CANopen "
                   "CiA 301 + CiA 402 cyclic synchronous torque, Maxon EPOS4 objects "
                   "of dbc/stickslip_dbc/epos4.eds: boot-up at start, SDO, NMT, PDOs, "
                   "heartbeat, EMCY).")
@click.option("--rated-torque", type=click.FloatRange(0.0, 100.0, min_open=True),
              default=None,
              help="cia402: motor rated torque [Nm] (0x6076 per mille base; default: the "
                   "EDS's 0x6076 in [drives] rated_torque_unit, 0.177 Nm).")
@click.option("--gear-ratio", type=click.FloatRange(0.0, 1000.0, min_open=True),
              default=None, help="cia402: gear ratio (motor/wheel; default [drives], 80).")
@click.option("--efficiency", type=click.FloatRange(0.0, 1.0, min_open=True),
              default=None, help="cia402: gearbox efficiency (default [drives], 0.9).")
@click.option("--truth/--no-truth", default=True, show_default=True,
              help="Native profile: after each SYNC's feedback, send every drive's plant truth "
                   "(PLANT_TRUTH_n, 0x6E1-0x6E6: slip velocity, slip distance, contact work; "
                   "simulation only), so the bus log alone gives Fig. 13.")
@out_path_option("Also write the exit summary as JSON to this file.", name="--stats-json")
@force_option
@faults_option
@click.pass_context
@domain_errors
def emulate(ctx: click.Context, config_path: Path | None, plant: str | None,
            interface: str | None, channel: str | None, bitrate: int | None,
            duration: float | None, nodes: tuple[int, ...] | None,
            silence: list[tuple[int, float, float]],
            rt_priority: int, until_finish: bool, kernel_rx_time: bool, profile: str | None,
            rated_torque: float | None, gear_ratio: float | None, efficiency: float | None,
            truth: bool, stats_json: Path | None, force: bool, faults: str | None) -> None:
    """Play the six Maxon drives: answer each SYNC, apply commands, heartbeat, watchdog.

    One plant behind all drives steps at its own step (wheel 1 ms, stairs 0.5 ms: the
    contact's converged one) or at [emulator] plant_dt if the config sets it (reported on
    stderr when that differs from the plant's own), locked to the wall clock; each drive
    answers a SYNC at once with its encoder sampled at SYNC time, applies a torque
    command at the next SYNC, and engages its timeout action (default hold) when valid torque
    commands stop for [emulator] command_timeout. Stops on SIGTERM/SIGINT (or --duration,
    or with --until-finish at the end of the climb) and prints a JSON summary (with the stairs
    plant: per-wheel slip, contact work and motor energy, the body pose and the climb).
    With --profile cia402 the drives are CANopen slaves (CiA 402 CST) that a cia402 master
    boots by NMT and SDO; target torque in per mille of --rated-torque through
    --gear-ratio and --efficiency.
    """
    from stickslip_sim.emulate import prepare_emulator, run_emulator

    cfg = load(config_path)
    try:  # a plant that cannot be built fails here, in one line, before the bus opens
        setup = prepare_emulator(cfg, plant=plant, nodes=nodes, until_finish=until_finish,
                                 profile=profile, rated_torque=rated_torque,
                                 gear_ratio=gear_ratio, efficiency=efficiency)
    except ValueError as exc:
        if until_finish and str(exc).startswith("needs a plant with a body"):
            raise click.BadParameter(str(exc), param_hint="--until-finish") from None
        raise
    if setup.step_note is not None:
        click.echo(setup.step_note, err=True)
    check_outputs(force, stats_json)
    with loop_on_bus(ctx, cfg, interface, channel, bitrate) as (adapter, bus, early):
        if faults:
            from stickslip_sim.harness.faults.bus import FaultBus, FaultSpec

            bus = FaultBus(bus, FaultSpec.from_json(faults))
        summary = run_emulator(setup, bus, adapter=adapter, nodes=nodes, silence=silence,
                               rt_priority=rt_priority, kernel_rx_time=kernel_rx_time,
                               truth=truth, duration=duration, early=early)
    if faults:
        import can

        summary["faults"] = bus.counts()
        can.BusABC.shutdown(bus)  # the wrapper; the wrapped bus was shut down above
    write_stats(stats_json, summary, force)
    echo_json(summary)

COMMANDS: list[click.Command] = [emulate]
