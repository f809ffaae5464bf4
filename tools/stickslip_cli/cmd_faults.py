"""``stickslip faults``: the fault matrix (table or JSON); non-zero exit if any row fails."""

from __future__ import annotations

import json
import logging
import tempfile
from pathlib import Path
from typing import Any

import click
from stickslip_fw.profiles.registry import DEFAULT_PROFILE, PROFILES

from stickslip_cli.common import Progress, domain_errors

__all__ = ["COMMANDS", "faults"]


def _fig(f: dict[str, Any], key: str, unit: str = "") -> str:
    v = f.get(key)
    return "-" if v is None else f"{v:g}{unit}" if isinstance(v, float) else f"{v}{unit}"


def render_table(results: list[dict[str, Any]]) -> str:
    """The matrix as a Markdown table (fault, path, expected, observed, result, figures)."""
    lines = ["| fault | path | expected | observed | result | detect [ticks] | safe [ticks] "
             "| recovery step [Nm] | slip during [m] | watchdog trips | frames lost |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    def cell(v: Any) -> str:
        return str(v).replace("|", "\\|")  # a Markdown table cell

    for r in results:
        f = r.get("figures", {})
        res = "SKIP" if r.get("skipped") else "PASS" if r["pass"] else "FAIL"
        lines.append(f"| {cell(r['fault'])} | {r['path']} | {cell(r['expected'])} | "
                     f"{cell(r['observed'])} | "
                     f"{res} | {_fig(f, 'ticks_to_detect')} | {_fig(f, 'ticks_to_safe')} | "
                     f"{_fig(f, 'max_torque_step_recovery')} | {_fig(f, 'slip_during_fault_m')} "
                     f"| {_fig(f, 'watchdog_trips')} | {_fig(f, 'frames_lost')} |")
    n_fail = sum(1 for r in results if not r["pass"] and not r.get("skipped"))
    n_skip = sum(1 for r in results if r.get("skipped"))
    lines.append("")
    lines.append(f"{len(results)} rows: {len(results) - n_fail - n_skip} pass, {n_fail} fail, "
                 f"{n_skip} skipped")
    return "\n".join(lines)


def render_list(listed: list[dict[str, str]]) -> str:
    """The rows without results, as a Markdown table (fault, path, expected)."""
    def cell(v: Any) -> str:
        return str(v).replace("|", "\\|")

    lines = ["| # | fault | path | expected |", "|---|---|---|---|"]
    lines += [f"| {i} | {cell(r['fault'])} | {r['path']} | {cell(r['expected'])} |"
              for i, r in enumerate(listed, 1)]
    lines += ["", f"{len(listed)} rows (not run; run them without --list)"]
    return "\n".join(lines)


@click.command("faults", short_help="Run (or --list) the fault matrix; exit 1 if a row fails.")
@click.option("--json", "as_json", is_flag=True, help="Print the results as JSON.")
@click.option("--scale", type=click.FloatRange(min=0.1, max=10.0), default=1.0,
              show_default=True, help="Duration scale of every row (the tests use 0.6).")
@click.option("--only", default=None, help="Run only the rows whose name contains this.")
@click.option("--no-processes", is_flag=True,
              help="Skip the rows that start real processes (SIGKILL/restart, SIGSTOP).")
@click.option("--list", "list_only", is_flag=True,
              help="List the rows (fault, path, what must happen) without running them; "
                   "with --only and --no-processes, the rows those would run.")
@click.option("--profile", type=click.Choice(PROFILES), default=DEFAULT_PROFILE,
              show_default=True,
              help="The drive profile whose rows run: native (the 41 rows) or cia402 (the 27 "
                   "rows of issues 17 and 24 against emulated CiA 402 drives).")
@click.option("--workdir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder for the rows' files (default: a temporary folder).")
@domain_errors
def faults(as_json: bool, scale: float, only: str | None, no_processes: bool,
           list_only: bool, profile: str, workdir: Path | None) -> None:
    """Run the fault matrix: every fault on the feedback, command and SYNC paths and in
    combination, drive, process, tuning, config and disk faults.

    Each row: the fault, the expected behaviour, the observed behaviour, pass/fail, and the
    figures (ticks to detect, ticks to the safe state, largest torque step on recovery, slip
    during the fault, drive watchdog trips, frames lost from the log). Exit status 1 if any
    row fails. Runs are seeded: the same command gives the same table. --list prints the
    rows (fault, path, expected) without running them.
    """
    from stickslip_sim.harness.faults import matrix as fm

    if list_only:
        listed = fm.list_rows(workdir or Path(tempfile.gettempdir()), only,
                              process_rows=not no_processes, profile=profile)
        if not listed:
            raise click.ClickException(f"no row matches {only!r}")
        click.echo(json.dumps(listed, indent=2) if as_json else render_list(listed))
        return
    fw_log = logging.getLogger("stickslip_fw")
    level = fw_log.level
    fw_log.setLevel(logging.CRITICAL)  # the rows provoke thousands of (expected) warnings
    try:
        with tempfile.TemporaryDirectory(prefix="stickslip-faults-") as tmp:
            wd = workdir if workdir is not None else Path(tmp)
            wd.mkdir(parents=True, exist_ok=True)
            results = fm.run_matrix(wd, scale, only=only, process_rows=not no_processes,
                                    progress=Progress("fault matrix [rows]"), profile=profile)
    finally:
        fw_log.setLevel(level)
    if as_json:
        click.echo(json.dumps(results, indent=2, default=str))
    else:
        click.echo(render_table(results))
    if not results:
        raise click.ClickException(f"no row matches {only!r}")
    if any(not r["pass"] and not r.get("skipped") for r in results):
        raise SystemExit(1)


COMMANDS: list[click.Command] = [faults]
