"""``stickslip sim stairs``, ``stickslip design stairs``, ``stickslip bench sim``: the robot."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import click

from stickslip_cli.cmd_bench import bench
from stickslip_cli.cmd_sim import CONTROLLERS, _load_params, sim
from stickslip_cli.common import Progress, domain_errors, echo_json, force_option, out_path_option
from stickslip_cli.inputs import TOML_FILE, plant_value, sim_seconds

STAIRS_CONTROLLERS = ("traction", "velocity", "traction-all")  # scenario.STAIRS_CONTROLLERS


class StairsInput(click.ParamType[Any]):
    """A shipped stairs name (``reference``, ``building``) or a stairs TOML file."""

    name = "name|file"

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Any:
        from stickslip_sim.stairs.catalog import STAIRS_FILES

        if isinstance(value, str) and value in STAIRS_FILES:
            return value
        return TOML_FILE.convert(value, param, ctx)


def _stairs_help() -> str:
    """The shipped stairs with rise and run, for --help (read from the stairs files)."""
    try:
        from stickslip_sim.stairs.catalog import named_stairs

        items = [f"{n} (rise {ns.stairs.rise * 1e3:.0f} mm, run {ns.stairs.run * 1e3:.0f} mm, "
                 f"{ns.stairs.steps} steps, mu_s {ns.mu_s:g} / mu_k {ns.mu_k:g}, robot "
                 f"{ns.robot_path.stem})" for n, ns in named_stairs().items()]
    except Exception as exc:  # a broken data file must not break --help
        return f"(shipped stairs unreadable: {exc})"
    return "; ".join(items)


def _robot_options(fn: Any) -> Any:
    opts = [
        click.option("--geometry", type=TOML_FILE,
                     default=None, help="Robot geometry TOML ([robot]; default: the stairs' "
                                        "robot, for the reference stairs the shipped "
                                        "parameter set)."),
        click.option("--stairs", "stairs_file", type=StairsInput(),
                     default=None, help="Stairs: a shipped name or a stairs TOML ([stairs], "
                                        "optional [climb]; default: reference). Shipped: "
                                        + _stairs_help() + ". A name also sets the robot and "
                                        "the friction unless --geometry / --mu-s / --mu-k do."),
        click.option("--mu-s", type=float, default=None,
                     callback=plant_value("mu_s"),
                     help="Static friction coefficient (default: the stairs'; reference 0.7)."),
        click.option("--mu-k", type=float, default=None,
                     callback=plant_value("mu_k"),
                     help="Kinetic friction coefficient (default: the stairs'; reference 0.5)."),
        click.option("--max-time", type=sim_seconds(0.1), default=None,
                     help="Give up after this much simulated time [s] (default 120)."),
    ]
    for o in reversed(opts):
        fn = o(fn)
    return fn


def build_scenario(geometry: Path | None, stairs_file: Path | str | None, mu_s: float | None,
                   mu_k: float | None, max_time: float | None) -> Any:
    """A StairsScenario from the CLI options, validated (GeometryError names the field).

    A stairs name or a file with a ``[climb]`` table brings its robot and friction, which
    ``--geometry`` and ``--mu-s``/``--mu-k`` override; without ``--stairs``, today's robot on
    the reference stairs at the paper's friction.
    """
    from dataclasses import replace

    from stickslip_sim.plants.friction import FrictionParams
    from stickslip_sim.stairs.catalog import resolve_stairs
    from stickslip_sim.stairs.geometry import load_robot
    from stickslip_sim.stairs.scenario import StairsScenario

    scn = StairsScenario()
    base = FrictionParams()
    if stairs_file is not None:
        ns = resolve_stairs(stairs_file)
        scn = replace(scn, stairs=ns.stairs, geometry=ns.robot())
        base = replace(base, mu_s=ns.mu_s, mu_k=ns.mu_k)
        scn = replace(scn, friction=base)
    if geometry is not None:
        scn = replace(scn, geometry=load_robot(geometry))
    fr = {k: v for k, v in (("mu_s", mu_s), ("mu_k", mu_k)) if v is not None}
    if fr:
        if not fr.get("mu_k", base.mu_k) < fr.get("mu_s", base.mu_s):
            raise click.BadParameter(f"mu_k ({fr.get('mu_k', base.mu_k):g}) must be below "
                                     f"mu_s ({fr.get('mu_s', base.mu_s):g})",
                                     param_hint="--mu-k")
        scn = replace(scn, friction=replace(base, **fr))
    if max_time is not None:
        scn = replace(scn, max_time=max_time)
    return scn


def _plant_options(fn: Any) -> Any:
    opts = [
        click.option("--dt", "dt_ms", type=click.FloatRange(0.01, 5.0), default=None,
                     help="Plant step [ms] (default: the shipped one, docs/robot.md's "
                          "convergence table; must divide the 10 ms controller period)."),
        click.option("--damping", type=click.FloatRange(0.0, 1000.0), default=None,
                     help="Eq. 17's contact damping c [N s/mm] (default: the shipped one)."),
        click.option("--jitter", "jitter_ms", type=click.FloatRange(0.0, 9.0), default=None,
                     help="SYNC sample jitter bound [ms]: each tick the drives sample up to "
                          "this late, drawn from --seed (default 0: on time)."),
        click.option("--seed", type=click.IntRange(0, 2**31 - 1), default=None,
                     help="The jitter's random sequence (default 0)."),
    ]
    for o in reversed(opts):
        fn = o(fn)
    return fn


def with_plant(scn: Any, dt_ms: float | None = None, damping: float | None = None,
               jitter_ms: float | None = None, seed: int | None = None) -> Any:
    """The scenario with the plant options applied (a usage error naming the option if the
    step does not divide the controller period or the jitter is not below it)."""
    from dataclasses import replace

    if dt_ms is not None:
        dt = dt_ms * 1e-3
        k = round(scn.period / dt)
        if k < 1 or abs(k * dt - scn.period) > 1e-9 * scn.period:
            raise click.BadParameter(f"must divide the controller period "
                                     f"({scn.period * 1e3:g} ms), got {dt_ms:g}",
                                     param_hint="'--dt'")
        scn = replace(scn, plant_dt=scn.period / k)
    if damping is not None:
        scn = replace(scn, law=replace(scn.law, c=damping * 1000.0))
    if jitter_ms is not None:
        if not jitter_ms * 1e-3 < scn.period:
            raise click.BadParameter(f"must be below the controller period "
                                     f"({scn.period * 1e3:g} ms), got {jitter_ms:g}",
                                     param_hint="'--jitter'")
        scn = replace(scn, jitter=jitter_ms * 1e-3)
    if seed is not None:
        scn = replace(scn, seed=seed)
    return scn


def _three_d_options(fn: Any) -> Any:
    opts = [
        click.option("--model", type=click.Choice(("planar", "3d")), default="planar",
                     show_default=True,
                     help="planar: one side of the robot (the reference); 3d: both sides, "
                          "nodes 1-3 left and 4-6 right, each side on its own stairs and "
                          "friction, the chassis free to pitch and roll (yaw held)."),
        click.option("--right-stairs", type=StairsInput(), default=None,
                     help="3d: the right side's stairs, a shipped name or a stairs TOML "
                          "(its [stairs] only; default: as --stairs)."),
        click.option("--right-mu-s", type=float, default=None, callback=plant_value("mu_s"),
                     help="3d: the right side's static friction (default: the left's)."),
        click.option("--right-mu-k", type=float, default=None, callback=plant_value("mu_k"),
                     help="3d: the right side's kinetic friction (default: the left's)."),
    ]
    for o in reversed(opts):
        fn = o(fn)
    return fn


def build_3d(scn: Any, model: str, right_stairs: Path | str | None, right_mu_s: float | None,
             right_mu_k: float | None) -> Any:
    """The scenario with the 3-D options applied (a usage error if one is given without
    ``--model 3d``, or the right side's mu_k is not below its mu_s)."""
    from dataclasses import replace

    from stickslip_sim.stairs.catalog import resolve_stairs

    given = [n for n, v in (("--right-stairs", right_stairs), ("--right-mu-s", right_mu_s),
                            ("--right-mu-k", right_mu_k)) if v is not None]
    if model != "3d":
        if given:
            raise click.UsageError(f"{', '.join(given)}: need --model 3d")
        return scn
    scn = replace(scn, model="3d")
    if right_stairs is not None:
        scn = replace(scn, right_stairs=resolve_stairs(right_stairs).stairs)
    fr = {k: v for k, v in (("mu_s", right_mu_s), ("mu_k", right_mu_k)) if v is not None}
    if fr:
        base = scn.friction
        if not fr.get("mu_k", base.mu_k) < fr.get("mu_s", base.mu_s):
            raise click.BadParameter(f"right mu_k ({fr.get('mu_k', base.mu_k):g}) must be below "
                                     f"right mu_s ({fr.get('mu_s', base.mu_s):g})",
                                     param_hint="--right-mu-k")
        scn = replace(scn, right_friction=replace(base, **fr))
    return scn


class _ClimbProgress:
    """Progress of a climb: rear-axle x against the finish line [m]."""

    def __init__(self, label: str) -> None:
        self._p = Progress(label)

    def __call__(self, x: float, finish: float) -> None:
        self._p(max(0, round(1000 * x)), max(1, round(1000 * finish)))


def _table3d(summary: dict[str, Any]) -> str:
    w = summary["wheels"]
    t = summary["three_d"]
    nodes = sorted(w, key=int)
    lines = [f"{summary['controller']} control (3-D): {summary['outcome']} after "
             f"{summary['time']:.2f} s (w1-w3 left, w4-w6 right: front, middle, rear)",
             f"{'':28}" + "".join(f"{'w' + str(n):>9}" for n in nodes) + f"{'total':>9}"]
    for label, key, fmt in (("slip distance [m]", "slip_distance", "{:.3f}"),
                            ("  of it above v_s [m]", "slip_sliding", "{:.3f}"),
                            ("contact dissipation [J]", "contact_work", "{:.2f}"),
                            ("motor energy |P| [J]", "motor_energy", "{:.2f}")):
        vals = [w[n][key] for n in nodes]
        lines.append(f"{label:28}" + "".join(f"{fmt.format(v):>9}" for v in vals)
                     + f"{fmt.format(sum(vals)):>9}")
    ym = t["yaw_moment"]
    lines.append(f"roll: peak {math.degrees(t['roll_peak']):.3f} deg, final "
                 f"{math.degrees(t['roll_final']):.3f} deg; held yaw moment: mean "
                 f"{ym['mean']:.2f} N m, peak {ym['peak']:.2f} N m")
    e = summary["energy"]
    lines.append(f"energy balance: motor work {e['motor_work']:.3f} J, residual "
                 f"{e['residual']:.2e} J ({e['residual'] / e['motor_work']:.1e} of it)"
                 if e["motor_work"] else "energy balance: no motor work")
    return "\n".join(lines)


def _table(summary: dict[str, Any]) -> str:
    if "three_d" in summary:
        return _table3d(summary)
    w = summary["wheels"]
    lines = [f"{summary['controller']} control: {summary['outcome']} after {summary['time']:.2f} s"
             f" (planar wheels: w1 front, w2 middle, w3 rear; one side of the robot)",
             f"{'':28}{'w1':>10}{'w2':>10}{'w3':>10}{'total':>10}"]
    for label, key, fmt in (("slip distance [m]", "slip_distance", "{:.3f}"),
                            ("  of it above v_s [m]", "slip_sliding", "{:.3f}"),
                            ("contact dissipation [J]", "contact_work", "{:.2f}"),
                            ("motor energy |P| [J]", "motor_energy", "{:.2f}")):
        vals = [w[n][key] for n in (1, 2, 3)]
        lines.append(f"{label:28}" + "".join(f"{fmt.format(v):>10}" for v in vals)
                     + f"{fmt.format(sum(vals)):>10}")
    e = summary["energy"]
    lines.append(f"energy balance: motor work {e['motor_work']:.3f} J, residual "
                 f"{e['residual']:.2e} J ({e['residual'] / e['motor_work']:.1e} of it)"
                 if e["motor_work"] else "energy balance: no motor work")
    return "\n".join(lines)


def _list_stairs(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if not value or ctx.resilient_parsing:
        return
    from stickslip_sim.stairs.catalog import family, named_stairs

    for n, ns in named_stairs().items():
        st = ns.stairs
        click.echo(f"{n:<10} rise {st.rise * 1e3:4.0f} mm  run {st.run * 1e3:4.0f} mm  "
                   f"{st.steps} steps (top {st.top * 1e3:.0f} mm)  mu_s {ns.mu_s:g} / mu_k "
                   f"{ns.mu_k:g}  robot {ns.robot_path.name}  [{ns.path.name}]")
    fam = family("building")
    rises = sorted({round(f.rise * 1e3) for f in fam})
    runs = sorted({round(f.run * 1e3) for f in fam})
    click.echo(f"building family (sweeps, stickslip design linkage): {len(fam)} stairs of "
               f"{fam[0].steps} steps, rise {', '.join(map(str, rises))} mm x run "
               f"{', '.join(map(str, runs))} mm")
    ctx.exit(0)


@sim.command("stairs", short_help="One climb of the robot in lockstep (MuJoCo).")
@click.option("--controller", type=click.Choice(STAIRS_CONTROLLERS), default="traction",
              show_default=True,
              help="traction: front wheels PID, middle and rear wheels the traction controller "
                   "(Table 3); velocity: every wheel PID at 60 mm/s; traction-all: the "
                   "traction controller on every wheel.")
@click.option("--list", "list_stairs", is_flag=True, expose_value=False, is_eager=True,
              callback=_list_stairs, help="List the shipped stairs (rise, run) and exit.")
@_robot_options
@_three_d_options
@click.option("--params", "params_file", type=TOML_FILE, default=None,
              help="TOML with [traction] and/or [velocity] tables (the daemon config's keys; "
                   "default: the robot's shipped controllers; config/paper.toml: the paper's).")
@_plant_options
@force_option(expose=True)
@out_path_option("Write the per-tick trace CSV (design columns, plant truth, body pose).")
@out_path_option("Write a time-series figure of the climb (png, svg, pdf).", name="--plot")
@out_path_option("Write snapshots of the robot on the stairs (Fig. 12).", name="--snapshots")
@out_path_option("Write an animation of the climb (gif or mp4).", name="--animate")
@out_path_option("Write the MuJoCo model exactly as simulated (MJCF; opens in MuJoCo's viewer, "
                 "see docs/robot.md).", name="--mjcf")
@out_path_option("Write the trajectory: one qpos row per controller tick, in the model's qpos "
                 "order (.npy).", name="--qpos")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@domain_errors
def sim_stairs(controller: str, params_file: str | None, out: Path | None, plot: Path | None,
               snapshots: Path | None, animate: Path | None, mjcf: Path | None,
               qpos: Path | None, force: bool, as_json: bool, model: str,
               right_stairs: Path | str | None, right_mu_s: float | None,
               right_mu_k: float | None, **kw: Any) -> None:
    """One climb of the robot in lockstep: firmware node, six emulated drives, MuJoCo robot.

    Ends at the finish line (rear wheel on the landing), or when stuck; never at a fixed time.
    With --model 3d both sides are simulated, each on its own stairs and friction (the
    pictures show the left side). --mjcf and --qpos write the model as run and its
    trajectory (python -m stickslip_sim.stairs.mjcheck checks them with MuJoCo alone).
    """
    from dataclasses import replace

    from stickslip_fw.config import default_config
    from stickslip_fw.runtime.trace import write_trace
    from stickslip_sim.stairs.scenario import run_stairs

    if mjcf is not None and qpos is not None and mjcf.resolve() == qpos.resolve():
        raise click.BadParameter("--mjcf and --qpos name the same file", param_hint="--qpos")
    plant_kw = {k: kw.pop(k) for k in ("dt_ms", "damping", "jitter_ms", "seed")}
    scn = build_3d(build_scenario(**kw), model, right_stairs, right_mu_s, right_mu_k)
    scn = with_plant(scn, **plant_kw)
    robot = default_config()  # the robot's shipped controllers; --params overrides
    r_wheel = scn.geometry.r  # the set points (60 mm/s) on this robot's wheel
    tp = replace(robot.traction, radius=r_wheel)
    pp = replace(robot.velocity, radius=r_wheel)
    if params_file is not None:
        tp, pp = _load_params(Path(params_file), tp, pp)
    t0 = time.perf_counter()
    res = run_stairs(controller, scn, tp, pp,  # type: ignore[arg-type]
                     progress=_ClimbProgress(f"sim stairs {controller} [mm]"),
                     record=mjcf is not None or qpos is not None)
    wall = time.perf_counter() - t0
    if out is not None:
        write_trace(out, res.columns, res.rows)
    _write_model(res, mjcf, qpos, force)
    _pictures(res, scn, plot, snapshots, animate, controller)
    summary = {**res.summary(), "scenario": _scenario_info(scn, kw.get("stairs_file")),
               "wall_s": round(wall, 3),
               "x_real_time": round(res.time / wall, 1) if wall > 0 else None}
    if as_json:
        echo_json(summary)
    else:
        click.echo(_table(summary))
        click.echo(f"{res.lockstep.ticks} ticks in {wall:.1f} s wall "
                   f"({res.time / wall:.1f}x real time)" + (f"; trace {out}" if out else ""))


def _write_model(res: Any, mjcf: Path | None, qpos: Path | None, force: bool) -> None:
    """The model as run (MJCF) and its trajectory (.npy), each written atomically."""
    from stickslip_fw.runtime.files import OutputFileError, write_atomic, write_via

    try:
        if mjcf is not None:
            write_atomic(mjcf, res.mjcf, force=force)
        if qpos is not None:
            import numpy as np

            def save(tmp: Path) -> None:
                with open(tmp, "wb") as f:  # a file object: np.save adds no suffix
                    np.save(f, res.qpos, allow_pickle=False)

            write_via(qpos, save, force=force, suffix=".npy")
    except OutputFileError as exc:
        raise click.ClickException(str(exc)) from None


def _scenario_info(scn: Any, stairs: Any) -> dict[str, Any]:
    """What was climbed: stairs, robot front axle, friction (for the JSON)."""
    st, g = scn.stairs, scn.geometry
    out = {"stairs": str(stairs) if stairs is not None else "reference",
           "rise": st.rise, "run": st.run, "steps": st.steps, "top": st.top,
           "mu_s": scn.friction.mu_s, "mu_k": scn.friction.mu_k,
           "wheel_x": {k: v[0] for k, v in g.wheels().items()},
           "plant_dt": scn.plant_dt, "damping": scn.law.c / 1000.0, "jitter": scn.jitter,
           "seed": scn.seed}
    if getattr(scn, "model", "planar") == "3d":
        rs, rf = scn.right
        out.update(model="3d", track=g.track,
                   right={"rise": rs.rise, "run": rs.run, "steps": rs.steps, "top": rs.top,
                          "first_riser": rs.first_riser, "mu_s": rf.mu_s, "mu_k": rf.mu_k})
    return out


def _pictures(res: Any, scn: Any, plot: Path | None, snapshots: Path | None,
              animate: Path | None, controller: str) -> None:
    if plot is None and snapshots is None and animate is None:
        return
    try:
        from stickslip_sim.figures import robot as rf
    except ImportError as exc:  # pragma: no cover - the module ships with the CLI
        raise click.ClickException(f"robot figures unavailable: {exc}") from None
    if plot is not None:
        rf.plot_climb(res.columns, res.rows, plot, title=f"{controller} control on the stairs")
    if snapshots is not None:
        rf.snapshots(res.columns, res.rows, scn.geometry, scn.stairs, snapshots)
    if animate is not None:
        rf.animate(res.columns, res.rows, scn.geometry, scn.stairs, animate)


@click.group(short_help="Parameter design from the robot model (eqs. 6-8).")
def design() -> None:
    """Parameter design from the robot model (eqs. 6-8)."""


@design.command("stairs", short_help="Kinematic incompatibility of the climb (Fig. 11).")
@_robot_options
@force_option
@out_path_option("Write Fig. 11 (wheel accelerations from kinematic incompatibility).",
                 name="--plot")
@click.option("--guard", type=click.FloatRange(0.0, 10.0), default=0.15, show_default=True,
              help="Singular configuration window around each contact change [s].")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@domain_errors
def design_stairs(plot: Path | None, guard: float, as_json: bool, **kw: Any) -> None:
    """Kinematic incompatibility (Fig. 11, eq. 7): every wheel's angular acceleration while the
    robot climbs at 60 mm/s with no wheel slipping; the largest outside singular configurations.
    """
    from stickslip_sim.stairs.design import kinematic_incompatibility

    scn = build_scenario(**kw)
    inc = kinematic_incompatibility(scn.geometry, scn.stairs, guard=guard)
    if plot is not None:
        from stickslip_sim.figures import robot as rf

        rf.plot_fig11(inc, plot)
    out = {"max_alpha": inc.max_alpha, "p99_alpha": inc.p99_alpha,
           "max_alpha_with_singular": inc.max_alpha_all,
           "reached_top": inc.reached_top, "time": inc.t[-1] if inc.t else 0.0,
           "singular_fraction": sum(inc.singular) / max(len(inc.singular), 1),
           "guard_s": guard}
    if as_json:
        echo_json(out)
        return
    click.echo(f"largest wheel angular acceleration from kinematic incompatibility, outside "
               f"singular configurations: {inc.max_alpha:.3f} rad/s^2, 99 % of the time below "
               f"{inc.p99_alpha:.3f} (paper: < 1)")
    click.echo(f"including singular configurations (contact changes, +-{guard:g} s, "
               f"{out['singular_fraction']:.0%} of the climb): {inc.max_alpha_all:.1f} rad/s^2"
               + (f"; plot {plot}" if plot else ""))


def _fmt_value(v: float) -> str:
    return f"{v:.4g}"


@design.command("draw", short_help="Draw a robot's linkage and its start on the stairs.")
@_robot_options
@force_option
@out_path_option("Write the drawing (png, svg, pdf; required).", name="--plot",
                 callback_format=True)
@domain_errors
def design_draw(plot: Path | None, **kw: Any) -> None:
    """The robot's linkage in its flat start pose, dimensioned, and its start on the stairs
    (--geometry, default the stairs' robot; --stairs, default reference): the pictures of
    docs/robot.md."""
    from stickslip_sim.figures import robot as rf

    if plot is None:
        raise click.UsageError("nothing to draw: give --plot PATH")
    scn = build_scenario(**kw)
    rf.draw_geometry(scn.geometry, scn.stairs, plot)
    click.echo(f"drawing {plot}")


@design.command("history", short_help="Redraw a recorded linkage search (design linkage --out).")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@force_option
@out_path_option("Draw the best design on the building stairs (png, svg, pdf).", name="--plot",
                 callback_format=True)
@out_path_option("Plot the search's history: every design's score (png, svg, pdf).",
                 name="--history", callback_format=True)
@click.option("--json", "as_json", is_flag=True, help="Print the best design as JSON.")
@domain_errors
def design_history(file: Path, plot: Path | None, history: Path | None, as_json: bool) -> None:
    """FILE's search (the JSON lines of `design linkage --out`) without running it again: its
    best design, the drawing of it (--plot) and the history (--history) that `design
    linkage` draws, from the designs as they were scored then."""
    from stickslip_sim.figures import robot as rf
    from stickslip_sim.stairs import linkage as lk
    from stickslip_sim.stairs.catalog import resolve_stairs

    evs = lk.read_history(file)
    best = max(evs, key=lambda e: e.score)
    g = lk.build(best.point)
    if plot is not None:
        rf.draw_geometry(g, resolve_stairs("building").stairs, plot)
    if history is not None:
        rf.plot_search([e.score for e in evs], [[c.outcome for c in e.climbs] for e in evs],
                       history, title=f"{file.name}: best #{best.index}, score "
                       f"{best.score:.4f}")
    if as_json:
        echo_json({"file": str(file), "designs": len(evs), "best": best.as_dict(),
                   "design": lk.design_point(best.point)})
        return
    click.echo(f"{file}: {len(evs)} designs; best #{best.index}: score {best.score:.6f}"
               + (f"; drawing {plot}" if plot else "") + (f"; history {history}" if history
                                                          else ""))


@design.command("traction", short_help="Traction parameters from the robot model, with reasons.")
@_robot_options
@click.option("--margin", type=click.FloatRange(0.0, 1000.0), default=1.0, show_default=True,
              help="Eq. 7's epsilon: alpha_max above the largest kinematic-incompatibility "
                   "acceleration [rad/s^2].")
@click.option("--guard", type=click.FloatRange(0.0, 10.0), default=0.15, show_default=True,
              help="Singular configuration window around each contact change [s].")
@click.option("--json", "as_json", is_flag=True, help="Print the design as JSON.")
@click.option("--write", "write", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the derived [traction] values (variant = \"governed\") into this robot "
                   "config file, keeping its comments and other tables.")
@click.option("--force", is_flag=True, help="With --write: create the file if it does not exist.")
@domain_errors
def design_traction(margin: float, guard: float, as_json: bool, write: Path | None, force: bool,
                    **kw: Any) -> None:
    """The governed traction variant's parameters from the robot model, each with its reason.

    alpha_max by eq. 7 (kinematic incompatibility climb, like `design stairs`) and checked by
    eq. 8 at the traction wheels' loads (10th percentile of the normal force of a lockstep
    velocity climb); release, restick_alpha, hold_time, slow_band, k_slow and the governor
    gains from the friction, the loads, the wheel inertia and the loop period. Where the
    shipped value (the robot's default config) differs, both are printed.
    """
    from stickslip_sim.stairs.param_design import design_traction as derive

    if write is not None and not write.exists() and not force:
        raise click.BadParameter(f"{write} does not exist (--force creates it)",
                                 param_hint="--write")
    scn = build_scenario(**kw)
    d = derive(scn, margin=margin, guard=guard,
               progress=_ClimbProgress("design traction: velocity climb [mm]"))
    if write is not None:
        _write_traction(write, d.params())
    if as_json:
        echo_json({**d.as_dict(), "written": str(write) if write is not None else None})
        return
    e7, e8 = d.eq7, d.eq8
    click.echo(f"eq. 7: kinematic incompatibility {e7['max_alpha']:.2f} rad/s^2 outside singular "
               f"configurations (99 % below {e7['p99_alpha']:.2f}) + margin {margin:g} "
               f"-> alpha_max {e7['alpha_max']:g}")
    verdict = ("> alpha_max: detected in time" if e8["ok"]
               else f"<= alpha_max {e7['alpha_max']:g}: NOT detected within t_r")
    click.echo(f"eq. 8: after a breakaway at N = {e8['n_low']:.1f} N (p{e8['quantile'] * 100:.0f} "
               f"load, wheel w{e8['wheel']}), within t_r = {e8['t_r'] * 1e3:.0f} ms (tick + "
               f"command delay + filter lag) a wheel reaches {e8['a_reach']:.2f} rad/s^2 "
               f"{verdict}" + ("" if e8["ok_shipped"] else
                               f"; the shipped alpha_max {e8['shipped_alpha_max']:g} is too high"))
    width = max(len(v.name) for v in d.values)
    for v in d.values:
        shipped = (f"  (shipped {_fmt_value(v.shipped)})" if v.differs and v.shipped is not None
                   else "")
        click.echo(f"  {v.name:<{width}} = {_fmt_value(v.value):<6} {v.unit:<9}{shipped:<18}"
                   f" {v.reason}")
    for n in d.notes:
        click.echo(f"note: {n}")
    if write is not None:
        click.echo(f"wrote [traction] ({len(d.params())} keys) to {write}")


def _write_traction(path: Path, values: dict[str, Any]) -> None:
    """Into an existing config (comments kept), or a new one holding only [traction]."""
    from stickslip_fw.config import save_tuning

    created = False
    if not path.exists():
        if not path.parent.is_dir():
            raise click.BadParameter(f"{path.parent} is not a folder", param_hint="--write")
        path.write_text("# Robot configuration: [traction] from `stickslip design traction`.\n"
                        "# Every other table and key has its default (config/robot.toml).\n",
                        encoding="utf-8")
        created = True
    try:
        save_tuning(path, "traction", values)
    except BaseException:
        if created:
            path.unlink(missing_ok=True)
        raise


@bench.command("sim", short_help="Lockstep speed of one climb on both paths (frames, core); "
               "--sweep N: sweep throughput.")
@click.option("--controller", type=click.Choice(CONTROLLERS), default="traction", show_default=True)
@click.option("--runs", type=click.IntRange(1, 1000), default=3, show_default=True,
              help="Climbs timed on each path (median quoted).")
@click.option("--sweep", "sweep_n", type=click.IntRange(1, 1024), default=None,
              help="Also time N independent climbs (the shipped parameters, the batch's core "
                   "path) through a 1-process pool and through the all-core process pool: "
                   "climbs per minute of each and the speed-up (key 'sweep').")
@click.option("--dt", "dt_ms", type=click.FloatRange(0.01, 5.0), default=None,
              help="Plant step of the timed climbs [ms] (default: the shipped step, "
                   "contact.PLANT_DT; key plant_dt_s).")
@domain_errors
def bench_sim(controller: str, runs: int, sweep_n: int | None, dt_ms: float | None) -> None:
    """Lockstep speed of one climb (firmware + drives + robot at the shipped plant step, or
    --dt), x real time, on both lockstep paths: ``frames`` (every frame through the DBC on
    the in-process bus; single runs' default) and ``core`` (the same node and drives
    without frames; batch climbs'), and whether they gave the same climb to the last bit
    (``identical``).

    Per core: simulated time over the process's CPU time (``frames_x_realtime``,
    ``core_x_realtime``: medians over the runs, other work on the machine does not count;
    ``*_best``: the fastest run; ``core_speedup``: the median of the paired runs' CPU-time
    ratios); the wall-clock figures under ``paths``. With --sweep N, the sweep's throughput."""
    from stickslip_sim.stairs.bench import bench_sim as run

    echo_json(run(controller, runs, sweep_n,
                  progress=lambda name: Progress(f"bench sweep {name} [climbs]"),
                  dt=None if dt_ms is None else dt_ms * 1e-3))

COMMANDS = [design]


@design.command("linkage", short_help="Search a linkage for building stairs (CMA-ES, seeded).")
@click.option("--seed", type=click.IntRange(0, 2**31 - 1), default=None,
              help="CMA-ES seed: the same seed and budget give the same designs and scores "
                   "(default: the shipped design's, 1).")
@click.option("--budget", type=click.IntRange(1, 100000), default=None,
              help="Climbs to spend (a design costs one per search stairs; default: the "
                   "shipped design's budget).")
@click.option("--popsize", type=click.IntRange(2, 1000), default=None,
              help="CMA-ES population (default: the shipped design's).")
@click.option("--seeds", type=click.IntRange(1, 100), default=None,
              help="Jitter seeds each search stairs is climbed over (default 3).")
@click.option("--jitter", "jitter_ms", type=click.FloatRange(0.0, 9.0), default=None,
              help="SYNC sample jitter bound of the search climbs [ms] (default 1; 0: one "
                   "climb per stairs, no jitter).")
@click.option("--vary-radius", is_flag=True,
              help="Search the wheel radius too (60-100 mm; Table 1's masses kept).")
@click.option("--vary-clearance", is_flag=True,
              help="Search the chassis body's ground clearance too (20-150 mm).")
@click.option("--wide-spacing", is_flag=True,
              help="Widen the axle spacing's bounds (middle axle 0.30-0.70 m, front arm "
                   "0.15-0.50 m).")
@click.option("--workers", type=click.IntRange(1, 256), default=1, show_default=True,
              help="Processes scoring a population's designs (the same designs and scores).")
@click.option("--mu-s", type=float, default=None, callback=plant_value("mu_s"),
              help="Static friction of the search climbs (default: the building stairs').")
@click.option("--mu-k", type=float, default=None, callback=plant_value("mu_k"),
              help="Kinetic friction of the search climbs (default: the building stairs').")
@force_option
@out_path_option("Write every evaluated design (JSON lines: point, climbs, score).")
@out_path_option("Write the best design as a robot TOML ([robot]).", name="--write")
@out_path_option("Draw the best design on the building stairs (png, svg, pdf).", name="--plot",
                 callback_format=True)
@out_path_option("Plot the search's history: every design's score (png, svg, pdf).",
                 name="--history", callback_format=True)
@click.option("--json", "as_json", is_flag=True, help="Print the best design as JSON.")
@domain_errors
def design_linkage(seed: int | None, budget: int | None, popsize: int | None,
                   seeds: int | None, jitter_ms: float | None, vary_radius: bool,
                   vary_clearance: bool, wide_spacing: bool, workers: int, mu_s: float | None,
                   mu_k: float | None, out: Path | None, write: Path | None, plot: Path | None,
                   history: Path | None, as_json: bool) -> None:
    """The four-bar designed for building stairs: CMA-ES (the cma package) over link lengths,
    pin positions, wheel spacing, centre of mass and rocker a's stop range (Table 1 masses,
    r = 60 mm), each design scored by screening climbs under velocity control on three-step
    flights of the building family (rises and runs in `sim stairs --list`), each over
    `--seeds` jitter seeds. What a builder would change joins only when asked:
    `--vary-radius`, `--vary-clearance`, `--wide-spacing`.

    `--seed N` with the default budget reproduces the shipped design's score
    (data/robot_building.toml's header says the seed, budget and score).
    """
    import json

    from stickslip_sim.stairs import linkage as lk
    from stickslip_sim.stairs.compare import make_executor

    cfg = lk.SHIPPED_SEARCH
    seed = seed if seed is not None else cfg["seed"]
    n_seeds = seeds if seeds is not None else lk.SEARCH_SEEDS
    jitter = jitter_ms * 1e-3 if jitter_ms is not None else lk.JITTER
    params = lk.space(vary_radius, vary_clearance, wide_spacing)
    n_pop = popsize if popsize is not None else cfg["popsize"]
    fr = lk.search_friction(mu_s, mu_k)
    stairs = lk.search_stairs()
    spent = [0]
    prog = Progress("design linkage [climbs]")
    fh = out.open("w", encoding="utf-8") if out is not None else None
    n_budget = budget if budget is not None else cfg["budget"]

    def on_eval(ev: Any) -> None:
        spent[0] += len(ev.climbs)
        prog(spent[0], n_budget)
        if fh is not None:
            fh.write(json.dumps(ev.as_dict()) + "\n")
            fh.flush()

    t0 = time.perf_counter()
    try:
        with make_executor("process" if workers > 1 else "serial", workers) as ex:
            evs = lk.search(stairs, fr, seed, n_budget, popsize=n_pop, on_eval=on_eval,
                            seeds=n_seeds, jitter=jitter, params=params, executor=ex)
    finally:
        if fh is not None:
            fh.close()
    wall = time.perf_counter() - t0
    best = max(evs, key=lambda e: e.score)
    g = lk.build(best.point)
    command = lk.search_command(seed, n_budget, n_pop, n_seeds, jitter, vary_radius,
                                vary_clearance, wide_spacing)
    if write is not None:
        write.write_text(lk.robot_toml(g, lk.robot_header(best, command, n_budget, fr, wall,
                                                          g.r)), encoding="utf-8")
    if plot is not None:
        from stickslip_sim.figures import robot as rf
        from stickslip_sim.stairs.catalog import resolve_stairs

        rf.draw_geometry(g, resolve_stairs("building").stairs, plot)
    if history is not None:
        from stickslip_sim.figures import robot as rf

        rf.plot_search([e.score for e in evs], [[c.outcome for c in e.climbs] for e in evs],
                       history, title=f"design linkage --seed {seed} --budget {n_budget}: "
                       f"best #{best.index}, score {best.score:.4f}")
    wheel_x = {k: v[0] for k, v in g.wheels().items()}
    res: dict[str, Any] = {
           "seed": seed, "budget": n_budget, "designs": len(evs), "climbs": spent[0],
           "command": f"stickslip {command}", "seeds": n_seeds, "jitter": jitter,
           "space": [q.name for q in params], "workers": workers,
           "wall_s": round(wall, 1), "mu_s": fr.mu_s, "mu_k": fr.mu_k,
           "stairs": [{"rise": s.rise, "run": s.run, "steps": s.steps} for s in stairs],
           "best": best.as_dict(), "design": lk.design_point(best.point),
           "wheel_x": wheel_x,
           "out": str(out) if out else None, "written": str(write) if write else None}
    if as_json:
        echo_json(res)
        return
    click.echo(f"{len(evs)} designs, {spent[0]} climbs in {wall:.1f} s wall (seed {seed}); "
               f"best #{best.index}: score {best.score:.6f}")
    for c in best.climbs:
        click.echo(f"  rise {c.rise * 1e3:.0f} mm run {c.run * 1e3:.0f} mm: {c.outcome} after "
                   f"{c.time:.1f} s, treads reached w1 {c.heights[0] * 1e3:.0f} w2 "
                   f"{c.heights[1] * 1e3:.0f} w3 {c.heights[2] * 1e3:.0f} mm")
    w = wheel_x
    click.echo(f"  axles at x = {w['w3']:.3f}, {w['w2']:.3f}, {w['w1']:.3f} m"
               + (f"; every design in {out}" if out else "")
               + (f"; robot file {write}" if write else ""))


def _family_table(controller: str, values: list[dict[str, Any]]) -> str:
    """Outcomes of a family scan as a rise x run table ("top" where climbed on enough seeds,
    else the seeds' tops as k/n, or the outcome of a single seed)."""
    rises = sorted({c["rise"] for c in values})
    runs = sorted({c["run"] for c in values})
    got = {(c["rise"], c["run"]): "top" if c["climbed"] else
           (f"{c['tops']}/{c['seeds']}" if c["seeds"] > 1 else c["outcomes"][0])
           for c in values}
    lines = [f"{controller}: rise [mm] \\ run [mm]" + "".join(f"{w * 1e3:>8.0f}" for w in runs)]
    for h in rises:
        lines.append(f"{h * 1e3:>{len(lines[0]) - 8 * len(runs)}.0f}"
                     + "".join(f"{got.get((h, w), '-'):>8}" for w in runs))
    return "\n".join(lines)


@design.command("reach", short_help="Tallest riser climbed, or lowest friction climbed.")
@_robot_options
@click.option("--controller", "controllers", type=click.Choice(STAIRS_CONTROLLERS),
              multiple=True, help="Controller layout(s) to scan (repeatable; default: all).")
@click.option("--scan", type=click.Choice(("riser", "friction", "family")), default="riser",
              show_default=True,
              help="riser: the stairs' flight at every rise 40-200 mm (10 mm apart) at the "
                   "friction; friction: the stairs at mu_s 0.5-1.0 (mu_k = mu_s - 0.2); "
                   "family: every stairs of the building family (rise x run) at the friction.")
@click.option("--seeds", "n_seeds", type=click.IntRange(1, 100), default=1, show_default=True,
              help="Jitter seeds (0..N-1) per value: a value counts as climbed when it reaches "
                   "the top on --min-tops of them.")
@click.option("--jitter", "jitter_ms", type=click.FloatRange(0.0, 9.0), default=None,
              help="SYNC sample jitter bound [ms] of every climb, as sim stairs --jitter "
                   "(default: 1 with --seeds > 1, else 0).")
@click.option("--min-tops", type=click.IntRange(1, 100), default=None,
              help="Seeds that must reach the top for a value to count (default: ceil(0.8 x "
                   "seeds): 4 of 5).")
@click.option("--params", "params_file", type=TOML_FILE, default=None,
              help="TOML with [velocity] and/or [traction] tables (sim stairs --params), e.g. "
                   "the tuned gains sim_wheel/stickslip_sim/stairs/data/baseline.toml.")
@click.option("--tuned", "tuned_path", type=TOML_FILE, default=None,
              help="A tuned file (design suite-tune, data/tuned.toml): the velocity layout "
                   "runs its velocity contender's per-wheel PIDs.")
@click.option("--workers", type=click.IntRange(1, 256), default=1, show_default=True,
              help="Processes the climbs run on (the same climbs and results as in one).")
@force_option
@out_path_option("Write every climb as JSON.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@domain_errors
def design_reach(controllers: tuple[str, ...], scan: str, n_seeds: int,
                 jitter_ms: float | None, min_tops: int | None, params_file: Path | None,
                 tuned_path: Path | None, workers: int, out: Path | None, as_json: bool,
                 **kw: Any) -> None:
    """What a robot climbs, by full lockstep climbs (the shipped controllers unless --params
    or --tuned): the tallest riser of a flight like the stairs' at the friction, or the
    lowest friction pair at which it climbs the stairs; over --seeds jitter seeds."""
    import json
    from contextlib import nullcontext

    from stickslip_sim.stairs import reach
    from stickslip_sim.stairs.catalog import family
    from stickslip_sim.stairs.compare import make_executor

    scn = build_scenario(**kw)
    jitter = (jitter_ms if jitter_ms is not None else (1.0 if n_seeds > 1 else 0.0)) * 1e-3
    if n_seeds > 1 and jitter == 0.0:
        raise click.BadParameter("must be above 0 with --seeds > 1 (the seeds would climb "
                                 "alike)", param_hint="'--jitter'")
    if not jitter < scn.period:
        raise click.BadParameter(f"must be below the controller period "
                                 f"({scn.period * 1e3:g} ms), got {jitter * 1e3:g}",
                                 param_hint="'--jitter'")
    need = min_tops if min_tops is not None else reach.default_min_tops(n_seeds)
    if need > n_seeds:
        raise click.BadParameter(f"must be at most --seeds ({n_seeds}), got {need}",
                                 param_hint="'--min-tops'")
    pid = traction = None
    gains: dict[str, Any] = {"velocity": "shipped"}
    if params_file is not None:
        from stickslip_fw.config import default_config

        robot = default_config()
        tp, pp = _load_params(Path(params_file), robot.traction, robot.velocity)
        pid, traction = pp, tp
        gains["velocity"] = "params"
        gains["params"] = {"file": str(params_file), "kp": pp.kp, "ki": pp.ki, "kd": pp.kd}
    wheel_pids: tuple[Any, ...] = ()
    if tuned_path is not None:
        from stickslip_sim.stairs.generalize import load_tuned

        try:
            vel = [c for c in load_tuned(tuned_path).values() if c.layout == "velocity"]
        except ValueError as exc:
            raise click.ClickException(str(exc).splitlines()[0]) from None
        if not vel:
            raise click.ClickException(f"{tuned_path}: no contender of layout velocity")
        wheel_pids = vel[0].wheel_pids
        gains["velocity"] = "tuned"
        gains["tuned"] = {"file": str(tuned_path), "contender": vel[0].name,
                          "wheel_pids": [{"kp": p.kp, "ki": p.ki} for p in wheel_pids]}
    ctrls = controllers or STAIRS_CONTROLLERS
    prog = Progress(f"design reach {scan} [climbs]")
    fam = family("building") if scan == "family" else []
    n_each = {"riser": len(reach.RISES), "friction": len(reach.FRICTION_PAIRS),
              "family": len(fam)}[scan] * n_seeds
    done = [0]

    def tick(_c: dict[str, Any]) -> None:
        done[0] += 1
        prog(done[0], n_each * len(ctrls))

    seeds = tuple(range(n_seeds))
    result: dict[str, Any] = {"scan": scan, "scenario": _scenario_info(scn, kw.get("stairs_file")),
                              "seeds": list(seeds), "jitter": jitter, "min_tops": need,
                              "gains": gains, "controllers": {}}
    t0 = time.perf_counter()
    with (make_executor("process", workers) if workers > 1 else nullcontext()) as ex:
        for c in ctrls:
            opt: dict[str, Any] = {"max_time": scn.max_time, "on_climb": tick, "seeds": seeds,
                                   "jitter": jitter, "min_tops": need, "executor": ex,
                                   "pid": pid, "traction": traction,
                                   "wheel_pids": wheel_pids if c == "velocity" else ()}
            if scan == "riser":
                r = reach.tallest_riser(scn.geometry, scn.stairs, scn.friction, c, **opt)
            elif scan == "family":
                r = reach.family_grid(scn.geometry, fam, scn.friction, c, **opt)
            else:
                r = reach.lowest_friction(scn.geometry, scn.stairs, c, **opt)
            result["controllers"][c] = {"best": r.best, "values": r.values, "climbs": r.climbs}
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    result["workers"] = workers
    if out is not None:
        out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    if as_json:
        echo_json(result)
        return
    for c, r in result["controllers"].items():
        if scan == "riser":
            best = f"{r['best'] * 1e3:.0f} mm" if r["best"] is not None else "none"
            tops = [f"{x['rise'] * 1e3:.0f}" + (f" ({x['tops']}/{x['seeds']})"
                                                 if n_seeds > 1 else "")
                    for x in r["values"] if x["tops"]]
            click.echo(f"{c:<13} tallest riser climbed: {best} (top at: "
                       f"{', '.join(tops) or '-'} mm)")
        elif scan == "family":
            click.echo(_family_table(c, r["values"]))
        else:
            best = (f"mu_s {r['best'][0]:g} / mu_k {r['best'][1]:g}" if r["best"] is not None
                    else "none")
            fr = ", ".join(f"{x['mu_s']:g}/{x['mu_k']:g} {x['tops']}/{x['seeds']}"
                           for x in r["values"])
            click.echo(f"{c:<13} lowest friction climbed: {best} (top: {fr})")
