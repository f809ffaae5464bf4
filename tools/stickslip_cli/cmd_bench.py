"""``stickslip bench ...``: benchmarks that print JSON."""

from __future__ import annotations

from pathlib import Path

import click
from stickslip_fw.profiles.registry import DEFAULT_PROFILE, PROFILES

from stickslip_cli.common import Progress, domain_errors, echo_json
from stickslip_cli.execopts import check_executor, executor_option
from stickslip_cli.inputs import TOML_FILE, run_seconds


@click.group(short_help="Benchmarks: controller, bus, loop, simulation (JSON).")
def bench() -> None:
    """Benchmarks (JSON on stdout). Quote medians; these machines are noisy."""


@bench.command("controller", short_help="Cost of one 6-wheel controller tick, lockstep speed.")
@click.option("--ticks", type=click.IntRange(100, 10_000_000), default=20000, show_default=True,
              help="Measured 6-wheel ticks.")
@click.option("--lockstep-runs", type=click.IntRange(1, 1000), default=3, show_default=True,
              help="20 s lockstep runs timed for the real-time multiple.")
@click.option("--no-gc-freeze", is_flag=True, help="Leave the garbage collector on while timing.")
@click.option("--profile", type=click.Choice(PROFILES), default=DEFAULT_PROFILE,
              show_default=True, help="Drive profile of the frames decoded and encoded.")
@domain_errors
def bench_controller(ticks: int, lockstep_runs: int, no_gc_freeze: bool, profile: str) -> None:
    """Cost of one full 6-wheel tick (decode, 6 steps, encode) and lockstep speed."""
    from stickslip_sim.harness.benchmarks import bench_controller as run

    echo_json(run(ticks=ticks, lockstep_runs=lockstep_runs, freeze_gc=not no_gc_freeze,
                  profile=profile))


@bench.command("bus", short_help="Bus load of six wheels at 100 Hz, worst-case stuffing.")
@click.option("--bitrate", type=click.IntRange(10_000, 8_000_000), default=1_000_000,
              show_default=True,
              help="CAN bit rate [bit/s].")
@click.option("--period", type=click.FloatRange(0.0005, 1.0), default=0.01, show_default=True,
              help="Controller period [s].")
@click.option("--profile", type=click.Choice(PROFILES), default=DEFAULT_PROFILE,
              show_default=True, help="Drive profile whose frames are counted.")
@domain_errors
def bench_bus(bitrate: int, period: float, profile: str) -> None:
    """CAN bus load of six wheels at 100 Hz from the DBC's frames, worst-case stuffing."""
    from stickslip_sim.harness.benchmarks import bench_bus as run

    echo_json(run(bitrate=bitrate, period=period, profile=profile))


@bench.command("loop", short_help="Real-time loop lateness and SYNC-to-command latency.")
@click.option("--duration", type=run_seconds(1.0, min_open=False), default=60.0, show_default=True,
              help="Daemon run time per configuration [s].")
@click.option("--load", "load", type=click.IntRange(0, 64), default=2, show_default=True,
              help="CPU-hog processes for the loaded runs (0: idle only).")
@click.option("--rt", "rt_mode", type=click.Choice(["both", "on", "off"]), default="both",
              show_default=True, help="Measure with RT settings, without, or both.")
@click.option("--interface", "prefer", type=click.Choice(["auto", "socketcan", "udp_multicast"]),
              default="auto", show_default=True,
              help="Bus between the processes; auto: vcan0 if present, else udp_multicast in a "
                   "private network namespace (created here).")
@click.option("--config", "config_path",
              type=TOML_FILE,
              default=None, help="Robot config for daemon and emulator (default: built-in).")
@click.option("--profile", type=click.Choice(PROFILES), default=None,
              help="Drive profile of daemon and emulator (default: the config's).")
