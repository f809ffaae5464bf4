"""``stickslip soak``: a long run of daemon + emulator + logger beside a bare reference loop."""

from __future__ import annotations

import tempfile
from pathlib import Path

import click

from stickslip_cli.common import Progress, domain_errors, echo_json
from stickslip_cli.inputs import TOML_FILE, run_seconds, wait_seconds

__all__ = ["COMMANDS", "soak"]


@click.command("soak", short_help="Long run of daemon and emulator beside a reference loop.")
@click.option("--duration", type=run_seconds(5.0, min_open=False), default=600.0, show_default=True,
              help="Seconds the daemon runs.")
@click.option("--config", "config_path", type=TOML_FILE, default=None,
              help="Robot config for daemon, emulator and the reference loop.")
@click.option("--no-rt", is_flag=True, help="Without the [rt] settings (daemon and reference).")
@click.option("--load", type=click.IntRange(0, 16), default=0, show_default=True,
              help="CPU hog processes to add during the run.")
@click.option("--warmup", type=wait_seconds(min_open=False), default=30.0, show_default=True,
              help="Seconds after which RSS is taken as the baseline.")
@click.option("--isolate/--share-cpu", default=True, show_default=True,
              help="With RT settings, keep the emulator and logger off the daemon's CPUs "
                   "(the daemon's CPU then holds the daemon and the reference loop only).")
@click.option("--keep", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Keep the bus log, summaries and stderr in this folder.")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the report JSON to this file (atomic; refuses to overwrite).")
@domain_errors
def soak(duration: float, config_path: Path | None, no_rt: bool, load: int, warmup: float,
         isolate: bool, keep: Path | None, out: Path | None) -> None:
    """Daemon + emulator + logger for --duration seconds, and a bare reference loop.

    Reports RSS per process (after warm-up and at the end), overruns and lateness percentiles
    per minute, frames sent against frames logged, kernel receive drops, drive watchdog trips
    (and whether the machine or the controller caused them), and the daemon's p99.9 and
    maximum lateness as ratios to the reference loop of the same run (same RT settings).
    Exit 1 if a frame was lost, a drop or a controller-caused watchdog trip happened, or RSS
    grew by 1 MB or more after warm-up.
    """
    import json

    from stickslip_fw.runtime.files import check_target, write_atomic
    from stickslip_sim.harness.launch import choose_transport, ensure_transport
    from stickslip_sim.harness.soak import soak as run

    if out is not None:
        check_target(out)
    t = choose_transport("auto")
    if t.interface == "lockstep":
        raise click.ClickException(f"soak needs a cross-process bus: {t.reason}")
    ensure_transport(t)
    with tempfile.TemporaryDirectory(prefix="stickslip-soak-") as tmp:
        wd = keep if keep is not None else Path(tmp)
        bar = Progress("soak", unit="s", decimals=0)
        res = run(t, duration, wd, config=config_path, rt=not no_rt, load=load, warmup=warmup,
                  isolate=isolate,
                  progress=lambda el: bar(el, duration))
        bar.close()
    if out is not None:
        write_atomic(out, json.dumps(res, indent=2) + "\n")
    echo_json(res)
    bad = []
    if res["frames"]["lost"] != 0:
        bad.append(f"{res['frames']['lost']} frames lost")
    if res["kernel_receive_drops"]:
        bad.append(f"{res['kernel_receive_drops']} kernel receive drops")
    if res["watchdog_trips"]["caused_by_controller"]:
        bad.append(f"{res['watchdog_trips']['caused_by_controller']} watchdog trips caused by "
                   "the controller")
    growth = [v["growth_kb"] for v in res["rss"].values() if v["growth_kb"] is not None]
    if any(g >= 1024 for g in growth):
        bad.append("RSS grew by >= 1 MB after warm-up")
    if bad:
        raise click.ClickException("; ".join(bad))


COMMANDS: list[click.Command] = [soak]
