"""The one finite-number check of every entry (parameters, config, geometry, friction law),
and the one "> 0" / ">= 0" check on top of it.

Pure: no I/O. Each caller turns :class:`NumberError` into its own error type with the
field name (``ParameterError``, ``ConfigError``, ``GeometryError``, ``ValueError``).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["NumberError", "finite_float", "non_negative_float", "positive_float"]


class NumberError(ValueError):
    """Not a finite real number; ``str()`` is the reason without a field name."""


def finite_float(value: Any) -> float:
    """``value`` as a float if it is an int or float (not a bool) and finite; else NumberError.

    The reasons: "must be a number, got ..." (str, None, bool, complex, ...) and "must be
    finite, got ..." (nan, inf, and ints too large for a float).
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise NumberError(f"must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise NumberError(f"must be finite, got {value!r}") from None
    if not math.isfinite(v):
        raise NumberError(f"must be finite, got {value!r}")
    return v


def positive_float(value: Any) -> float:
    """:func:`finite_float` and > 0; else NumberError ("must be > 0, got ...")."""
    v = finite_float(value)
    if v <= 0.0:
        raise NumberError(f"must be > 0, got {value!r}")
    return v


def non_negative_float(value: Any) -> float:
    """:func:`finite_float` and >= 0; else NumberError ("must be >= 0, got ...")."""
    v = finite_float(value)
    if v < 0.0:
        raise NumberError(f"must be >= 0, got {value!r}")
    return v
