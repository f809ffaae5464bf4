"""Shared pieces of the click shell: context object, error translation, options."""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import click

F = TypeVar("F", bound=Callable[..., Any])


@dataclass
class Ctx:
    """Shared state through ``ctx.obj``."""

    dbc: Path | None = None
    verbose: int = 0


def domain_errors(fn: F) -> F:
    """Turn the libraries' validation errors into one-line click errors (exit 1)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from stickslip_fw.core.params import ParameterError
        from stickslip_fw.shell.codec import CodecError

        try:
            return fn(*args, **kwargs)
        except BrokenPipeError:
            quiet_broken_pipe()
        except (ParameterError, CodecError, ValueError, OSError) as exc:
            if isinstance(exc, click.ClickException):
                raise
            raise click.ClickException(str(exc).splitlines()[0] if str(exc) else repr(exc)) from exc

    return wrapper  # type: ignore[return-value]


def quiet_broken_pipe() -> None:
    """The reader of stdout went away (``| head``): exit 0 without a traceback or message.

    stdout is pointed at /dev/null so the interpreter's final flush cannot fail again.
    """
    import os

    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    raise SystemExit(0)


def setup_logging(verbose: int) -> None:
    """Log to stderr; -v info, -vv debug."""
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def echo_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout."""
    click.echo(json.dumps(obj, indent=2, sort_keys=False))


def out_path_option(help_text: str, **kw: Any) -> Callable[[F], F]:
    """An output-file option whose parent folder must exist (checked before any work)."""

    def check(ctx: click.Context, param: click.Parameter, value: str | None) -> Path | None:
        if value is None:
            return None
        p = Path(value)
        if not p.parent.exists():
            raise click.BadParameter(f"folder {p.parent} does not exist")
        if p.is_dir():
            raise click.BadParameter(f"{p} is a folder")
        return p

    return click.option(kw.pop("name", "--out"), type=click.Path(dir_okay=False), callback=check,
                        default=None, help=help_text, **kw)


class Progress:
    """A one-line progress display on stderr (only on a terminal unless forced)."""

    def __init__(self, label: str, enabled: bool | None = None) -> None:
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = -1

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        pct = int(100 * done / max(total, 1))
        if pct != self._last:
            self._last = pct
            click.echo(f"\r{self.label}: {pct:3d}% ({done}/{total})", err=True, nl=done >= total)