@click.option("--keep", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Keep logs and summaries in this folder.")
@domain_errors
def bench_loop(duration: float, load: int, rt_mode: str, prefer: str, config_path: Path | None,
               profile: str | None, keep: Path | None) -> None:
    """Tick lateness, compute time, overruns and SYNC-to-command latency across processes.

    Daemon, emulator and a bus logger run as separate processes; configurations: RT
    settings off/on, idle and with --load CPU hogs. Takes about 4 x --duration.
    """
    from stickslip_sim.harness.launch import choose_transport, ensure_transport
    from stickslip_sim.harness.loopbench import bench_loop as run

    try:
        t = choose_transport(prefer)
    except RuntimeError as exc:
        raise click.ClickException(str(exc)) from None
    if t.interface == "lockstep":
        raise click.ClickException(f"bench loop needs a cross-process bus: {t.reason}")
    ensure_transport(t)  # may re-exec this command inside a private network namespace
    modes = {"both": (False, True), "on": (True,), "off": (False,)}[rt_mode]
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
    bar = Progress("bench loop [configurations]")
    res = run(t, duration, load, modes, config_path, keep, count=bar, profile=profile,
              progress=lambda s: bar.write(f"bench loop: {s}") if bar.enabled
              else click.echo(f"bench loop: {s}", err=True))
    echo_json(res)


def _floats(text: str, what: str, lo: float, hi: float) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise click.BadParameter(f"{what}: comma-separated numbers, got {text!r}") from None
    if not vals or any(not lo <= v <= hi for v in vals):
        raise click.BadParameter(f"{what}: each in [{lo:g}, {hi:g}], got {text!r}")
    return vals


@bench.command("contact", short_help="Convergence of the climbs in step and damping.")
@click.option("--dt", "dt_ms", default=None,
              help="Plant steps [ms], comma-separated (default 1,0.5,0.25; with --stairs "
                   "1,0.5,0.25,0.125).")
@click.option("--c", "c_list", default=None,
              help="Eq. 17 damping coefficients [N s/mm], comma-separated (default "
                   "1,2,5,10,20; with --stairs 20, eq. 17's).")
@click.option("--controller", "controllers",
              type=click.Choice(["traction", "velocity_tuned", "velocity_default", "velocity"]),
              multiple=True,
              help="Climbs (repeatable; default Table 3's: traction, velocity_tuned, "
                   "velocity_default; velocity: every wheel the shipped front PID; with "
                   "--stairs: traction and velocity).")
@click.option("--max-iter", type=click.IntRange(1, 100), default=None,
              help="Contact solves per step (default the shipped 8; 1: never redone).")
@click.option("--stairs", "stairs_list", default=None,
              help="The seed study: these shipped stairs (comma-separated, e.g. "
                   "reference,building), each with its robot and friction, over --seeds "
                   "jitter seeds per step and damping, on --executor.")
@click.option("--seeds", type=click.IntRange(1, 100), default=5, show_default=True,
              help="With --stairs: jitter seeds per cell.")
@click.option("--jitter", "jitter_ms", type=click.FloatRange(0.0, 9.0), default=1.0,
              show_default=True, help="With --stairs: SYNC sample jitter bound [ms].")
@executor_option
@click.option("--markdown", is_flag=True, help="Print the table of docs/robot.md, not JSON.")
@domain_errors
def bench_contact(dt_ms: str | None, c_list: str | None, controllers: tuple[str, ...],
                  max_iter: int | None, stairs_list: str | None, seeds: int, jitter_ms: float,
                  executor_spec: str, workers: int | None, markdown: bool) -> None:
    """The reference climbs (shipped controllers, reference stairs) for every plant step and
    eq. 17 damping, one after the other: slip, contact work, arrival, normal damping's share
    of the contact dissipation, the energy residual and the trace's contact-law check.

    With --stairs: the seed study (the shipped traction and velocity control on each stairs,
    over jitter seeds): per cell the top fraction and the median and range of slip, work and
    arrival, the deviation from the half and the quarter step and whether it is within 2 %."""
    from stickslip_sim.stairs.convergence import CLIMBS, convergence
    from stickslip_sim.stairs.convergence import markdown as table

    if stairs_list is not None:
        _contact_study(stairs_list, dt_ms, c_list, controllers, seeds, jitter_ms,
                       executor_spec, workers, markdown)
        return
    dts = [v * 1e-3 for v in _floats(dt_ms or "1,0.5,0.25", "--dt", 0.05, 5.0)]
    cs = _floats(c_list or "1,2,5,10,20", "--c", 0.0, 1000.0)
    bar = Progress("bench contact [climbs]")
    rows = convergence(dts, cs, controllers or CLIMBS[:3], progress=bar, max_iter=max_iter)
    if markdown:
        click.echo(table(rows), nl=False)
    else:
        echo_json({"bench": "contact", "rows": rows})


def _contact_study(stairs_list: str, dt_ms: str | None, c_list: str | None,
                   controllers: tuple[str, ...], seeds: int, jitter_ms: float,
                   executor_spec: str, workers: int | None, markdown: bool) -> None:
    from stickslip_sim.stairs.catalog import STAIRS_FILES
    from stickslip_sim.stairs.compare import make_executor
    from stickslip_sim.stairs.convergence import study, study_markdown, study_summary

    check_executor(executor_spec)
    names = [n.strip() for n in stairs_list.split(",") if n.strip()]
    bad = [n for n in names if n not in STAIRS_FILES]
    if not names or bad:
        raise click.BadParameter(f"shipped stairs names ({', '.join(STAIRS_FILES)}), got "
                                 f"{stairs_list!r}", param_hint="'--stairs'")
    ctrls = controllers or ("traction", "velocity")
    if any(c not in ("traction", "velocity") for c in ctrls):
        raise click.BadParameter("with --stairs: traction or velocity",
                                 param_hint="'--controller'")
    dts = [v * 1e-3 for v in _floats(dt_ms or "1,0.5,0.25,0.125", "--dt", 0.01, 5.0)]
    for dt in dts:
        k = round(0.01 / dt)
        if k < 1 or abs(k * dt - 0.01) > 1e-12:
            raise click.BadParameter(f"each must divide the 10 ms controller period, got "
                                     f"{dt * 1e3:g}", param_hint="'--dt'")
    cs = _floats(c_list or "20", "--c", 0.0, 1000.0)
    if not jitter_ms * 1e-3 < 0.01:
        raise click.BadParameter("must be below 10 ms", param_hint="'--jitter'")
    with make_executor(executor_spec, workers) as ex:
        rows = study(names, ctrls, dts, cs, seeds, jitter_ms * 1e-3, ex,
                     Progress("bench contact --stairs [climbs]"))
    summary = study_summary(rows)
    if markdown:
        click.echo(study_markdown(summary), nl=False)
    else:
        echo_json({"bench": "contact", "study": True, "summary": summary, "rows": rows})

@bench.command("window", short_help="The stuck rule's window: the suite's outcomes at W and 2W.")
@click.option("--window", type=click.FloatRange(0.1, 600.0), default=None,
              help="The stuck window W [s] (default: the shipped one).")
@click.option("--suite", type=click.Choice(("all", "training", "held-out")), default="all",
              show_default=True, help="Which scenarios of the shipped suite.")
@click.option("--seeds", type=click.IntRange(1, 100), default=None,
              help="Perturbation seeds per scenario (default: each scenario's).")
@click.option("--tuned", type=TOML_FILE, default=None,
              help="Contenders TOML (default: the shipped tuned.toml: every contender in it).")
@executor_option
@click.option("--markdown", is_flag=True, help="Print the table of docs/robot.md, not JSON.")
@domain_errors
def bench_window(window: float | None, suite: str, seeds: int | None, tuned: Path | None,
                 executor_spec: str, workers: int | None, markdown: bool) -> None:
    """Every contender of the tuned file on every scenario of the suite, over its seeds, with
    the stuck window at W and at 2W: the outcomes and the climbs whose outcome moved."""
    from stickslip_sim.plants.climb import STUCK_TIME
    from stickslip_sim.stairs.compare import make_executor
    from stickslip_sim.stairs.generalize import load_tuned
    from stickslip_sim.stairs.geometry import DATA
    from stickslip_sim.stairs.suite import load_suite
    from stickslip_sim.stairs.window import markdown as table
    from stickslip_sim.stairs.window import window_study

    check_executor(executor_spec)
    scs = load_suite(None, None if suite == "all" else suite)
    contenders = list(load_tuned(tuned if tuned is not None else DATA / "tuned.toml").values())
    w = window if window is not None else STUCK_TIME
    with make_executor(executor_spec, workers) as ex:
        study = window_study(scs, contenders, w, ex, seeds, Progress("bench window [climbs]"))
    if markdown:
        click.echo(table(study), nl=False)
    else:
        echo_json({"bench": "window", **study})


COMMANDS = [bench]
