"""The ``--executor`` / ``--workers`` options of the batch commands (compare stairs, design
baseline, design suite-tune): where independent climbs run."""

from __future__ import annotations

from typing import Any

import click

EXECUTOR_HELP = ("Where the climbs run: process (a process pool, all cores or --workers), "
                 "serial (this process), or dask://HOST:PORT (a Dask distributed scheduler; "
                 "needs the 'distributed' package: pip install 'stickslip[dask]', and "
                 "stickslip on the workers; --workers does not apply).")


def executor_option(fn: Any) -> Any:
    """Add ``--executor`` (``executor_spec``) and ``--workers`` to a click command."""
    fn = click.option("--workers", type=click.IntRange(1, 1024), default=None,
                      help="Processes of the process pool (default: all cores).")(fn)
    return click.option("--executor", "executor_spec", default="process", show_default=True,
                        help=EXECUTOR_HELP)(fn)


def check_executor(spec: str) -> None:
    """A usage error (exit 2, one line) unless ``spec`` is process, serial or dask://HOST:PORT."""
    if spec in ("process", "serial"):
        return
    if not spec.startswith("dask://") or ":" not in spec[len("dask://"):]:
        raise click.BadParameter(f"must be process, serial or dask://HOST:PORT, got {spec!r}",
                                 param_hint="'--executor'")
