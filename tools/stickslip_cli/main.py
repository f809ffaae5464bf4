"""The ``stickslip`` command line: a thin click shell over the libraries.

One module per command family; each imports its heavy dependencies inside the
command so ``stickslip --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from stickslip_cli.common import Ctx, add_verbose_option, missing_extra, setup_logging
from stickslip_cli.inputs import InputFile


class _Cli(click.Group):
    """The root group: an optional dependency a command lacks is one line, exit 1."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except ImportError as exc:
            hint = missing_extra(exc)
            if hint is None:
                raise
            raise click.ClickException(hint) from None


@click.group(cls=_Cli, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--dbc", type=InputFile(), default=None,
              help="DBC file to use instead of the shipped dbc/stickslip_dbc/stickslip.dbc.")
@click.option("-v", "--verbose", count=True, help="More logging on stderr (-v info, -vv debug).")
@click.option("--progress/--no-progress", default=None, envvar="STICKSLIP_PROGRESS",
              help="Progress bars of long commands on stderr (never on stdout, so --json "
                   "stays clean). Default: on a terminal only.")
@click.version_option(package_name="stickslip")
@click.pass_context
def cli(ctx: click.Context, dbc: Path | None, verbose: int, progress: bool | None) -> None:
    """Stick-slip traction control firmware for a six-wheel robot (Choi et al. 2007).

    Controller, DBC codec, drive emulator, lockstep simulation, and the tools to
    log, decode, monitor, tune, plot and benchmark it.
    """
    setup_logging(verbose)
    ctx.obj = Ctx(dbc=dbc, verbose=verbose, progress=progress)


# Command modules, each exposing COMMANDS (list of click commands/groups).
_COMMAND_MODULES = ("cmd_sim", "cmd_bench", "cmd_run", "cmd_emulate", "cmd_log", "cmd_tune",
                    "cmd_suite",
                    "cmd_demo", "cmd_stairs", "cmd_compare_stairs", "cmd_faults", "cmd_soak",
                    "cmd_replay", "cmd_drives", "cmd_design_selfcal")


def _register() -> None:
    import importlib

    for name in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(f"{__package__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.{name}":
                raise
            continue  # tests/test_cli.py requires every contract command to be present
        for cmd in mod.COMMANDS:
            cli.add_command(cmd)
    for cmd in cli.commands.values():
        add_verbose_option(cmd)


_register()
