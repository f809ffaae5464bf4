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
from typing import Any, TypeVar, overload

import click

F = TypeVar("F", bound=Callable[..., Any])


@dataclass
class Ctx:
    """Shared state through ``ctx.obj``."""

    dbc: Path | None = None
    verbose: int = 0
    #: root --progress/--no-progress (STICKSLIP_PROGRESS); None = on a terminal only
    progress: bool | None = None


def progress_wanted() -> bool:
    """Progress bars on stderr: as the root ``--progress/--no-progress`` says, else when
    stderr is a terminal."""
    ctx = click.get_current_context(silent=True)
    obj = ctx.find_object(Ctx) if ctx is not None else None
    if obj is not None and obj.progress is not None:
        return obj.progress
    return sys.stderr.isatty()


def adapter_from(ctx: click.Context) -> Any:
    """The CanAdapter for the root's ``--dbc`` (or the shipped DBC): the one place the CLI
    builds it."""
    from stickslip_fw.wire.codec import Codec
    from stickslip_fw.wire.frames import CanAdapter

    obj = ctx.find_object(Ctx)
    return CanAdapter(Codec(obj.dbc if obj is not None else None))


def domain_errors(fn: F) -> F:
    """Turn the libraries' validation errors into one-line click errors (exit 1)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from stickslip_fw.core.params import ParameterError
        from stickslip_fw.profiles.base import BootError
        from stickslip_fw.wire.codec import CodecError

        try:
            return fn(*args, **kwargs)
        except BrokenPipeError:
            quiet_broken_pipe()
        except (ParameterError, CodecError, ValueError, OSError, BootError) as exc:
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
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)


def echo_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout."""
    click.echo(json.dumps(obj, indent=2, sort_keys=False))


#: Image formats of the figures, by suffix.
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")


#: ``ctx.meta`` key of the command's ``--force`` (set by :func:`force_option`, eager)
FORCE_KEY = "stickslip.force"


_FORCE_HELP = "Replace an existing output file (never through a symlink)."


@overload
def force_option(fn: F) -> F: ...


@overload
def force_option(*, expose: bool = False, help_text: str = _FORCE_HELP) -> Callable[[F], F]: ...


def force_option(fn: F | None = None, *, expose: bool = False,
                 help_text: str = _FORCE_HELP) -> Any:
    """The shared ``--force`` of every command with an output (:func:`out_path_option`).

    Eager, so it is known before any output option is checked, whatever the order on the
    command line; its value goes to ``ctx.meta[FORCE_KEY]`` and, with ``expose``, to the
    command's ``force`` argument too. ``@force_option`` or ``@force_option(expose=True)``.
    """

    def remember(ctx: click.Context, param: click.Parameter, value: bool) -> bool:
        ctx.meta[FORCE_KEY] = bool(value)
        return bool(value)

    def deco(f: F) -> F:
        return click.option("--force", is_flag=True, is_eager=True, expose_value=expose,
                            callback=remember, help=help_text)(f)

    return deco(fn) if fn is not None else deco


def check_output(ctx: click.Context, name: str, p: Path) -> None:
    """Refuse an output that is a symlink or an existing file without the command's
    ``--force`` (one line naming the option, exit 1, as :func:`stickslip_fw.runtime.files.
    check_target` says it), or a folder (a usage error). Before any work is done."""
    import os

    if p.is_symlink():
        raise click.ClickException(f"Invalid value for {name}: {p} is a symlink; refusing to "
                                   "follow it (name the real file)")
    if p.is_dir():
        raise click.BadParameter(f"{p} is a folder", ctx=ctx, param_hint=name)
    if os.path.lexists(p) and not ctx.meta.get(FORCE_KEY, False):
        has_force = any(q.name == "force" or "--force" in getattr(q, "opts", ())
                        for q in ctx.command.params)
        raise click.ClickException(f"Invalid value for {name}: {p} exists; refusing to "
                                   "overwrite it "
                                   + ("(use --force)" if has_force else "(remove it first)"))


