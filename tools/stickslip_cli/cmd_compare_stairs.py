"""``stickslip compare stairs`` (Table 3, ``--sweep``), ``stickslip design baseline`` and
``stickslip plot-stairs`` (Figs. 13 and 15): velocity against traction control on the robot.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any, Literal

import click

from stickslip_cli.cmd_sim import compare
from stickslip_cli.cmd_stairs import _robot_options, build_scenario, design
from stickslip_cli.common import (
    Progress,
    domain_errors,
    echo_json,
    force_option,
    out_path_option,
)
from stickslip_cli.execopts import check_executor, executor_option
from stickslip_cli.inputs import TOML_FILE, InputFile


def _shipped(config: Path | None) -> tuple[Any, Any]:
    """(traction params, front-wheel PID) of the robot config (default: the shipped one)."""
    from stickslip_fw.config import default_config, load_config

    cfg = load_config(config) if config is not None else default_config()
    return cfg.traction, cfg.velocity


def _tuned(baseline: Path | None) -> Any:
    from stickslip_sim.stairs.compare import load_baseline

    return load_baseline(baseline)


# --------------------------------------------------------------------------- Table 3

_RUN_NAMES = (("velocity_default", "vel. default"), ("velocity_tuned", "vel. tuned"),
              ("traction", "traction"), ("traction_literal", "literal"))
_ROWS = (("slip distance [m]", "slip_distance", "{:.3f}"),
         ("  above v_s [m]", "slip_sliding", "{:.3f}"),
         ("contact work [J]", "contact_work", "{:.2f}"),
         ("motor energy |P| [J]", "motor_energy", "{:.2f}"))


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:+.1f}%"


def table3(res: dict[str, Any]) -> str:
    """Table 3 as text: per run and wheel, totals, arrival, and the reductions."""
    runs = res["runs"]
    names = [(k, h) for k, h in _RUN_NAMES if k in runs]
    lines = [f"Table 3 on the stairs (one side: w1 front, w2 middle, w3 rear; finish "
             f"x = {res['finish_x']:.3f} m)"]
    lines.append(f"{'':24}" + "".join(f"{h:>14}" for _, h in names))
    for label, key, fmt in _ROWS:
        lines.append(label)
        for w in ("1", "2", "3"):
            lines.append(f"{'  wheel ' + w:24}" + "".join(
                f"{fmt.format(runs[k]['wheels'][w][key]):>14}" for k, _ in names))
        lines.append(f"{'  total':24}" + "".join(
            f"{fmt.format(runs[k]['totals'][key]):>14}" for k, _ in names))
    lines.append("")
    lines.append(f"{'arrival [s]':24}" + "".join(f"{runs[k]['time']:>14.2f}" for k, _ in names))
    lines.append(f"{'outcome':24}" + "".join(f"{runs[k]['outcome']:>14}" for k, _ in names))
    lines.append("")
    lines.append("reductions of traction control (positive: less), totals:")
    lines.append(f"{'':24}" + "".join(f"{h:>10}" for h in ("slip", ">v_s", "work", "motor",
                                                           "arrival")) + "  both top")
    labels = {"vs_default": "vs default gains", "vs_tuned": "vs tuned gains",
              "vs_better": f"vs better ({res['better_baseline'].split('_')[1]})",
              "literal_vs_better": "literal vs better"}
    for k, lab in labels.items():
        r = res["reductions"].get(k)
        if r is None:
            continue
        t = r["totals"]
        lines.append(f"{lab:24}" + "".join(f"{_pct(t[m]):>10}" for _, m, _f in _ROWS)
                     + f"{_pct(r['time_change']):>10}"
                     + f"  {'yes' if r['both_top'] else 'NO'}")
    lines.append("(arrival: change of the arrival time, + = traction control later)")
    p = res["params"]
    lines.append(f"gains: default kp {p['velocity_default']['kp']:g} ki "
                 f"{p['velocity_default']['ki']:g}; tuned kp {p['velocity_tuned']['kp']:g} ki "
                 f"{p['velocity_tuned']['ki']:g}; front wheel kp {p['front_pid']['kp']:g} ki "
                 f"{p['front_pid']['ki']:g}; traction variant {p['traction']['variant']}")
    return "\n".join(lines)


@compare.command("stairs", short_help="Table 3 on the stairs; --sweep: over a parameter grid.")
@_robot_options
@click.option("--config", "config_path", type=TOML_FILE,
              default=None, help="Robot config TOML: [traction] for wheels 2, 3 and [velocity] "
                                 "for the front wheel (default: the shipped config).")
@click.option("--baseline", "baseline_path", type=TOML_FILE,
              default=None, help="Tuned velocity gains ([velocity]; default: the shipped "
                                 "sim_wheel/stickslip_sim/stairs/data/baseline.toml).")
@click.option("--no-literal", is_flag=True, help="Leave out the literal Table 2 reference run.")
@click.option("--sweep", "do_sweep", is_flag=True,
              help="Sensitivity sweep over mu_s, mu_k, rise, speed, J and payload instead.")
@click.option("--grid", type=click.Choice(["small", "full"]), default="small", show_default=True,
              help="Sweep grid (with --sweep).")
@click.option("--suite", type=click.Choice(["training", "held-out", "all"]), default=None,
              help="Run a split of the scenario suite instead: the tuned traction contender "
                   "against the tuned per-wheel PID (--tuned) over every scenario's seeds.")
@click.option("--suite-file", type=TOML_FILE,
              default=None, help="Suite file for --suite (default: the shipped data/suite.toml).")
@click.option("--scenario", "scenario_path", type=TOML_FILE, default=None,
              help="Run one scenario file ([scenario]: stairs, friction, payload, ...; see "
                   "docs/stairs-results.md) like --suite.")
@click.option("--tuned", "tuned_path", type=TOML_FILE, default=None,
              help="Tuned contenders for --suite/--scenario (default: the shipped "
                   "data/tuned.toml, from design suite-tune).")
@click.option("--traction", "traction_name", default=None,
              help="Which traction contender of --tuned (default: its first).")
@click.option("--seeds", type=click.IntRange(1, 1000), default=None,
              help="Perturbation seeds per scenario (default: each scenario's).")
@click.option("--pid-upper", type=click.IntRange(0, 10**5), default=0, show_default=True,
              help="Also PID's upper bound: per scenario the per-wheel PID re-tuned on it "
                   "with this many climbs (reported, not the pass mark).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder (created): with --sweep sweep.csv, sweep.json, heatmap PNGs; "
                   "with --suite/--scenario report.json, report.md, heatmap.png.")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Write Fig. 13 and Fig. 15 (better baseline vs traction) and "
                                 "the traces into this folder (created; not with --sweep).")
@executor_option
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@domain_errors
def compare_stairs(config_path: Path | None, baseline_path: Path | None, no_literal: bool,
                   do_sweep: bool, grid: str, suite: str | None, suite_file: Path | None,
                   scenario_path: Path | None, tuned_path: Path | None,
                   traction_name: str | None, seeds: int | None, pid_upper: int,
                   out_dir: Path | None, plot_dir: Path | None,
                   executor_spec: str, workers: int | None, as_json: bool, **kw: Any) -> None:
    """Table 3 on the stairs: velocity control with the paper's gains and with the tuned
    gains, traction control with the shipped parameters, and the literal Table 2 algorithm;
    all to the same finish line. Reductions in percent (positive: traction control less).

    With --sweep: the same comparison (tuned velocity baseline vs shipped traction) over a
    grid of mu_s, mu_k, stair rise, speed, J and payload.

    With --suite / --scenario: the contenders tuned on the suite's training set (design
    suite-tune) on held-out scenarios over their perturbation seeds: medians, the fraction
    won, Wilcoxon tests (docs/stairs-results.md).
    """
    from stickslip_sim.stairs.compare import compare_stairs as run
    from stickslip_sim.stairs.compare import make_executor

    check_executor(executor_spec)
    suite_opts = {"--suite-file": suite_file, "--tuned": tuned_path, "--traction": traction_name,
                  "--seeds": seeds, "--pid-upper": pid_upper or None}
    if suite is not None or scenario_path is not None:
        if suite is not None and scenario_path is not None:
            raise click.UsageError("--suite and --scenario exclude each other")
        clash = [n for n, v in (("--sweep", do_sweep), ("--plot", plot_dir),
                                ("--config", config_path), ("--baseline", baseline_path),
                                ("--no-literal", no_literal))
                 if v] + [_flag(k) for k, v in kw.items() if v is not None]
        if scenario_path is not None and suite_file is not None:
            clash.append("--suite-file")
        if clash:
            raise click.UsageError(f"{clash[0]} is not for --suite/--scenario (a scenario "
                                   "file says the stairs, robot and friction)")
        from stickslip_cli.cmd_suite import run_suite_cli

        run_suite_cli(suite, suite_file, scenario_path, tuned_path, traction_name, seeds,
                      pid_upper, out_dir, executor_spec, workers, as_json)
        return
    given = [n for n, v in suite_opts.items() if v is not None]
    if given:
        raise click.UsageError(f"{given[0]} is for --suite/--scenario")
    if not do_sweep and out_dir is not None:
        raise click.UsageError("--out is for --sweep (Table 3 figures: --json, --plot)")
    if do_sweep and plot_dir is not None:
        raise click.UsageError("--plot is not for --sweep (heatmaps go into --out)")
    if do_sweep and (kw.get("mu_s") is not None or kw.get("mu_k") is not None):
        raise click.UsageError("--mu-s/--mu-k are factors of the sweep (see --grid); "
                               "not with --sweep")
    scn = build_scenario(**kw)
    traction, front = _shipped(config_path)
    tuned = _tuned(baseline_path)
    if do_sweep:
        _sweep(scn, traction, front, tuned, grid, out_dir, executor_spec, workers, as_json, kw)
        return
    t0 = time.perf_counter()
    with make_executor(executor_spec, workers) as ex:
        res = run(scn, traction, front, tuned, ex, literal=not no_literal,
                  progress=Progress("compare stairs [climbs]"))
    res["wall_s"] = round(time.perf_counter() - t0, 2)
    if plot_dir is not None:
        _plots(res, scn, traction, front, tuned, plot_dir)
    if as_json:
        echo_json(res)
    else:
        click.echo(table3(res))
        click.echo(f"{len(res['runs'])} climbs in {res['wall_s']:.1f} s wall"
                   + (f"; figures in {plot_dir}" if plot_dir else ""))


def _flag(name: str) -> str:
    """The command line flag of the current command's parameter ``name``."""
    for p in click.get_current_context().command.params:
        if p.name == name and p.opts:
            return max(p.opts, key=len)
    return name


