"""Table 3 of the shipped parameter set on the reference robot and stairs, against the figures
shipped in docs/stairs-results.md and the README.

`stickslip compare stairs` (lockstep, one side of the robot, planar wheels 1-3) is run again and
each figure of the doc's Table 3 and its reductions table, and the README's four reductions,
is checked by the reproducibility rule (docs/testing.md, tests/repro.py) *across machines*:
the same outcomes (every run at the top, the better baseline) and every number as printed. A
change of the plant, the controllers or the shipped parameters that moves a printed figure
fails here until the docs are updated with it. The literal algorithm's column is chaotic
(the rear wheel's breakaway; at 0.5 and 0.25 ms it gets stuck instead), so only its outcome is
claimed across machines: it loses. The goal of issue 7 is checked as well: against the
paper-style baseline at least -40.5 % slip and -48.4 % contact work; against the tuned
baseline less slip and less work; everyone at the top; traction control no more than 10 %
later.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
from repro import printed
from stickslip_fw.config import default_config
from stickslip_sim.stairs.compare import SerialExecutor, compare_stairs, load_baseline
from stickslip_sim.stairs.scenario import StairsScenario

ROOT = Path(__file__).resolve().parents[1]
#: the doc's columns, left to right (the literal one is judged by its outcome only)
COLUMNS = ("velocity_default", "velocity_tuned", "traction")
#: the doc's rows: label -> (figure, per wheel)
ROWS = {
    "slip w1 / w2 / w3 [m]": ("slip_distance", True),
    "total slip [m]": ("slip_distance", False),
    "total slip above v_s [m]": ("slip_sliding", False),
    "contact work w1 / w2 / w3 [J]": ("contact_work", True),
    "total contact work [J]": ("contact_work", False),
    "motor energy, integral of |P| [J]": ("motor_energy", False),
    "arrival [s]": ("time", False),
}
REDUCTIONS = {"the paper-style baseline (kp 3, ki 30)": "vs_default",
              "the tuned baseline (the better one)": "vs_tuned"}
_NUM = r"[-+]?\d+(?:\.\d+)?"


@pytest.fixture(scope="module")
def table3() -> dict[str, Any]:
    cfg = default_config()
    return compare_stairs(StairsScenario(), cfg.traction, cfg.velocity, load_baseline(),
                          SerialExecutor(), literal=True)


def _doc_tables() -> list[list[list[str]]]:
    """The Markdown tables of the doc's "Table 3" section: rows of cells (bold removed)."""
    text = (ROOT / "docs" / "stairs-results.md").read_text()
    sec = text.split("## Table 3", 1)[1].split("\n## ", 1)[0]
    tables: list[list[list[str]]] = []
    prev = False
    for ln in sec.splitlines():
        row = ln.startswith("|")
        if row and not ln.startswith("|---"):
            if not prev:
                tables.append([])
            cells = re.split(r"(?<!\\)\|", ln.strip().strip("|"))  # "\\|": a pipe in a cell
            tables[-1].append([c.strip().replace("**", "").replace("\\|", "|") for c in cells])
        prev = row
    return tables


def test_the_docs_table_3_reproduces(table3: dict[str, Any]) -> None:
    """Across machines: every figure of the doc's Table 3 (three columns) as printed."""
    rows = {r[0]: r[1:] for r in _doc_tables()[0][1:]}
    assert set(ROWS) <= set(rows), sorted(rows)
    n = 0
    for label, (key, per_wheel) in ROWS.items():
        for col, cell in zip(COLUMNS, rows[label], strict=False):
            run = table3["runs"][col]
            assert run["top"], (col, run["outcome"])  # discrete: at the top
            texts = re.findall(_NUM, cell)
            if per_wheel:
                assert len(texts) == 3, cell
                for w, text in zip(("1", "2", "3"), texts, strict=True):
                    printed(run["wheels"][w][key], text, f"{label} {col} w{w}")
                    n += 1
            else:
                got = run["time"] if key == "time" else run["totals"][key]
                printed(got, texts[0], f"{label} {col}")
                n += 1
    assert n == 3 * (5 + 2 * 3)
    assert table3["better_baseline"] == "velocity_tuned"  # discrete: "the better one"


def test_the_docs_reductions_and_the_readme_reproduce(table3: dict[str, Any]) -> None:
    """Across machines: the reductions table (signed as printed: -x % is x % less; arrival
    "x % earlier") and the README's "72 % ... 70 % ... 45 % and 24 %", as printed."""
    red = table3["reductions"]
    keys = ("slip_distance", "slip_sliding", "contact_work", "motor_energy")
    for row in _doc_tables()[1][1:]:
        r = red[REDUCTIONS[row[0]]]
        assert r["both_top"]
        for key, cell in zip(keys, row[1:5], strict=True):
            printed(-r["totals"][key], re.findall(_NUM, cell)[0], f"{row[0]} {key}")
        text = re.findall(_NUM, row[5])[0]
        sign = -1.0 if "earlier" in row[5] else 1.0
        printed(sign * r["time_change"], text, f"{row[0]} arrival")
    readme = " ".join((ROOT / "README.md").read_text().split())
    m = re.search(r"cuts the total wheel slip by (\d+) % and the contact dissipated work by "
                  r"(\d+) % .*? it cuts them by (\d+) % and (\d+) %", readme)
    assert m is not None
    for text, (k, key) in zip(m.groups(), [("vs_default", "slip_distance"),
                                          ("vs_default", "contact_work"),
                                          ("vs_tuned", "slip_distance"),
                                          ("vs_tuned", "contact_work")], strict=True):
        printed(red[k]["totals"][key], text, f"README {k} {key}")


def test_the_goal(table3):
    red = table3["reductions"]
    assert red["vs_default"]["both_top"] and red["vs_tuned"]["both_top"]
    assert red["vs_default"]["totals"]["slip_distance"] >= 40.5
    assert red["vs_default"]["totals"]["contact_work"] >= 48.4
    assert red["vs_tuned"]["totals"]["slip_distance"] > 0.0
    assert red["vs_tuned"]["totals"]["contact_work"] > 0.0
    assert table3["better_baseline"] == "velocity_tuned"
    for k in ("vs_default", "vs_tuned"):
        assert red[k]["time_change"] <= 10.0


def test_the_literal_algorithm_loses_on_the_robot(table3):
    """Table 2 as printed: the rear wheel breaks away and spins; the climb does not finish, or
    finishes later than the goal allows (the run is chaotic: at the old 1 ms step it reached
    the top at 25.3 s after the rear wheel spun 10 m; at the default 0.5 ms step and 20 N s/mm
    it is stuck at 21.5 s after 14.0 m)."""
    lit = table3["runs"]["traction_literal"]
    better = table3["runs"]["velocity_tuned"]
    assert not lit["top"] or lit["time"] > 1.1 * better["time"]
    assert lit["totals"]["slip_distance"] > 10 * better["totals"]["slip_distance"]
    # the traction wheels (2, 3) spin: at 0.5 ms and 20 N s/mm 6.5 m and 6.9 m of 14.0 m
    tw = lit["wheels"]["2"]["slip_distance"] + lit["wheels"]["3"]["slip_distance"]
    assert tw > 0.9 * lit["totals"]["slip_distance"]
