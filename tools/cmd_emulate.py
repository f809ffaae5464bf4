"""``stickslip emulate``: the six drives, each with its own plant, on a CAN bus (wall clock)."""

from __future__ import annotations

from pathlib import Path

import click

from .cmd_run import (
    bus_options,
    config_option,
    duration_option,
    load,
    loop_on_bus,
    check_outputs,
    force_option,
    write_stats,
)
from .common import domain_errors, echo_json, out_path_option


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


@click.command("emulate")
@config_option
@click.option("--plant", type=click.Choice(["wheel"]), default=None,
              help="Plant behind every drive; wheel: the single-wheel plant of section 4.1 "
                   "with the [emulator] parameters (default: [emulator] plant).")
@bus_options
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
@out_path_option("Also write the exit summary as JSON to this file.", name="--stats-json")
@force_option
@click.option("--faults", "faults", default=None, metavar="SPEC",
              help="Testing: wrap the bus in the seeded fault-injecting bus (JSON spec, see "
                   "stickslip_sim.faultbus.FaultSpec).")
@click.pass_context
@domain_errors
def emulate(ctx: click.Context, config_path: Path | None, plant: str | None,
            interface: str | None, channel: str | None, duration: float | None,
            nodes: tuple[int, ...] | None, silence: list[tuple[int, float, float]],
            rt_priority: int, stats_json: Path | None, force: bool, faults: str | None) -> None:
    """Play the six Maxon drives: answer each SYNC, apply commands, heartbeat, watchdog.

    Each drive has its own plant stepping at [emulator] plant_dt (1 ms) locked to the wall
    clock, answers a SYNC at once with its encoder sampled at SYNC time, applies a torque
    command at the next SYNC, and engages its timeout action (default hold) when valid torque
    commands stop for [emulator] command_timeout. Stops on SIGTERM/SIGINT (or --duration)
    and prints a JSON summary.
    """
    from stickslip_fw.shell.rt import RtConfig, apply_rt, undo_rt
    from stickslip_sim.emulate_rt import RealtimeEmulator

    cfg = load(config_path)
    if plant is not None and plant != cfg.emulator.plant:  # pragma: no cover - one plant kind
        raise click.BadParameter(f"unknown plant {plant!r}", param_hint="--plant")
    check_outputs(force, stats_json)
    with loop_on_bus(ctx, cfg, interface, channel) as (adapter, bus, early):
        if faults:
            from stickslip_sim.faultbus import FaultBus, FaultSpec

            bus = FaultBus(bus, FaultSpec.from_json(faults))
        emu = RealtimeEmulator(cfg, bus, nodes=nodes, adapter=adapter, silence=silence)
        early.forward_to(emu)
        rep = apply_rt(RtConfig(priority=rt_priority, mlockall=True)) if rt_priority else None
        try:
            summary = emu.run(duration)
        finally:
            if rep is not None:
                undo_rt(rep)
        if rep is not None:
            summary["rt"] = {s.name: s.applied for s in rep.steps if s.requested}
    if faults:
        import can

        summary["faults"] = bus.counts()
        can.BusABC.shutdown(bus)  # the wrapper; the wrapped bus was shut down above
    write_stats(stats_json, summary, force)
    echo_json(summary)


COMMANDS: list[click.Command] = [emulate]
