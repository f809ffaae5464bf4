"""``stickslip log | decode | monitor | plot``: record, decode, watch and draw the bus.

A thin shell: options and printing here, the work in the libraries
:mod:`stickslip_fw.buslog.record`, :mod:`stickslip_fw.buslog.decode`,
:mod:`stickslip_fw.buslog.monitor` and :mod:`stickslip_sim.figures.log`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click
from stickslip_fw.profiles.registry import PROFILES

from stickslip_cli.busopts import bus_options, open_cli_bus
from stickslip_cli.common import (
    adapter_from,
    domain_errors,
    force_option,
    out_path_option,
    require_extra,
)
from stickslip_cli.inputs import MAX_RUN_S, TOML_FILE, InputFile, run_seconds, wait_seconds

__all__ = ["COMMANDS", "decode", "log", "monitor", "plot"]


# --------------------------------------------------------------------------------------------
# shared pieces (also used by cmd_tune)


def _err_one_line(exc: BaseException) -> click.ClickException:
    s = str(exc).strip()
    return click.ClickException(s.splitlines()[0] if s else type(exc).__name__)


def _profile_option(default_text: str) -> Callable[[Any], Any]:
    return click.option(
        "--profile", type=click.Choice(PROFILES), default=None,
        help=f"Drive profile of the frames: its DBC and adapter (default: {default_text}).")


def _drives_config_option(fn: Any) -> Any:
    return click.option(
        "--config", "robot_config", default=None,
        type=TOML_FILE,
        help="Robot config TOML whose [drives] gives the cia402 torque scale "
             "(default: the built-in config).")(fn)


def _drives_cfg(path: Path | None) -> Any:
    from stickslip_fw.config import default_config, load_config

    return (load_config(path) if path is not None else default_config()).drives


def _chosen_profile(ctx: click.Context, file: Path, profile: str | None,
                    robot_config: Path | None) -> Any:
    """The LogProfile for FILE (``--profile`` or told from it); a mismatch is one line."""
    from stickslip_fw.buslog.profile import choose_log_profile

    try:
        return choose_log_profile(file, profile, _drives_cfg(robot_config), adapter_from(ctx))
    except ValueError as exc:
        raise _err_one_line(exc) from None


# --------------------------------------------------------------------------------------------
# log


@click.command("log", short_help="Record the bus to a log file (candump, ASC, BLF, CSV).")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@bus_options
@click.option("--duration", type=run_seconds(), default=None,
              help="Stop after this many seconds (default: until Ctrl-C / SIGTERM).")
@click.option("--max-frames", type=click.IntRange(1, 10**12), default=None,
              help="Stop after this many frames.")
@click.option("-a", "--append", is_flag=True,
              help="Append to FILE if it exists (as python-can's logger -a; .log, .csv, .blf, "
                   ".db), written in place.")
@click.option("-s", "--file-size", "file_size", type=click.IntRange(1, 2**62), default=None,
              metavar="BYTES",
              help="Rotate FILE at this size (python-can's SizedRotatingLogger, as its logger "
                   "-s; .log, .csv, .blf, .asc): a full file is renamed "
                   "STEM_<time>_#NNN.SUFFIX and a new FILE begun; written in place.")
@force_option(expose=True, help_text="Overwrite FILE if it exists (never a symlink).")
@domain_errors
def log(file: Path, interface: str | None, channel: str | None, bitrate: int | None,
        bus_config: Path | None, duration: float | None, max_frames: int | None,
        append: bool, file_size: int | None, force: bool) -> None:
    """Record the bus to FILE with python-can's writers, chosen by suffix.

    .log (candump), .asc (Vector), .blf (Vector binary), .csv, .trc, .db (sqlite); text
    formats may be gzipped (.log.gz). Stops on Ctrl-C or SIGTERM with the file flushed and
    closed, then prints the number of frames written. Without -a/-s the log is written
    beside FILE and moved into place when done (atomic).

    \b
    Examples:
      stickslip log run.blf --interface socketcan --channel vcan0 --duration 60
      stickslip log run.log -a -i socketcan -c can0          # add to run.log
      stickslip log run.blf -s 50000000 -i socketcan -c can0 # 50 MB files
    """
    from stickslip_fw.buslog import logio, record
    from stickslip_fw.runtime.files import OutputFileError, check_target

    logio.check_log_suffix(file, mode="write")  # before anything is opened or created
    if append and force:
        raise click.UsageError("--append adds to FILE, --force replaces it: give one")
    try:
        record.check_log_mode(file, append=append, max_bytes=file_size or 0)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="FILE") from None
    if not file.parent.exists():
        raise click.BadParameter(f"folder {file.parent} does not exist", param_hint="FILE")
    try:
        if append:
            if file.is_symlink() or (file.exists() and not file.is_file()):
                raise OutputFileError(17, f"{file}: not a regular file; refused")
        else:
            check_target(file, force)
    except OutputFileError as exc:
        raise click.ClickException(str(exc)) from None
    bus = open_cli_bus(interface, channel, bitrate, config_path=bus_config)
    tty = sys.stderr.isatty()
    last = [0.0]

    def progress(n: int) -> None:
        now = time.monotonic()
        if now - last[0] >= 0.5:
            last[0] = now
            click.echo(f"\r{n} frames", err=True, nl=False)

    if tty:
        click.echo(f"recording {bus.channel_info} to {file} (Ctrl-C to stop)", err=True)
    try:
        n, rstats = record.record_until_stopped(
            bus, file, duration=duration, max_frames=max_frames,
            on_frame=progress if tty else None, force=force, append=append,
            max_bytes=file_size or 0)
    finally:
        bus.shutdown()
    if tty:
        click.echo("\r", err=True, nl=False)
    rotated = rstats.get("rotations", 0)
    click.echo(f"{n} frames recorded to {file}"
               + (" (appended)" if append else "")
               + (f"; {rotated} full file(s) rotated beside it" if rotated else ""))
    drops = rstats.get("kernel_drops")
    click.echo(f"kernel receive drops: {'unknown' if drops is None else drops}; receive "
               f"errors: {rstats.get('recv_errors', 0)}", err=True)
    if drops:
        raise click.ClickException(f"{drops} frames were dropped by the kernel (receive buffer "
                                   "full): the log is incomplete")


# --------------------------------------------------------------------------------------------
# decode


@click.command("decode", short_help="Decode a CAN log through the DBC (CSV or JSON).")
@click.argument("file", type=InputFile(None, allow_dash=True))
@out_path_option("Output file (.csv or .json); default: standard output.")
@click.option("--format", "fmt", type=click.Choice(["csv", "json"]), default=None,
              help="Output format (default: from --out's suffix, else csv).")
@click.option("--trace", is_flag=True,
              help="Write the trace columns (t, wheel, omega, alpha_hat, state, torque, ...) "
                   "from CTRL_TELEMETRY instead of one row per frame.")
@click.option("--raw", is_flag=True,
              help="Signals with a DBC value table as numbers (default: their labels, e.g. "
                   "mode TORQUE).")
@click.option("--input-format", "in_fmt", default=None, metavar="SUFFIX",
              help="Log format of standard input (FILE -), e.g. .blf, .log, .asc, .log.gz "
                   "(default: recognised from its first bytes).")
@force_option(expose=True, help_text="Overwrite --out if it exists (never a symlink).")
@_profile_option("told from the log; a cia402 log also gets target_torque_nm / "
                 "torque_actual_nm [Nm at the wheel]")
@_drives_config_option
@click.pass_context
@domain_errors
def decode(ctx: click.Context, file: Path, out: Path | None, fmt: str | None, trace: bool,
           raw: bool, in_fmt: str | None, force: bool, profile: str | None = None,
           robot_config: Path | None = None) -> None:
    """Decode a CAN log (any format python-can reads) through the DBC; FILE - is stdin.

    One row per frame (t relative to the first frame, id, message name, then every DBC signal
    as a column; value-table signals as their labels), or with --trace the design's trace
    columns, t relative to the first SYNC. Unknown ids and malformed frames are counted and
    reported on stderr, not fatal. The output file is written atomically. A closed output
    pipe (`| head`) ends it quietly.

    \b
    Examples:
      stickslip decode run.blf --out run.csv
      stickslip decode run.log --trace --out trace.csv
      stickslip decode run.asc --format json | jq '.stats'
      candump -L can0 | stickslip decode -
    """
    import tempfile

    from stickslip_fw.buslog import logio

    if str(file) == "-":
        data = sys.stdin.buffer.read()
        sfx = in_fmt if in_fmt is not None else logio.sniff_log_suffix(data[:1 << 16])
        if sfx is None:
            raise click.ClickException(
                "standard input: not a bus log python-can reads (recognised: BLF, candump "
                ".log, Vector .asc, python-can .csv, PEAK .trc, sqlite .db, gzipped text); "
                "pass --input-format if it is one")
        sfx = sfx if sfx.startswith(".") else f".{sfx}"
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d) / f"stdin{sfx}"
            logio.check_log_suffix(tmp, mode="read")
            tmp.write_bytes(data)
            _decode(ctx, tmp, "<stdin>", out, fmt, trace, raw, force, profile, robot_config)
        return
    if in_fmt is not None:
        raise click.BadParameter("only for standard input (FILE -)", param_hint="--input-format")
    _decode(ctx, file, None, out, fmt, trace, raw, force, profile, robot_config)


def _decode(ctx: click.Context, file: Path, name: str | None, out: Path | None,
            fmt: str | None, trace: bool, raw: bool, force: bool,
            profile: str | None = None, robot_config: Path | None = None) -> None:
    from stickslip_fw.buslog import decode, logio

    if fmt is None:
        if out is None:
            fmt = "csv"
        else:
            sfx = out.suffix.lower()
            if sfx not in (".csv", ".json"):
                raise click.BadParameter(
                    f"cannot tell the format of {out.name}; name it .csv or .json, or pass "
                    "--format", param_hint="--out")
            fmt = sfx[1:]
    logio.check_log_suffix(file, mode="read")
    if out is not None and out.resolve() == file.resolve():
        raise click.BadParameter("would overwrite the input log", param_hint="--out")
    if out is not None:
        from stickslip_fw.runtime.files import OutputFileError, check_target

        try:
            check_target(out, force)
        except OutputFileError as exc:
            raise click.ClickException(str(exc)) from None
    lp = _chosen_profile(ctx, file, profile, robot_config)
    target: Any = out if out is not None else sys.stdout
    stats = decode.decode_log(file, target, fmt=fmt, trace=trace, adapter=lp.adapter,
                                labels=not raw, source_name=name,
                                nm_per_mille=None if lp.scale is None
                                else lp.scale.wheel_per_mille)
    if out is None:
        sys.stdout.flush()  # a closed pipe shows here, before the summary
    dest = f" -> {out}" if out is not None else ""
    click.echo(f"{name or file.name}: {stats.summary()}{dest}", err=True)
    if stats.truncated:
        raise click.ClickException(f"{stats.truncated}: the output holds only those frames")


# --------------------------------------------------------------------------------------------
# monitor


@click.command("monitor", short_help="Live per-wheel table of the running controller.")
@bus_options
@click.option("--duration", type=run_seconds(), default=None,
              help="Stop after this many seconds (default: until Ctrl-C; with --once: 1 s).")
@click.option("--once", is_flag=True,
              help="Listen for --duration seconds, print the table once (no ANSI), exit.")
@click.option("--refresh", type=click.FloatRange(0.02, 60.0), default=0.1, show_default=True,
              help="Refresh period [s].")
@click.option("--stale-after", type=wait_seconds(), default=0.1,
              show_default=True, help="Mark a wheel OLD when its telemetry is older [s].")
@_profile_option("the --config's [drives] profile; without --config, the root's --dbc or "
                 "native")
@click.pass_context
@domain_errors
def monitor(ctx: click.Context, interface: str | None, channel: str | None,
            bitrate: int | None, bus_config: Path | None, duration: float | None, once: bool,
            refresh: float, stale_after: float, profile: str | None = None) -> None:
    """Live per-wheel table from CTRL_TELEMETRY and CTRL_STATUS, refreshed in place.

    Columns: wheel, controller kind, omega [rad/s], alpha_hat [rad/s^2], ramp state, torque
    [Nm], slip / stale / safe / limit flags, drive heartbeat state, telemetry rate and the age
    of the wheel's last frame (staleness). The last line: loop lateness, compute time,
    overruns, dropped frames.

    \b
    Examples:
      stickslip monitor -i socketcan -c vcan0
      stickslip monitor -i socketcan -c can0 --once --duration 2
    """
    from stickslip_fw.buslog import monitor
    from stickslip_fw.buslog.profile import ProfileCheck, log_profile, profile_of_adapter

    adapter = adapter_from(ctx)
    asked = profile_of_adapter(adapter)
    if profile is not None or bus_config is not None:
        drives_cfg = _drives_cfg(bus_config)
        asked = profile or drives_cfg.profile
        adapter = log_profile(asked, drives_cfg, adapter).adapter
    check = ProfileCheck(asked)  # frames of another profile end the monitor, one line
    model = monitor.MonitorModel(adapter, stale_after=stale_after)
    if once and duration is None:
        duration = 1.0
    tty = sys.stdout.isatty() and not once
    last = [-1e9]
    first = [True]

    def draw(text: str) -> None:
        if tty:
            lines = text.split("\n")
            head = "\x1b[2J" if first[0] else ""
            first[0] = False
            click.echo(head + "\x1b[H" + "\x1b[K\n".join(lines) + "\x1b[K\x1b[J")
        else:
            now = time.monotonic()
            if once or now - last[0] >= 1.0:
                last[0] = now
                click.echo(text + ("" if once else "\n"))

    final: Callable[[str], None] = draw
    bus = open_cli_bus(interface, channel, bitrate, config_path=bus_config)
    from stickslip_fw.runtime.stop import stop_on_signals

    try:
        with stop_on_signals() as stop:
            monitor.run_monitor(bus, model, final, refresh=refresh, duration=duration,
                                 stop_event=stop, once=once, on_frame=check.feed)
    finally:
        bus.shutdown()
    if check.problem is not None:
        raise click.ClickException(check.problem)


# --------------------------------------------------------------------------------------------
# plot


def _parse_wheels(
    ctx: click.Context, param: click.Parameter, value: str | None
) -> list[int] | None:
    if value is None:
        return None
    try:
        out = [int(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"{value!r}: a comma-separated list of wheel numbers, "
                                 "e.g. 2,3") from None
    if not out:
        raise click.BadParameter("empty wheel list")
    return out


@click.command("plot", short_help="Draw torque, omega, alpha_hat, state from a log or trace.")
@click.argument("file", type=InputFile(None))
@out_path_option("Image to write, format by suffix: .png, .svg or .pdf (default: FILE with the "
                 "suffix .png).")
@click.option("--wheels", callback=_parse_wheels, default=None,
              help="Comma-separated wheels to draw, e.g. 2,3 (default: all present).")
@click.option("--t0", type=click.FloatRange(-MAX_RUN_S, MAX_RUN_S), default=None,
              help="Start of the time window [s].")
@click.option("--t1", type=click.FloatRange(-MAX_RUN_S, MAX_RUN_S), default=None,
              help="End of the time window [s].")
@click.option("--title", default=None, help="Figure title (default: the file name).")
@out_path_option("Stairs trace: robot snapshots (Fig. 12) to this .png/.svg/.pdf.",
                 name="--snapshots")
@out_path_option("Stairs trace: animation of the run to this .gif (or .mp4 with ffmpeg).",
                 name="--animate")
@click.option("--geometry", "geometry_file", default=None,
              type=InputFile(),
              help="Stairs trace: robot geometry TOML (default: the shipped one).")
@click.option("--stairs", "stairs_file", default=None,
              type=InputFile(),
              help="Stairs trace: stairs TOML (default: the shipped one).")
@out_path_option("Stairs runs: Fig. 13 (slip speed, slip distance, dissipated power and work "
                 "per wheel) of FILE and every --with run (trace CSVs).", name="--fig13")
@out_path_option("Stairs runs: Fig. 15 (applied torque per wheel) of FILE and every --with run "
                 "(trace CSVs or bus logs).", name="--fig15")
@click.option("--with", "others", multiple=True,
              type=InputFile(None),
              help="Another run to draw beside FILE in --fig13 / --fig15 (repeatable).")
@force_option(expose=True, help_text="Overwrite an existing output (--out, --snapshots, "
             "--animate, --fig13, --fig15, or the default FILE.png; never a symlink).")
@_profile_option("told from the log; torque is drawn in Nm at the wheel for both")
@_drives_config_option
@click.pass_context
@domain_errors
def plot(ctx: click.Context, file: Path, out: Path | None, wheels: list[int] | None,
         t0: float | None, t1: float | None, title: str | None, snapshots: Path | None,
         animate: Path | None, geometry_file: Path | None, stairs_file: Path | None,
         fig13: Path | None, fig15: Path | None, others: tuple[Path, ...],
         force: bool = False, profile: str | None = None,
         robot_config: Path | None = None) -> None:
    """Draw torque, omega, alpha_hat and ramp state over time from a bus log or a trace CSV.

    FILE is any log python-can reads (telemetry is reconstructed as by `decode --trace`) or a
    trace CSV (from `sim`, `decode --trace` or the daemon). One subplot per quantity, one line
    per wheel; ticks with the slip flag are marked on alpha_hat.

    A stairs trace (a CSV with the robot columns body_x, body_z, body_pitch, linkage) gets the
    climb's panels per planar wheel 1-3 instead (--out, written unless only --snapshots /
    --animate are asked for), and --snapshots / --animate draw the robot on the stairs.

    \b
    Examples:
      stickslip plot run.blf --out run.png
      stickslip plot trace.csv --wheels 2,3 --t0 2 --t1 6
      stickslip plot stairs.csv --out climb.pdf --snapshots fig12.png --animate climb.gif
    """
    from stickslip_sim.figures import log as plotlog

    require_extra("matplotlib")
    for f in (file, *others):
        _check_finite_trace(f)
    if fig13 is not None or fig15 is not None:
        from stickslip_sim.figures import stairs as sf

        files = (file, *others)
        names = [f.stem for f in files]
        if len(set(names)) != len(names):
            names = [f"{i + 1}:{n}" for i, n in enumerate(names)]
        try:
            written = sf.draw_figures(files, names, fig13, fig15)
        except sf.FigureError as exc:
            raise click.ClickException(str(exc)) from None
        click.echo("wrote " + ", ".join(written))
        if out is None and snapshots is None and animate is None:
            return
    elif others:
        raise click.BadParameter("only with --fig13 or --fig15", param_hint="--with")
    if _is_robot_trace(file):
        _plot_robot(file, out, wheels, t0, t1, title, snapshots, animate, geometry_file,
                    stairs_file, force)
        return
    for name, v in (("--snapshots", snapshots), ("--animate", animate),
                    ("--geometry", geometry_file), ("--stairs", stairs_file)):
        if v is not None:
            raise click.BadParameter("needs a stairs trace CSV (with the columns body_x, "
                                     "body_z, body_pitch, linkage)", param_hint=name)
    adapter = (adapter_from(ctx) if file.suffix.lower() == ".csv"  # a trace: no frames
               else _chosen_profile(ctx, file, profile, robot_config).adapter)
    if wheels is not None:
        bad = [w for w in wheels if w not in adapter.nodes]
        if bad:
            raise click.BadParameter(
                f"wheel {bad[0]}: must be one of {', '.join(map(str, adapter.nodes))}",
                param_hint="--wheels")
    if t0 is not None and t1 is not None and t1 <= t0:
        raise click.BadParameter(f"must be > --t0 ({t0})", param_hint="--t1")
    target = out if out is not None else _default_target(file, force)
    if target.suffix.lower() not in plotlog.PLOT_SUFFIXES:
        raise click.BadParameter(f"{target.name}: name it "
                                 f"{', '.join(plotlog.PLOT_SUFFIXES)} (the format comes from "
                                 "the suffix)", param_hint="--out")
    try:
        data = plotlog.load_plot_data(file, adapter)
        drawn = plotlog.plot_trace(data, target, wheels=wheels, t0=t0, t1=t1,
                                    title=title if title is not None else file.name)
    except plotlog.PlotError as exc:
        raise _err_one_line(exc) from None
    click.echo(f"wrote {target} (wheels {', '.join(map(str, drawn))})")


def _default_target(file: Path, force: bool) -> Path:
    """FILE with the suffix .png; an existing one is not overwritten without --force (one
    line naming --force), a symlink never (``files.check_target``)."""
    from stickslip_fw.runtime.files import OutputFileError, check_target

    try:
        return check_target(file.with_suffix(".png"), force)
    except OutputFileError as exc:
        raise click.ClickException(f"{exc} (the default output of plot; or name one with "
                                   "--out)") from None


def _check_finite_trace(file: Path) -> None:
    """A trace CSV whose numbers are not all finite (NaN, inf) cannot be drawn: one line
    naming the first such cell (ClickException). Other files (bus logs) pass."""
    import csv
    import math

    if file.suffix.lower() != ".csv":
        return
    try:
        with open(file, newline="", encoding="utf-8", errors="replace") as f:
            rows = csv.reader(f)
            header = next(rows, [])
            if not header or header[0] != "t":
                return  # not a trace (a python-can CSV log): the log reader judges it
            for n, row in enumerate(rows, 2):
                for name, cell in zip(header, row, strict=False):
                    try:
                        v = float(cell)
                    except ValueError:
                        continue
                    if not math.isfinite(v):
                        raise click.ClickException(
                            f"{file.name}: line {n}, column {name}: {cell!r} is not a finite "
                            "number; a trace with NaN or inf cannot be drawn")
    except (OSError, csv.Error) as exc:
        raise click.ClickException(f"{file.name}: cannot read: {exc}") from None


def _is_robot_trace(file: Path) -> bool:
    """A trace CSV whose header has the robot pose columns."""
    import csv

    from stickslip_sim.figures.robot import has_robot_columns

    if file.suffix.lower() != ".csv":
        return False
    try:
        with open(file, newline="") as f:
            header = next(csv.reader(f), [])
    except (OSError, UnicodeDecodeError, csv.Error):
        return False
    return has_robot_columns(header)


def _plot_robot(file: Path, out: Path | None, wheels: list[int] | None, t0: float | None,
                t1: float | None, title: str | None, snapshots: Path | None,
                animate: Path | None, geometry_file: Path | None,
                stairs_file: Path | None, force: bool = False) -> None:
    """``plot`` of a stairs trace: climb panels, snapshots, animation."""
    from stickslip_fw.runtime.trace import read_trace
    from stickslip_sim.figures import robot as rf
    from stickslip_sim.stairs.geometry import (
        default_robot,
        default_stairs,
        load_robot,
        load_stairs,
    )

    if t0 is not None and t1 is not None and t1 <= t0:
        raise click.BadParameter(f"must be > --t0 ({t0})", param_hint="--t1")
    target = out if out is not None else (
        _default_target(file, force) if snapshots is None and animate is None else None)
    checks = ((target, "--out", rf.STATIC_SUFFIXES), (snapshots, "--snapshots",
              rf.STATIC_SUFFIXES), (animate, "--animate", rf.ANIM_SUFFIXES))
    for p, hint, sfx in checks:
        if p is not None and p.suffix.lower() not in sfx:
            raise click.BadParameter(f"{p.name}: name it {', '.join(sfx)}", param_hint=hint)
    try:
        g = load_robot(geometry_file) if geometry_file is not None else default_robot()
        s = load_stairs(stairs_file) if stairs_file is not None else default_stairs()
        raw = read_trace(file)
        columns = list(raw)
        rows = list(zip(*raw.values(), strict=True))
        ti, wi = columns.index("t"), columns.index("wheel")

        def keep(r: tuple[str, ...]) -> bool:
            t = float(r[ti])
            return ((t0 is None or t >= t0) and (t1 is None or t <= t1)
                    and (wheels is None or int(float(r[wi])) in wheels))

        rows = [r for r in rows if keep(r)]
        if not rows:
            raise rf.FigureError("no samples in the time window / wheel selection")
        done: list[str] = []
        if target is not None:
            rf.plot_climb(columns, rows, target,
                          title=title if title is not None else file.name)
            done.append(f"wrote {target}")
        if snapshots is not None:
            ts = rf.snapshots(columns, rows, g, s, snapshots, title=title)
            done.append(f"wrote {snapshots} ({len(ts)} snapshots)")
        if animate is not None:
            n = rf.animate(columns, rows, g, s, animate)
            done.append(f"wrote {animate} ({n} frames)")
    except (ValueError, OSError) as exc:
        raise _err_one_line(exc) from None
    for line in done:
        click.echo(line)


COMMANDS: list[click.Command] = [log, decode, monitor, plot]
