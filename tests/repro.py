"""The reproducibility rule of docs/testing.md ("Reproducing a shipped figure"), in one place.

Every test that compares a run with a figure shipped in the repository (a robot file, a table
in docs/, a report in docs/bench, a README figure) checks it with one of these, and so says
which of the two claims it makes:

* :func:`same_machine`: a seeded run repeated on the machine that runs the test is identical
  bit for bit (every float ``==``, every string and count equal).
* :func:`across_machines` / :func:`printed` / :func:`printed_text`: a figure written on another
  machine. Floating point differs across CPUs and numpy builds in the last bits (vector widths,
  fused multiply-add, BLAS) and a long seeded run carries that into its last digits, so: the
  discrete outcomes (a design index, top / stuck, a winner, PASS, a count: str, bool, int,
  None) are equal, every full-precision number is within a relative ``GEOMETRY_REL`` (1e-9;
  ``ABS_FLOOR`` for numbers that are zero by construction), and a number the repository prints
  (a report table, a doc, the README) is within half a unit of its last printed digit
  (:data:`TIE`: one unit where the code itself rounds before printing).

A failure names every differing path (``a.b[2]``), both values and the rule applied.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["ABS_FLOOR", "GEOMETRY_REL", "TIE", "across_machines", "decimals", "printed",
           "printed_text", "same_machine"]

#: relative tolerance of a full-precision number written on another machine
GEOMETRY_REL = 1e-9
#: absolute floor of that comparison, for numbers that are zero by construction
ABS_FLOOR = 1e-12
#: the tolerance of a printed figure when the code rounds before printing (in units of the
#: last printed digit): a rounding tie that the last bits decide moves it by one unit
TIE = 1.0

_NUM = re.compile(r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def _plain(v: Any) -> Any:
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: getattr(v, f.name) for f in dataclasses.fields(v)}
    return v


def _diff(got: Any, want: Any, path: str, close: Any, out: list[str]) -> None:
    got, want = _plain(got), _plain(want)
    if isinstance(want, Mapping) and isinstance(got, Mapping):
        if set(got) != set(want):
            out.append(f"{path or '.'}: keys {sorted(map(str, got))} != {sorted(map(str, want))}")
        for k in want:
            if k in got:
                _diff(got[k], want[k], f"{path}.{k}" if path else str(k), close, out)
        return
    if (isinstance(want, Sequence) and not isinstance(want, str)
            and isinstance(got, Sequence) and not isinstance(got, str)):
        if len(got) != len(want):
            out.append(f"{path}: {len(got)} items != {len(want)}")
        for i, (g, w) in enumerate(zip(got, want, strict=False)):
            _diff(g, w, f"{path}[{i}]", close, out)
        return
    if isinstance(want, float) or isinstance(got, float):
        if (isinstance(got, bool) or isinstance(want, bool)
                or not isinstance(got, int | float) or not isinstance(want, int | float)):
            out.append(f"{path}: {got!r} != {want!r} (type)")
        elif not close(float(got), float(want)):
            out.append(f"{path}: {got!r} != {want!r}")
        return
    if got != want or type(got) is not type(want):
        out.append(f"{path}: {got!r} != {want!r} (discrete: must be equal)")


def _report(out: list[str], what: str, rule: str) -> None:
    if out:
        shown = "\n  ".join(out[:40])
        more = f"\n  ... and {len(out) - 40} more" if len(out) > 40 else ""
        raise AssertionError(f"{what}: does not reproduce ({rule}):\n  {shown}{more}")


def same_machine(got: Any, want: Any, what: str) -> None:
    """Bit for bit: the same structure, every number ``==`` (nan equal to nan), every
    discrete value equal. For a run repeated on the machine that runs the test."""
    out: list[str] = []
    _diff(got, want, "", lambda a, b: a == b or (math.isnan(a) and math.isnan(b)), out)
    _report(out, what, "same machine: bit for bit")


def across_machines(got: Any, want: Any, what: str, rel: float = GEOMETRY_REL,
                    abs_floor: float = ABS_FLOOR) -> None:
    """Against full-precision numbers written on another machine: discrete values (str,
    bool, int, None) equal, the same structure, every float within ``rel`` (absolute
    ``abs_floor``)."""
    out: list[str] = []
    _diff(got, want, "", lambda a, b: math.isclose(a, b, rel_tol=rel, abs_tol=abs_floor), out)
    _report(out, what, f"across machines: discrete equal, numbers within rel {rel:g}")


def decimals(text: str) -> int:
    """The printed precision of a number's text: digits after the point (``"0.260"`` -> 3,
    ``"21"`` -> 0)."""
    m = _NUM.fullmatch(text.strip())
    if m is None:
        raise ValueError(f"not a printed number: {text!r}")
    mant = text.strip().split("e")[0].split("E")[0]
    return len(mant.split(".")[1]) if "." in mant else 0


def _printed_ok(got: float, text: str, units: float) -> bool:
    want = float(text)
    d = decimals(text)
    exp = int(text.lower().split("e")[1]) if "e" in text.lower() else 0
    tol = units * 10.0 ** (exp - d)
    return abs(got - want) <= tol + GEOMETRY_REL * abs(want)


def printed(got: float, text: str, what: str, units: float = 0.5) -> None:
    """``got`` (the run's number at full precision) prints as the shipped ``text``: within
    ``units`` (half a unit; :data:`TIE` where the code rounds before printing) of its last
    printed digit."""
    if not _printed_ok(float(got), text, units):
        raise AssertionError(f"{what}: {got!r} does not print as the shipped {text!r} "
                             f"(across machines: within {units:g} of its last digit)")


def printed_text(got: str, want: str, what: str, units: float = TIE) -> None:
    """A printed line (a table cell, an ``observed`` text) against the shipped one: the
    words equal, every number of it at the shipped number's printed precision (``units`` of
    its last digit: the run's text is printed by the same code, so :data:`TIE`)."""
    gn, wn = _NUM.findall(got), _NUM.findall(want)
    if _NUM.sub("#", got) != _NUM.sub("#", want) or len(gn) != len(wn):
        raise AssertionError(f"{what}: {got!r} != shipped {want!r} (discrete: the words)")
    for g, w in zip(gn, wn, strict=True):
        if "." not in w and "e" not in w.lower() and "." not in g:
            if int(g) != int(w):
                raise AssertionError(f"{what}: count {g} != shipped {w} in {want!r} "
                                     "(discrete: must be equal)")
        elif not _printed_ok(float(g), w, units):
            raise AssertionError(f"{what}: {g} != shipped {w} in {want!r} (across machines: "
                                 f"within {units:g} of its last digit)")
