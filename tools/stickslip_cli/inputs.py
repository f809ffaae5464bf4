"""Input checks shared by every command: physical upper bounds of the numeric options and the
one file-input type (a regular file of bounded size, refused in one line without opening it).

Every numeric option takes a ``click.FloatRange``/``IntRange`` from here (or its own, with a
physical upper bound), so a value like ``1e308`` is a usage error (exit 2, one line), never an
OverflowError deep in a timer. Plant and controller parameters (``--mu-s``, ``-J``, ...) are
checked against the ``[emulator]`` plausibility bounds (:func:`plant_value`), the same as in
the config files.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import click

__all__ = [
    "MAX_INPUT_BYTES",
    "MAX_RUN_S",
    "MAX_SIM_S",
    "MAX_WAIT_S",
    "TOML_FILE",
    "FiniteRange",
    "InputFile",
    "input_file",
    "run_seconds",
    "sim_seconds",
    "wait_seconds",
]

#: A TOML input (config, geometry, stairs, parameters) or a DBC larger than this is refused [B].
MAX_INPUT_BYTES = 1 << 20
#: The longest wall-clock run of a loop (run, emulate, log, monitor, soak): 31 days [s].
MAX_RUN_S = 31 * 86400.0
#: The longest simulated time of one simulation (a climb takes seconds): 1 hour [s].
MAX_SIM_S = 3600.0
#: The longest wait for an answer or a settle time (tune, drives): 1 hour [s].
MAX_WAIT_S = 3600.0


class FiniteRange(click.FloatRange):
    """``click.FloatRange`` that also refuses NaN (which compares false with both bounds, so
    a plain FloatRange lets it through) and the infinities."""

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Any:
        import math

        rv = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return super().convert(rv, param, ctx)


def run_seconds(lo: float = 0.0, *, min_open: bool = True) -> click.FloatRange:
    """A wall-clock duration [s] in (lo, MAX_RUN_S], finite."""
    return FiniteRange(lo, MAX_RUN_S, min_open=min_open)


def sim_seconds(lo: float = 0.0, *, min_open: bool = False) -> click.FloatRange:
    """A simulated duration [s] in [lo, MAX_SIM_S], finite."""
    return FiniteRange(lo, MAX_SIM_S, min_open=min_open)


def wait_seconds(lo: float = 0.0, *, min_open: bool = True) -> click.FloatRange:
    """A timeout or settle time [s] in (lo, MAX_WAIT_S], finite."""
    return FiniteRange(lo, MAX_WAIT_S, min_open=min_open)


def plant_value(key: str) -> Any:
    """A click callback: the option's value within ``[emulator] key``'s plausibility bound
    (``stickslip_sim.config.EMULATOR_BOUNDS``); a usage error naming ``key`` otherwise."""

    def check(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
        if value is None:
            return None
        from stickslip_fw.core.limits import BoundError
        from stickslip_sim.config import EMULATOR_BOUNDS

        try:
            EMULATOR_BOUNDS[key].check(key, value)
        except BoundError as exc:
            raise click.BadParameter(f"{key}: {exc.reason}") from None
        return value

    return check


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def input_file(path: str | Path, max_bytes: int | None = MAX_INPUT_BYTES) -> Path:
    """``path`` if it is a regular file of at most ``max_bytes`` (None: any size); ValueError
    (one line) otherwise. Only ``stat``: a FIFO or a device is never opened."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise ValueError(f"{p}: file does not exist") from None
    except OSError as exc:
        raise ValueError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{p}: {_kind(st.st_mode)}, not a regular file; refused unread")
    if max_bytes is not None and st.st_size > max_bytes:
        raise ValueError(f"{p}: {st.st_size} bytes, more than the {max_bytes} bytes this "
                         "input may have")
    return p


class InputFile(click.ParamType[Any]):
    """A file input: a regular file (a FIFO, device or folder is refused without being
    opened) of at most ``max_bytes`` (None: any size, e.g. a bus log); ``-`` if
    ``allow_dash``. Converts to a :class:`~pathlib.Path` (or ``"-"``). A missing file is a
    usage error (exit 2); a file of the wrong kind or size a one-line error (exit 1)."""

    name = "file"

    def __init__(self, max_bytes: int | None = MAX_INPUT_BYTES, *,
                 allow_dash: bool = False) -> None:
        self.max_bytes = max_bytes
        self.allow_dash = allow_dash

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Any:
        if self.allow_dash and value == "-":
            return value
        if not os.path.lexists(value):
            self.fail(f"{value}: file does not exist", param, ctx)  # a usage error (exit 2)
        try:
            return input_file(value, self.max_bytes)
        except ValueError as exc:  # a bad file, as the config loader says it (exit 1)
            hint = param.get_error_hint(ctx) if param is not None and ctx is not None else ""
            msg = f"Invalid value for {hint}: {exc}" if hint else str(exc)
            raise click.ClickException(msg) from None


#: A TOML input (config, geometry, stairs, parameters): at most :data:`MAX_INPUT_BYTES`.
TOML_FILE = InputFile()