def _plots(res: dict[str, Any], scn: Any, traction: Any, front: Any, tuned: Any,
           plot_dir: Path) -> None:
    """Traces of the better baseline and of traction control, Fig. 13 and Fig. 15."""
    from stickslip_fw.runtime.trace import write_trace
    from stickslip_sim.figures import stairs as sf
    from stickslip_sim.stairs.compare import default_pid
    from stickslip_sim.stairs.scenario import run_stairs

    plot_dir.mkdir(parents=True, exist_ok=True)
    pid = default_pid(scn) if res["better_baseline"] == "velocity_default" else tuned
    traces = {}
    gains = res["better_baseline"].removeprefix("velocity_")
    runs: tuple[tuple[str, Literal["traction", "velocity"], Any], ...] = (
        (f"velocity ({gains} gains)", "velocity", pid), ("traction (shipped)", "traction", front))
    bar = Progress("compare stairs: traces and figures [steps]")
    bar(0, len(runs) + 2)
    for i, (label, ctrl, pp) in enumerate(runs, 1):
        r = run_stairs(ctrl, scn, traction, pp, pp)
        write_trace(plot_dir / f"trace_{ctrl}.csv", r.columns, r.rows)
        traces[label] = sf.trace_from_rows(r.columns, r.rows)
        bar(i, len(runs) + 2)
    sf.plot_fig13(traces, plot_dir / "fig13.png")
    bar(len(runs) + 1, len(runs) + 2)
    sf.plot_fig15(traces, plot_dir / "fig15.png")
    bar(len(runs) + 2, len(runs) + 2)


