"""The scenario suite (issue 16): ``stickslip design suite-generate``, ``design suite-tune``
and the suite runs of ``compare stairs --suite`` / ``--scenario`` (see
:mod:`stickslip_sim.stairs.suite` and :mod:`stickslip_sim.stairs.generalize`)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import click

from stickslip_cli.cmd_stairs import design
from stickslip_cli.common import Progress, domain_errors, echo_json, force_option, out_path_option
from stickslip_cli.execopts import check_executor, executor_option
from stickslip_cli.inputs import TOML_FILE

#: the shipped tuned contenders (design suite-tune --write)
TUNED_FILE = "tuned.toml"


def _tuned_path(path: Path | None) -> Path:
    from stickslip_sim.stairs.geometry import DATA

    return path if path is not None else DATA / TUNED_FILE


@design.command("suite-generate", short_help="Write a scenario suite (training / held-out).")
@click.option("--seed", type=click.IntRange(0, 2**31 - 1), default=2026, show_default=True,
              help="The generator's seed (the shipped suite's).")
@click.option("--training", type=click.IntRange(2, 1000), default=8, show_default=True,
              help="Training scenarios (the reference and building cases among them).")
@click.option("--held-out", "held_out", type=click.IntRange(1, 1000), default=16,
              show_default=True, help="Held-out scenarios.")
@click.option("--seeds", type=click.IntRange(1, 1000), default=5, show_default=True,
              help="Perturbation seeds per scenario.")
@out_path_option("The suite file to write (TOML).", required=True)
@force_option
@domain_errors
def suite_generate(seed: int, training: int, held_out: int, seeds: int, out: Path) -> None:
    """Draw a suite of stairs scenarios (today's robot: risers 30-70 mm, runs 280-320 mm,
    friction 0.6/0.4-1.0/0.8; the building robot: risers 120-160 mm, runs 280-300 mm, 1.0/0.8;
    2-3 steps; payload 0-8 kg, speed 30-100 mm/s, wheel J 0.02-0.12,
    contact damping 1-20 N s/mm, SYNC jitter 0-2 ms, start offsets up to 20 mm) with a
    fixed split into training and held-out. The shipped suite is seed 2026's."""
    from stickslip_sim.stairs.suite import generate, write_suite

    out = Path(out)
    sc = generate(seed, training, held_out, seeds)
    write_suite(out, sc, name=f"generated-{seed}", generator_seed=seed,
                description=f"stickslip design suite-generate --seed {seed} --training "
                            f"{training} --held-out {held_out} --seeds {seeds}")
    click.echo(f"wrote {out}: {training} training and {held_out} held-out scenarios, "
               f"{seeds} seeds each")


@design.command("suite-tune", short_help="Tune the PID and traction control on the training set.")
@click.option("--suite-file", type=TOML_FILE,
              default=None, help="Suite file (default: the shipped data/suite.toml).")
@click.option("--family", "families", multiple=True,
              type=click.Choice(["velocity_pid", "traction_selfcal", "traction_governed"]),
              help="Contender families to tune, in this order (repeatable; default: "
                   "velocity_pid and traction_selfcal). A traction family tuned after "
                   "velocity_pid runs the front wheel on its tuned front gains.")
@click.option("--budget", type=click.IntRange(1, 10**6), default=320, show_default=True,
              help="Climbs per family (the same for each: an evaluation costs one climb per "
                   "training scenario).")
@click.option("--seed", type=click.IntRange(0, 2**31 - 1), default=1, show_default=True,
              help="CMA-ES seed.")
@out_path_option("Write the tuned contenders (TOML; compare stairs --tuned).", name="--write",
                 dest="write_path")
