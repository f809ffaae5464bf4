"""The one bounded, typed loader of every TOML input (config, robot, stairs, suite, scenario,
tuned contenders, baseline, parameters).

:func:`read_toml` reads through :func:`stickslip_fw.config.read_config_text` (a regular file,
never a FIFO or a device, at most ``MAX_CONFIG_BYTES``, opened without blocking and checked on
the descriptor it reads, UTF-8), parses it with ``tomllib`` and raises the caller's error class
with one line naming the file. The typed getters (:func:`table`, :func:`number`, :func:`text`,
:func:`numbers`) name the file and the key of a value of the wrong type: ``tuned.toml:
[contender.x] values.kp: must be a number, got 'a'``. So no input can raise a traceback
(MemoryError, TypeError, AttributeError) in the code that reads it.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["number", "numbers", "read_toml", "table", "text"]


def read_toml(path: str | Path, error: type[Exception] = ValueError) -> dict[str, Any]:
    """The TOML document of ``path``; ``error`` (one line naming the file) if it cannot be
    read (not a regular file, too large, not UTF-8) or is not valid TOML."""
    from stickslip_fw.config import ConfigError, read_config_text

    p = Path(path)
    try:
        src = read_config_text(p)
    except ConfigError as exc:
        raise error(str(exc)) from None
    try:
        return tomllib.loads(src)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{p}: not valid TOML: {exc}") from None


def _kind(v: Any) -> str:
    r = repr(v)
    return r if len(r) <= 40 else r[:37] + "..."


def table(v: Any, where: str, error: type[Exception] = ValueError) -> dict[str, Any]:
    """``v`` if it is a TOML table, else ``error`` naming ``where`` (file and key)."""
    if not isinstance(v, Mapping):
        raise error(f"{where}: must be a table, got {_kind(v)}")
    return dict(v)


def number(v: Any, where: str, error: type[Exception] = ValueError, *,
           positive: bool = False) -> float:
    """``v`` as a finite float if it is a TOML integer or float (not a boolean), else
    ``error`` naming ``where``; ``positive``: > 0 too."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise error(f"{where}: must be a number, got {_kind(v)}")
    f = float(v)
    if not math.isfinite(f):
        raise error(f"{where}: must be a finite number, got {_kind(v)}")
    if positive and not f > 0:
        raise error(f"{where}: must be > 0, got {_kind(v)}")
    return f


def numbers(v: Any, n: int, where: str, error: type[Exception] = ValueError, *,
            positive: bool = False) -> list[float]:
    """``v`` as a list of ``n`` numbers (:func:`number` each), else ``error``."""
    if not isinstance(v, list) or len(v) != n:
        raise error(f"{where}: must be a list of {n} numbers, got {_kind(v)}")
    return [number(x, f"{where}[{i}]", error, positive=positive) for i, x in enumerate(v)]


def text(v: Any, where: str, error: type[Exception] = ValueError) -> str:
    """``v`` if it is a TOML string, else ``error`` naming ``where``."""
    if not isinstance(v, str):
        raise error(f"{where}: must be a string, got {_kind(v)}")
    return v