def out_path_option(help_text: str, **kw: Any) -> Callable[[F], F]:
    """An output-file option whose parent folder must exist and which refuses an existing
    file unless the command's ``--force`` (:func:`force_option`) is given, a symlink always
    (checked before any work).

    ``callback_format=True``: a figure; its suffix must be one of :data:`FIGURE_SUFFIXES`.
    ``dest``: the command's argument name, if not the option's.
    """
    figure = kw.pop("callback_format", False)

    def check(ctx: click.Context, param: click.Parameter, value: str | None) -> Path | None:
        if value is None:
            return None
        p = Path(value)
        if not p.parent.exists():
            raise click.BadParameter(f"folder {p.parent} does not exist")
        if figure and p.suffix.lower() not in FIGURE_SUFFIXES:
            raise click.BadParameter(f"{p.name}: name it {', '.join(FIGURE_SUFFIXES)} "
                                     "(the format comes from the suffix)")
        check_output(ctx, param.get_error_hint(ctx), p)
        return p

    decls = [kw.pop("name", "--out")]
    if "dest" in kw:  # the argument's name, if not the option's
        decls.append(kw.pop("dest"))
    return click.option(*decls, type=click.Path(dir_okay=False), callback=check,
                        default=None, help=help_text, **kw)


class Progress:
    """A progress bar on stderr through tqdm (see :func:`progress_wanted` for when).

    ``progress(done, total)`` is the call every long command makes (a callback of the
    libraries); ``done`` is clamped to ``total`` so the bar never overruns ("2.5/2 s"), and the
    bar is closed when ``done`` reaches ``total`` (or by :meth:`close`). A call with
    ``done == 0`` after that starts the next round in a new bar ("label, round 2"): a search
    that runs batch after batch. ``total=None``: no known end, a counter. ``unit``: shown
    after the numbers (e.g. "s"); with a unit the numbers are printed with ``decimals``
    decimals (float progress such as seconds).
    """

    def __init__(self, label: str, enabled: bool | None = None, *, unit: str = "",
                 decimals: int = 1) -> None:
        self.label = label
        self.enabled = progress_wanted() if enabled is None else enabled
        self.unit = unit
        self.decimals = decimals
        self._bar: Any = None
        self._closed = False
        self._round = 1

    def _make(self, total: float | None) -> Any:
        from tqdm import tqdm

        if self.unit:
            d = self.decimals
            nums = f"{{n:.{d}f}}/{{total:.{d}f}} {self.unit}" if total is not None \
                else f"{{n:.{d}f}} {self.unit}"
            fmt = ("{desc}: {percentage:3.0f}%|{bar}| " + nums + " [{elapsed}<{remaining}]"
                   if total is not None else "{desc}: " + nums + " [{elapsed}]")
        else:
            fmt = None
        desc = self.label if self._round == 1 else f"{self.label}, round {self._round}"
        return tqdm(total=total, desc=desc, file=sys.stderr, leave=True,
                    dynamic_ncols=True, bar_format=fmt, mininterval=0.1)

    def __call__(self, done: float, total: float | None) -> None:
        if self._closed and done == 0 and self._bar is not None:  # the next round
            self._bar, self._closed = None, False
            self._round += 1
        if not self.enabled or self._closed:
            return
        if self._bar is None:
            self._bar = self._make(total)
        bar = self._bar
        if total is not None:
            if bar.total != total:
                bar.total = total
            done = min(max(done, 0), total)
        bar.n = done
        bar.refresh()
        if total is not None and done >= total:
            self.close()

    def write(self, text: str) -> None:
        """A line on stderr above the bar (tqdm.write), so the bar is not torn."""
        from tqdm import tqdm

        tqdm.write(text, file=sys.stderr)

    def close(self) -> None:
        """End the bar (idempotent)."""
        if self._bar is not None and not self._closed:
            self._bar.close()
        self._closed = True
