"""``stickslip bench ...``: benchmarks that print JSON."""

from __future__ import annotations

import click

from .common import domain_errors, echo_json


@click.group()
def bench() -> None:
    """Benchmarks (JSON on stdout). Quote medians; these machines are noisy."""


@bench.command("controller")
@click.option("--ticks", type=click.IntRange(min=100), default=20000, show_default=True,
              help="Measured 6-wheel ticks.")
@click.option("--lockstep-runs", type=click.IntRange(min=1), default=3, show_default=True,
              help="20 s lockstep runs timed for the real-time multiple.")
@click.option("--no-gc-freeze", is_flag=True, help="Leave the garbage collector on while timing.")
@domain_errors
def bench_controller(ticks: int, lockstep_runs: int, no_gc_freeze: bool) -> None:
    """Cost of one full 6-wheel tick (decode, 6 steps, encode) and lockstep speed."""
    from .benchmarks import bench_controller as run

    echo_json(run(ticks=ticks, lockstep_runs=lockstep_runs, freeze_gc=not no_gc_freeze))


@bench.command("bus")
@click.option("--bitrate", type=click.IntRange(min=10_000), default=1_000_000, show_default=True,
              help="CAN bit rate [bit/s].")
@click.option("--period", type=click.FloatRange(min=0.0005), default=0.01, show_default=True,
              help="Controller period [s].")
@domain_errors
def bench_bus(bitrate: int, period: float) -> None:
    """CAN bus load of six wheels at 100 Hz from the DBC's frames, worst-case stuffing."""
    from .benchmarks import bench_bus as run

    echo_json(run(bitrate=bitrate, period=period))


COMMANDS = [bench]
