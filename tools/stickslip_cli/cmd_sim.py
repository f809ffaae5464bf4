"""``stickslip sim ...`` and ``stickslip compare ...``: lockstep single-wheel runs."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, overload

import click

from stickslip_cli.common import Progress, domain_errors, echo_json, force_option, out_path_option
from stickslip_cli.inputs import TOML_FILE, plant_value, sim_seconds

CONTROLLERS = ("traction", "velocity")


_F = TypeVar("_F", bound=Callable[..., Any])


@overload
def _scenario_options(fn: _F, *, duration: float = 20.0) -> _F: ...
@overload
def _scenario_options(fn: None = None, *, duration: float = 20.0) -> Callable[[_F], _F]: ...
def _scenario_options(fn: Any = None, *, duration: float = 20.0) -> Any:
    """Options describing the single-wheel plant (Sect. 4.1 defaults).

    ``duration`` is the default of ``--duration`` for that command; a value given on the
    command line is always honoured.
    """
    if fn is None:
        return lambda f: _scenario_options(f, duration=duration)
    opts = [
        click.option("--duration", type=sim_seconds(0.01), default=duration,
                     show_default=True, help="Simulated time [s] (of each run)."),
        click.option("--body", type=click.Choice(["blocked", "vehicle"]), default="blocked",
                     show_default=True,
                     help="blocked: eq. 1 alone, slip speed = r*omega (the paper's single wheel); "
                          "vehicle: a quarter-vehicle mass with a resisting load."),
        click.option("--inertia", "-J", "J", type=float, default=None,
                     callback=plant_value("J"),
                     help="Wheel inertia J [kg m^2] (default 0.06, documented in docs/plant.md)."),
        click.option("--n0", type=float, default=None,
                     callback=plant_value("N0"),
                     help="Mean normal force N0 [N] (default 100)."),
        click.option("--n-amp", type=float, default=None,
                     callback=plant_value("N_amplitude"),
                     help="Normal force amplitude [N] (default 50; 0 = constant)."),
        click.option("--mu-s", type=float, default=None,
                     callback=plant_value("mu_s"), help="Static friction coefficient (0.7)."),
        click.option("--mu-k", type=float, default=None,
                     callback=plant_value("mu_k"),
                     help="Kinetic friction coefficient (0.5)."),
        click.option("--params", "params_file", type=TOML_FILE,
                     default=None,
                     help="TOML file with [traction] and/or [velocity] tables of controller "
                          "parameters (same keys as the daemon config)."),
        click.option("--switch", type=click.Choice(["literal", "immediate"]), default=None,
                     help="Ramp switch timing: literal eqs. 14-16 (default) or the "
                          "no-delay variant."),
    ]
    for o in reversed(opts):
        fn = o(fn)
    return fn


def _build(duration: float, body: str, J: float | None, n0: float | None, n_amp: float | None,
           mu_s: float | None, mu_k: float | None, params_file: str | None,
           switch: str | None) -> tuple[Any, Any, Any]:
    """(WheelScenario, TractionParams, PIDParams) from the CLI options, validated."""
    from dataclasses import replace

    from stickslip_fw.core.params import PIDParams, TractionParams, replace_validated
    from stickslip_sim.harness.lockstep import WheelScenario
    from stickslip_sim.plants.friction import FrictionParams
    from stickslip_sim.plants.wheel import NormalForce, WheelParams

    scn = WheelScenario(duration=duration, body=body)  # type: ignore[arg-type]
    if J is not None:
        scn = replace(scn, wheel=replace_validated(WheelParams(), J=J))
    nf = {k: v for k, v in (("N0", n0), ("amplitude", n_amp)) if v is not None}
    if nf:
        scn = replace(scn, normal=replace(NormalForce(), **nf))
    fr = {k: v for k, v in (("mu_s", mu_s), ("mu_k", mu_k)) if v is not None}
    if fr:
        scn = replace(scn, friction=replace(FrictionParams(), **fr))
    tp, pp = TractionParams(period=scn.period), PIDParams(period=scn.period, radius=scn.wheel.r)
    if params_file is not None:
        tp, pp = _load_params(Path(params_file), tp, pp)
    if switch is not None:
        tp = replace_validated(tp, switch=switch)
    return scn, tp, pp


def _load_params(path: Path, tp: Any, pp: Any) -> tuple[Any, Any]:
    """Read [traction]/[velocity] tables from a TOML file; errors name file and key.

    Validated by the daemon's config loader, so the keys and messages are the same.
    """

    from stickslip_fw.config import config_from_dict
    from stickslip_fw.tomlfile import read_toml

    try:
        data = read_toml(path)
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    unknown = set(data) - {"traction", "velocity"}
    if unknown:
        raise click.ClickException(f"{path}: unknown table(s) {sorted(unknown)}; "
                                   "expected [traction] and/or [velocity]")
    # keys the file leaves out keep the caller's values (``tp``/``pp``), not the robot's
    # config defaults: a partial table over the paper's Table 2 stays the paper's algorithm
    from dataclasses import fields as _fields

    filled = dict(data)
    for section, base in (("traction", tp), ("velocity", pp)):
        if isinstance(data.get(section), dict):
            own = {f.name: getattr(base, f.name) for f in _fields(base) if f.name != "period"}
            for k, v in own.items():
                if hasattr(v, "value"):  # enums (switch, variant) as in a TOML file
                    own[k] = v.value
            filled[section] = {**own, **data[section]}
    try:
        cfg = config_from_dict(filled, str(path))
    except ValueError as exc:
        raise click.ClickException(str(exc).splitlines()[0]) from exc
    return ((cfg.traction if "traction" in data else tp),
            (cfg.velocity if "velocity" in data else pp))


def _metrics_table(results: dict[str, Any]) -> str:
    rows = [
        ("slip distance", "m", "slip_distance", "{:.4f}"),
        ("dissipated work at contact", "J", "contact_work", "{:.3f}"),
        ("drive work in", "J", "work_in", "{:.3f}"),
        ("distance travelled (body)", "m", "distance", "{:.4f}"),
        ("wheel arc r*theta", "m", "wheel_arc", "{:.4f}"),
        ("time in [mu_k N, mu_s N]", "s", "time_in_band", "{:.2f}"),
        ("  fraction of run", "", "band_fraction", "{:.1%}"),
        ("mean traction", "N", "mean_traction", "{:.2f}"),
        ("mean mu_s N", "N", "mean_mu_s_n", "{:.2f}"),
    ]
    names = list(results)
    w0 = max(len(r[0]) + len(r[1]) + 3 for r in rows)
    lines = [f"{'':{w0}}" + "".join(f"{n:>14}" for n in names)]
    for label, unit, key, fmt in rows:
        head = f"{label} [{unit}]" if unit else label
        lines.append(f"{head:{w0}}" + "".join(f"{fmt.format(results[n][key]):>14}" for n in names))
    if len(names) == 2 and results[names[0]]["slip_distance"] > 0:
        a, b = results[names[0]], results[names[1]]
        for label, key in (("slip distance", "slip_distance"), ("contact work", "contact_work")):
            if a[key] > 0:
                change = 100 * (b[key] / a[key] - 1)
                lines.append(f"{names[1]} vs {names[0]}, {label}: {change:+.1f} %")
    return "\n".join(lines)


#: where the wheel case's figures are explained (and the stairs results pointed to)
PAPER_RESULTS_DOC = "docs/paper-results.md"


def wheel_note(scn: Any, tp: Any, controller: str | None = None) -> str:
    """What the single-wheel case runs, in one sentence for its output (text and JSON): the
    traction algorithm (the paper's literal one unless --params / --switch say otherwise),
    on a blocked wheel or a quarter vehicle, and where the figures are explained."""
    from stickslip_fw.core.params import SwitchTiming, Variant

    if tp.variant is Variant.LITERAL:
        algo = "the paper's literal algorithm (Table 2, eqs. 14-16"
        algo += (", no-delay switch)" if tp.switch is SwitchTiming.IMMEDIATE else ")")
    else:
        algo = f"the {tp.variant.value} variant of the traction controller"
    if scn.body == "blocked":
        plant = ("a blocked wheel (eq. 1 alone, no body: the slip speed is r*omega, so every "
                 "turn of the wheel is slip)")
    else:
        plant = "one wheel under a quarter-vehicle body"
    if controller == "velocity":
        what = (f"velocity control (PID at v_ref) on {plant} (its traction runs: {algo})")
    else:
        what = f"{algo} on {plant}"
    return (f"the wheel case runs {what}, not the robot's controllers on the stairs: these "
            f"slip and work figures are not the stairs results. What they mean: "
            f"{PAPER_RESULTS_DOC}.")


@click.group(short_help="Lockstep simulations (simulated clock, in-process bus).")
def sim() -> None:
    """Lockstep simulations (simulated clock, frames through the DBC on an in-process bus)."""


@sim.command("wheel", short_help="One wheel on the single-wheel plant (eq. 1, Fig. 6).")
@click.option("--controller", type=click.Choice(CONTROLLERS), default="traction", show_default=True,
              help="traction: the stick-slip controller; velocity: PID at 60 mm/s.")
@_scenario_options
@force_option
@out_path_option("Write the per-tick trace CSV (design contract columns + plant truth).")
@out_path_option("Write a figure (.png, .svg or .pdf) of traction vs mu_s N / mu_k N, slip "
                 "speed, torque, state.", callback_format=True,
                 name="--plot")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@domain_errors
def sim_wheel(controller: str, out: Path | None, plot: Path | None, as_json: bool,
              **kw: Any) -> None:
    """One wheel on the single-wheel plant of section 4.1 (eq. 1, Fig. 6 friction)."""
    from stickslip_fw.runtime.trace import write_trace
    from stickslip_sim.harness.lockstep import run_wheel

    scn, tp, pp = _build(**kw)
    t0 = time.perf_counter()
    res = run_wheel(controller, scn, tp, pp, progress=Progress(f"sim {controller}"))  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    m = next(iter(res.metrics.values())).as_dict()
    if out is not None:
        write_trace(out, res.columns, res.rows)
    if plot is not None:
        from stickslip_sim.figures.wheel import plot_wheel_trace

        plot_wheel_trace(res.rows, res.columns, plot,
                         title=f"{controller} control, J={scn.wheel.J}")
    note = wheel_note(scn, tp, controller)
    summary = {"controller": controller, "duration_s": scn.duration, "ticks": res.ticks,
               "wall_s": round(wall, 3), "x_real_time": round(scn.duration / wall, 1), **m,
               "note": note}
    if as_json:
        echo_json(summary)
    else:
        click.echo(_metrics_table({controller: m}))
        click.echo(f"{res.ticks} ticks in {wall:.2f} s wall ({scn.duration / wall:.0f}x real time)"
                   + (f"; trace {out}" if out else "") + (f"; plot {plot}" if plot else ""))
        click.echo(f"note: {note}")


def run_compare(**kw: Any) -> dict[str, dict[str, float]]:
    """Velocity vs traction control on the same plant: metrics by controller."""
    from stickslip_sim.harness.lockstep import run_wheel

    scn, tp, pp = _build(**kw)
    return {c: next(iter(run_wheel(c, scn, tp, pp).metrics.values())).as_dict()
            for c in ("velocity", "traction")}


@click.group(short_help="Velocity control vs traction control, side by side.")
def compare() -> None:
    """Velocity control vs traction control, side by side."""


@compare.command("wheel", short_help="Velocity vs traction on one wheel: slip, work, time.")
@_scenario_options
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@domain_errors
def compare_wheel(as_json: bool, **kw: Any) -> None:
    """Slip distance, contact work, distance and time within [mu_k N, mu_s N].

    The wheel case: the paper's literal algorithm on a blocked wheel by default (see the
    output's note and docs/paper-results.md), not the robot's controllers on the stairs."""
    res = run_compare(**kw)
    scn, tp, _ = _build(**kw)
    note = wheel_note(scn, tp)
    if as_json:
        click.echo(json.dumps({**res, "note": note}, indent=2))
    else:
        click.echo(_metrics_table(res))
        click.echo(f"note: {note}")


@sim.command("fig7", short_help="Paper Fig. 7: traction against the friction band.")
@_scenario_options
@force_option
@out_path_option("Figure to write: .png, .svg or .pdf (format by suffix).", name="--plot",
                 callback_format=True)
@domain_errors
def sim_fig7(plot: Path | None, **kw: Any) -> None:
    """Paper Figure 7: traction vs mu_s N(t) and mu_k N(t), and slip speed."""
    from stickslip_sim.figures.wheel import plot_fig7
    from stickslip_sim.harness.lockstep import run_wheel

    scn, tp, pp = _build(**kw)
    res = {c: run_wheel(c, scn, tp, pp) for c in ("traction", "velocity")}
    path = plot or Path("fig7.png")
    plot_fig7(res, path, J=scn.wheel.J)
    m = {c: r.metrics[next(iter(r.metrics))] for c, r in res.items()}
    click.echo(f"wrote {path}; traction control keeps T in [mu_k N, mu_s N] "
               f"{m['traction'].band_fraction:.0%} of the time "
               f"(velocity control: {m['velocity'].band_fraction:.0%})")


@sim.command("fig8", short_help="Paper Fig. 8: slip distance over a (mu_s, mu_k) grid.")
@_scenario_options(duration=10.0)
@click.option("--grid", type=click.IntRange(2, 30), default=8, show_default=True,
              help="Grid points per friction axis (mu from 0.2 to 0.9).")
@force_option
@out_path_option("Figure to write: .png, .svg or .pdf (format by suffix).", name="--plot",
                 callback_format=True)
@out_path_option("Also write the grid as JSON.", name="--json-out")
@domain_errors
def sim_fig8(plot: Path | None, grid: int, json_out: Path | None, **kw: Any) -> None:
    """Paper Figure 8: slip distance over a (mu_s, mu_k) grid at constant N = 100 N."""
    from stickslip_sim.figures.wheel import fig8_grid, plot_fig8

    kw = {**kw, "n_amp": 0.0 if kw.get("n_amp") is None else kw["n_amp"]}
    scn, tp, _pp = _build(**kw)
    data = fig8_grid(scn, tp, grid, progress=Progress("fig8 grid"))
    path = plot or Path("fig8.png")
    plot_fig8(data, path)
    if json_out is not None:
        json_out.write_text(json.dumps(data, indent=1))
    click.echo(f"wrote {path}: slip distance over mu_s x mu_k ({grid}x{grid} runs of "
               f"{scn.duration:g} s)")


@sim.command("jsweep", short_help="How the comparison depends on the wheel inertia J.")
@_scenario_options
@click.option("--values", default="0.01,0.02,0.06,0.1,0.2", show_default=True,
              help="Comma-separated J values [kg m^2].")
@force_option
@out_path_option("Figure to write: .png, .svg or .pdf (format by suffix).", name="--plot",
                 callback_format=True)
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@domain_errors
def sim_jsweep(values: str, plot: Path | None, as_json: bool, **kw: Any) -> None:
    """How the comparison depends on the wheel inertia J."""
    from stickslip_sim.figures.wheel import plot_jsweep

    try:
        js = [float(v) for v in values.split(",") if v.strip()]
    except ValueError:
        raise click.BadParameter(f"not a list of numbers: {values!r}",
                                 param_hint="--values") from None
    out = {}
    prog = Progress("J sweep")
    for i, J in enumerate(js):
        out[J] = run_compare(**{**kw, "J": J})
        prog(i + 1, len(js))
    if plot is not None:
        plot_jsweep(out, plot)
    if as_json:
        echo_json({str(k): v for k, v in out.items()})
        return
    click.echo(f"{'J [kg m^2]':>11} {'slip vel [m]':>13} {'slip trac [m]':>14} {'change':>8} "
               f"{'work vel [J]':>13} {'work trac [J]':>14} {'band trac':>10}")
    for J, r in out.items():
        v, t = r["velocity"], r["traction"]
        ch = 100 * (t["slip_distance"] / v["slip_distance"] - 1) if v["slip_distance"] else 0.0
        click.echo(f"{J:>11g} {v['slip_distance']:>13.4f} {t['slip_distance']:>14.4f} {ch:>+7.1f}% "
                   f"{v['contact_work']:>13.3f} {t['contact_work']:>14.3f} "
                   f"{t['band_fraction']:>10.1%}")


COMMANDS = [sim, compare]