# --------------------------------------------------------------------------- sweep


def _sweep(scn: Any, traction: Any, front: Any, tuned: Any, grid: str, out_dir: Path | None,
           executor_spec: str, workers: int | None, as_json: bool, kw: dict[str, Any]) -> None:
    from stickslip_sim.stairs.compare import make_executor
    from stickslip_sim.stairs.sweep import (
        grid_points,
        point_specs,
        reference_for,
        run_sweep,
        summarize,
        write_csv,
        write_json,
    )

    ref = reference_for(scn, tuned.v_ref)
    points = grid_points(grid, ref)
    for p in points:  # validate every point before any work (one-line error)
        point_specs(p, scn, traction, front, tuned)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with make_executor(executor_spec, workers) as ex:
        rows = run_sweep(points, scn, traction, front, tuned, ex,
                         progress=Progress(f"sweep {grid} [climbs]"))
    wall = time.perf_counter() - t0
    meta = {"grid": grid, "executor": executor_spec, "workers": workers, "wall_s": round(wall, 2),
            "climbs": 2 * len(points), "tuned": {"kp": tuned.kp, "ki": tuned.ki},
            "front_pid": {"kp": front.kp, "ki": front.ki},
            "traction_variant": getattr(traction.variant, "value", traction.variant),
            "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in kw.items()}}
    meta["reference"] = dataclasses.asdict(ref)
    summary = summarize(rows, ref)
    if out_dir is not None:
        from stickslip_sim.figures import stairs as sf

        write_csv(out_dir / "sweep.csv", rows)
        write_json(out_dir / "sweep.json", rows, meta, ref)
        sf.plot_sweep_heatmaps(rows, out_dir, ref)
    if as_json:
        echo_json({"meta": meta, "summary": summary, "rows": _clean(rows)})
        return
    click.echo(sweep_table(rows))
    click.echo(f"traction control wins at {summary['wins']} of {summary['points']} points "
               f"(both at the top: {summary['both_top']}); {2 * len(points)} climbs in "
               f"{wall:.1f} s wall" + (f"; outputs in {out_dir}" if out_dir else ""))


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def sweep_table(rows: list[dict[str, Any]]) -> str:
    """The sweep's rows as text: factors, outcomes, total slip and work, reductions, wins."""
    from stickslip_sim.stairs.sweep import AXES

    head = "".join(f"{a:>8}" for a in AXES) + f"{'vel':>7}{'trac':>7}{'slip v':>8}{'slip t':>8}" \
        f"{'work v':>8}{'work t':>8}{'d slip':>8}{'d work':>8}  wins"
    lines = [head]
    for r in rows:
        lines.append("".join(f"{r[a]:>8g}" for a in AXES)
                     + f"{r['velocity_outcome']:>7}{r['traction_outcome']:>7}"
                     + f"{r['velocity_slip_distance']:>8.3f}{r['traction_slip_distance']:>8.3f}"
                     + f"{r['velocity_contact_work']:>8.2f}{r['traction_contact_work']:>8.2f}"
                     + f"{_pct(r['reduction_slip_distance']):>8}"
                     + f"{_pct(r['reduction_contact_work']):>8}  {'yes' if r['wins'] else 'no'}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- design baseline


@design.command("baseline", short_help="Tune the velocity baseline's gains for this robot.")
@_robot_options
@out_path_option("Write the best gains as a [velocity] table (with the figures as comments) "
                 "to this file, e.g. sim_wheel/stickslip_sim/stairs/data/baseline.toml.",
                 name="--write", dest="write_path")
@force_option
@click.option("--refine", type=click.IntRange(0, 4), default=2, show_default=True,
              help="Refinement rounds around the best coarse-grid point.")
@click.option("--kp", "kp_list", default="0.1,0.3,1,3", show_default=True,
              help="Coarse grid of kp [Nm s/rad], comma separated.")
@click.option("--ki", "ki_list", default="1,3,10,30", show_default=True,
              help="Coarse grid of ki [Nm/rad], comma separated.")
@executor_option
@click.option("--json", "as_json", is_flag=True, help="Print the search as JSON.")
@domain_errors
def design_baseline(write_path: Path | None, refine: int, kp_list: str, ki_list: str,
                    executor_spec: str, workers: int | None, as_json: bool, **kw: Any) -> None:
    """Tune the velocity baseline for this robot: (kp, ki) with the least total slip plus
    0.02 m/J x contact work, over runs that reach the top (coarse grid, then refinement)."""
    from stickslip_sim.stairs.compare import make_executor, search_baseline, write_baseline

    check_executor(executor_spec)
    kps, kis = _floats(kp_list, "--kp"), _floats(ki_list, "--ki")
    scn = build_scenario(**kw)
    t0 = time.perf_counter()
    with make_executor(executor_spec, workers) as ex:
        s = search_baseline(scn, ex, kp=kps, ki=kis, refine=refine,
                            progress=Progress("design baseline [climbs]"))
    wall = time.perf_counter() - t0
    if write_path is not None:
        write_baseline(write_path, s)
    out = {**s.as_dict(), "wall_s": round(wall, 2),
           "written": str(write_path) if write_path else None}
    if as_json:
        echo_json(out)
        return
    t = s.best_run["totals"]
    click.echo(f"tuned velocity baseline: kp {s.best.kp:g} Nm s/rad, ki {s.best.ki:g} Nm/rad: "
               f"total slip {t['slip_distance']:.4f} m, contact work {t['contact_work']:.3f} J, "
               f"arrival {s.best_run['time']:.2f} s ({len(s.tried)} climbs, {wall:.1f} s wall)"
               + (f"; written to {write_path}" if write_path else ""))


def _floats(text: str, name: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise click.BadParameter(f"must be numbers separated by commas, got {text!r}",
                                 param_hint=f"'{name}'") from None
    if not vals or any(not math.isfinite(v) or v < 0 for v in vals):
        raise click.BadParameter(f"must be finite numbers >= 0, got {text!r}",
                                 param_hint=f"'{name}'")
    return vals


# --------------------------------------------------------------------------- plot-stairs


@click.command("plot-stairs", short_help="Figs. 13 and 15 from stairs traces or bus logs.")
@click.argument("files", nargs=-1, required=True,
                type=InputFile(None))
@click.option("--label", "labels", multiple=True,
              help="Legend label of each FILE, in order (default: the file name).")
@force_option
@out_path_option("Fig. 13 (slip speed, slip distance, dissipated power and work per wheel); "
                 "format by suffix (png, svg, pdf). Needs lockstep trace CSVs.", name="--fig13")
@out_path_option("Fig. 15 (applied torque per wheel); trace CSVs or bus logs.", name="--fig15")
@domain_errors
def plot_stairs(files: tuple[Path, ...], labels: tuple[str, ...], fig13: Path | None,
                fig15: Path | None) -> None:
    """Figs. 13 and 15 from lockstep traces (stickslip sim stairs --out) or, Fig. 15 only,
    from bus logs (CTRL_TELEMETRY decoded through the DBC); one line per FILE and wheel."""
    from stickslip_sim.figures import stairs as sf

    if fig13 is None and fig15 is None:
        raise click.UsageError("nothing to draw: give --fig13 and/or --fig15")
    if labels and len(labels) != len(files):
        raise click.UsageError(f"--label given {len(labels)} times for {len(files)} files")
    names = list(labels) if labels else [f.stem for f in files]
    if len(set(names)) != len(names):
        raise click.UsageError("two inputs have the same label; give --label for each")
    try:
        written = sf.draw_figures(files, names, fig13, fig15)
    except sf.FigureError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo("wrote " + ", ".join(written))


@click.command("plot-suite", short_help="The suite report's heat map from its report.json.")
@click.argument("report", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@force_option
@out_path_option("Write the heat map (png, svg, pdf).", name="--plot", callback_format=True,
                 required=True)
@domain_errors
def plot_suite(report: Path, plot: Path) -> None:
    """The heat map of a suite report (`compare stairs --suite ... --out DIR`'s report.json,
    or its --json) without running the suite again: per scenario and wheel, the slip and
    contact work reductions by traction control, as the run's heatmap.png."""
    import json

    from stickslip_sim.figures.suite import plot_suite_heatmap

    try:
        rep = json.loads(report.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise click.ClickException(f"{report}: not a JSON report ({exc})") from None
    if not isinstance(rep, dict) or not isinstance(rep.get("per_scenario"), list):
        raise click.ClickException(f"{report}: not a suite report (no per_scenario list)")
    plot_suite_heatmap(rep, plot)
    click.echo(f"heat map {plot} ({len(rep['per_scenario'])} scenarios)")


COMMANDS = [plot_stairs, plot_suite]
