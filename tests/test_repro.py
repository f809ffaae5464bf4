"""The reproducibility rule's helper (tests/repro.py) does what docs/testing.md says, and the
list of the tests that compare with a shipped figure in docs/testing.md is the tests'."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pytest
from repro import across_machines, decimals, printed, printed_text, same_machine

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class _Geo:
    a: float
    pts: tuple[tuple[float, float], ...]
    branch: int


def test_same_machine_is_bit_for_bit() -> None:
    same_machine({"x": [1.0, float("nan")], "o": "top"}, {"x": [1.0, float("nan")], "o": "top"},
                 "equal")
    with pytest.raises(AssertionError, match=r"x\[0\]: 1.0000000000000002 != 1.0"):
        same_machine({"x": [1.0 + 2**-52]}, {"x": [1.0]}, "last bit")


def test_across_machines_takes_the_last_bits_not_a_discrete_change() -> None:
    # the numbers: rocker_a written on two machines
    want = _Geo(0.14335558515816005, ((0.17717492981737293, 0.0),), 1)
    across_machines(_Geo(0.1433555851586383, ((0.17717492981724503, 1e-17),), 1), want, "ok")
    with pytest.raises(AssertionError, match=r"pts\[0\]\[0\]"):
        across_machines(_Geo(0.14335558515816005, ((0.1771751, 0.0),), 1), want, "1e-9")
    with pytest.raises(AssertionError, match=r"branch: 2 != 1 \(discrete"):
        across_machines(_Geo(0.14335558515816005, ((0.17717492981737293, 0.0),), 2), want, "b")
    with pytest.raises(AssertionError, match="outcome: 'stuck' != 'top'"):
        across_machines({"outcome": "stuck"}, {"outcome": "top"}, "outcome")
    with pytest.raises(AssertionError, match="2 items != 3"):
        across_machines([1.0, 2.0], [1.0, 2.0, 3.0], "length")


def test_printed_is_half_a_unit_of_the_last_digit() -> None:
    assert (decimals("0.260"), decimals("21"), decimals("-71.9"), decimals("1.5e-3")) == (
        3, 0, 1, 1)
    printed(0.26027638, "0.260", "slip")
    printed(41.1465, "41.1", "energy")
    with pytest.raises(AssertionError, match=r"does not print as the shipped .41\.2."):
        printed(41.1465, "41.2", "energy")
    printed(0.0007, "0", "zero")  # "0" printed: within 0.5
    with pytest.raises(AssertionError):
        printed(0.51, "0", "zero")
    printed(0.0010, "0.001", "tie", units=1.0)
    printed(0.0020, "0.001", "tie", units=1.0)  # a rounding tie: one unit where code rounds
    with pytest.raises(AssertionError):
        printed(0.0021, "0.001", "tie", units=1.0)


def test_printed_text_keeps_words_and_counts_exact() -> None:
    printed_text("60 stale ticks, max abs torque 6.279 Nm", "60 stale ticks, max abs torque "
                 "6.28 Nm", "row")
    with pytest.raises(AssertionError, match="count 61 != shipped 60"):
        printed_text("61 stale ticks", "60 stale ticks", "row")
    with pytest.raises(AssertionError, match="the words"):
        printed_text("60 safe ticks", "60 stale ticks", "row")
    with pytest.raises(AssertionError, match=r"6\.3 != shipped 6\.28"):
        printed_text("torque 6.3 Nm", "torque 6.28 Nm", "row")


def test_docs_testing_lists_every_test_that_uses_the_rule() -> None:
    """docs/testing.md's list is the tests that call the rule's helpers, and each listed
    test exists and calls one of them."""
    doc = (ROOT / "docs" / "testing.md").read_text()
    sec = doc.split("## Tests that compare with a shipped figure", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"`(tests/test_\w+\.py)::(\w+)`", sec))
    assert listed, sec[:300]
    uses: set[tuple[str, str]] = set()
    helpers = re.compile(r"\b(same_machine|across_machines|printed|printed_text)\(")
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        if path.name == "test_repro.py":
            continue
        text = path.read_text()
        for m in re.finditer(r"^def (test_\w+)\(.*?(?=^def |^@|\Z)", text, re.S | re.M):
            body = m.group(0)
            calls = helpers.search(body) or any(
                helpers.search(_function(text, f)) for f in re.findall(r"\b(_\w+)\(", body))
            if calls:
                uses.add((f"tests/{path.name}", m.group(1)))
    assert listed == uses, (sorted(listed - uses), sorted(uses - listed))


def _function(text: str, name: str) -> str:
    m = re.search(rf"^def {name}\(.*?(?=^def |^@|\Z)", text, re.S | re.M)
    return m.group(0) if m else ""