@out_path_option("Write every evaluation (JSON lines).")
@force_option
@executor_option
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@domain_errors
def suite_tune(suite_file: Path | None, families: tuple[str, ...], budget: int, seed: int,
               write_path: Path | None, out: Path | None, executor_spec: str,
               workers: int | None, as_json: bool) -> None:
    """Tune each contender family on the training scenarios only (seed 0 of each) with the
    same optimizer (CMA-ES) and the same number of climbs; the cost is the mean over the
    scenarios of (slip / slip_ref + work / work_ref) / 2 against the shipped tuned PID's
    climb, 4 for a climb that does not reach the top."""
    from stickslip_sim.stairs.compare import make_executor, run_many
    from stickslip_sim.stairs.generalize import (
        DEFAULT_FAMILIES,
        FAMILIES,
        pid_contender,
        tune,
        tuned_toml,
        with_front,
    )
    from stickslip_sim.stairs.suite import load_suite

    check_executor(executor_spec)
    for p, hint in ((write_path, "--write"), (out, "--out")):
        if p is not None and not p.parent.exists():
            raise click.BadParameter(f"folder {p.parent} does not exist", param_hint=f"'{hint}'")
    train = load_suite(suite_file, "training")
    fams = [FAMILIES[f] for f in (families or DEFAULT_FAMILIES)]
    t0 = time.perf_counter()
    lines: list[str] = []
    with make_executor(executor_spec, workers) as ex:
        ref_c = pid_contender("reference_pid", [(0.74, 3.0)] * 3)
        refs = run_many([ref_c.spec(sc, 0) for sc in train], ex,
                        Progress("suite-tune: reference climbs"))
        results: list[Any] = []
        for fam in fams:
            pid = next((r for r in results if r.family == "velocity_pid"), None)
            if pid is not None and fam.kind != "velocity_pid":
                fp = pid.best.wheel_pids[0]
                fam = with_front(fam, (fp.kp, fp.ki))  # the tuned PID's front wheel

            def on_eval(ev: dict[str, Any], kind: str = fam.kind) -> None:
                lines.append(json.dumps({"family": kind, **ev}))

            results.append(tune(fam, train, refs, budget, seed, ex, on_eval=on_eval,
                                progress=Progress(f"suite-tune {fam.kind} [climbs]")))
    wall = time.perf_counter() - t0
    header = (f"Contenders tuned on the training scenarios of the suite "
              f"({', '.join(s.name for s in train)}), seed 0 each, by\n"
              f"`stickslip design suite-tune --budget {budget} --seed {seed}` (CMA-ES, "
              f"{wall:.0f} s wall). The held-out scenarios were not used.")
    if write_path is not None:
        from stickslip_fw.runtime.files import write_atomic

        write_atomic(write_path, tuned_toml(results, header), force=True)
    if out is not None:
        from stickslip_fw.runtime.files import write_atomic

        write_atomic(out, "\n".join(lines) + "\n", force=True)
    res = {"training": [s.name for s in train], "budget": budget, "seed": seed,
           "wall_s": round(wall, 1), "results": [r.as_dict() for r in results],
           "written": str(write_path) if write_path else None}
    if as_json:
        echo_json(res)
        return
    for r in results:
        click.echo(f"{r.family}: cost {r.cost:.4f} ({r.climbs} climbs) at "
                   + ", ".join(f"{k} {v:g}" for k, v in r.values.items()))
    click.echo(f"{wall:.1f} s wall" + (f"; written to {write_path}" if write_path else ""))


def run_suite_cli(suite: str | None, suite_file: Path | None, scenario: Path | None,
                  tuned: Path | None, traction: str | None, seeds: int | None, pid_upper: int,
                  out_dir: Path | None, executor_spec: str, workers: int | None,
                  as_json: bool) -> None:
    """``compare stairs --suite`` / ``--scenario``: the tuned traction contender against the
    tuned per-wheel PID over the scenarios' seeds; the report (JSON, Markdown, heat map)."""
    from stickslip_sim.stairs.compare import make_executor
    from stickslip_sim.stairs.generalize import load_tuned, run_suite, suite_markdown
    from stickslip_sim.stairs.suite import load_scenario, load_suite

    if scenario is not None:
        scs = [load_scenario(scenario)]
        label = scenario.name
    else:
        scs = load_suite(suite_file, None if suite == "all" else suite)
        label = f"{suite} of {suite_file or 'the shipped suite'}"
    tp = _tuned_path(tuned)
    contenders = load_tuned(tp)
    if "velocity_pid" not in contenders:
        raise click.ClickException(f"{tp}: needs [contender.velocity_pid]")
    names = [n for n, c in contenders.items() if c.layout != "velocity"]
    if traction is None and not names:
        raise click.ClickException(f"{tp}: has no traction contender")
    tname = traction if traction is not None else names[0]
    if tname not in names:
        raise click.BadParameter(f"must be one of {', '.join(names)} (in {tp}), got {tname!r}",
                                 param_hint="'--traction'")
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with make_executor(executor_spec, workers) as ex:
        rep = run_suite(scs, contenders["velocity_pid"], contenders[tname], ex,
                        seeds=seeds, pid_upper_budget=pid_upper,
                        progress=Progress("compare stairs --suite [climbs]"))
    rep = {"suite": label, **rep, "wall_s": round(time.perf_counter() - t0, 1)}
    if out_dir is not None:
        from stickslip_fw.runtime.files import write_atomic
        from stickslip_sim.figures.suite import plot_suite_heatmap

        write_atomic(out_dir / "report.json", json.dumps(rep, indent=2) + "\n", force=True)
        write_atomic(out_dir / "report.md", suite_markdown(rep), force=True)
        plot_suite_heatmap(rep, out_dir / "heatmap.png")
    if as_json:
        echo_json(rep)
        return
    click.echo(suite_markdown(rep), nl=False)
    click.echo(f"{rep['wall_s']:.1f} s wall" + (f"; report in {out_dir}" if out_dir else ""))


COMMANDS: list[Any] = []
