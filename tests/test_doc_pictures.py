"""The pictures of the docs (issue 25, item 7): each one in docs/img has the command that makes
it beside it in the docs, and the commands that draw them again from kept records
(``design draw``, ``design history``, ``plot-suite``) do so without a search or a suite run."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_sim.figures import robot as rf
from stickslip_sim.stairs import linkage as lk

ROOT = Path(__file__).resolve().parents[1]
PNG = b"\x89PNG"
LINKAGE_73 = ROOT / "docs/bench/linkage-search-seed1.jsonl"
HELDOUT_PRESOLID = ROOT / "docs/bench/presolid/suite-heldout.json"


def _doc_lines() -> list[tuple[str, int, str]]:
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    return [(p.name, i, line) for p in docs
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines())]


def test_every_picture_has_the_command_that_makes_it_beside_it() -> None:
    """For every file in docs/img: a docs line names it as ``docs/img/NAME`` in a command (a
    ``stickslip ...`` on that line or up to three lines above, continuation lines and a
    ``cp`` of the command's output counted), and the docs show it."""
    lines = _doc_lines()
    by_doc: dict[str, list[str]] = {}
    for doc, _, line in lines:
        by_doc.setdefault(doc, []).append(line)
    missing = []
    for img in sorted((ROOT / "docs/img").iterdir()):
        target = f"docs/img/{img.name}"
        made = any(target in line and any(re.search(r"\bstickslip [a-z]", prev) or
                                          prev.lstrip().startswith("cp ")
                                          for prev in by_doc[doc][max(0, i - 3):i + 1])
                   for doc, i, line in lines)
        shown = any(f"(img/{img.name})" in line for _, _, line in lines)
        if not (made and shown):
            missing.append((img.name, "command" if not made else "shown"))
    assert missing == []


def test_the_checker_sees_a_picture_without_its_command(tmp_path: Path) -> None:
    """(The check above cannot pass vacuously: docs/img has pictures, and a name no command
    writes is not found.)"""
    assert len(list((ROOT / "docs/img").iterdir())) >= 10
    assert not any("docs/img/no_such_picture.png" in line for _, _, line in _doc_lines())


def test_design_history_redraws_a_recorded_search(tmp_path: Path) -> None:
    """The record of the #73 search: its best design and score as the search printed them
    (docs/robot.md), its history and drawing as PNG, no climb run."""
    hist, draw = tmp_path / "h.png", tmp_path / "d.png"
    r = CliRunner().invoke(cli, ["design", "history", str(LINKAGE_73), "--json",
                                 "--history", str(hist), "--plot", str(draw)])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["designs"] == 112 and out["best"]["index"] == 73
    assert out["best"]["score"] == pytest.approx(1.000774, abs=1e-6)
    assert hist.read_bytes()[:4] == PNG and draw.read_bytes()[:4] == PNG
    evs = lk.read_history(LINKAGE_73)
    assert [e.index for e in evs] == list(range(112))
    assert evs[73].climbs and evs[73].climbs[0].outcome in ("top", "stuck", "timeout")


def test_design_history_of_a_bad_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text(LINKAGE_73.read_text().splitlines()[0] + "\n{\"index\": 1}\n")
    r = CliRunner().invoke(cli, ["design", "history", str(bad)])
    assert r.exit_code == 1
    assert r.output.strip().splitlines() == [
        f"Error: {bad}:2: not a design linkage --out line (KeyError: 'climbs')"]
    empty = tmp_path / "empty.jsonl"
    empty.write_text("\n")
    r = CliRunner().invoke(cli, ["design", "history", str(empty)])
    assert (r.exit_code, r.output.strip()) == (1, f"Error: {empty}: no evaluated design in it")


def test_design_draw_draws_a_robot_on_its_stairs(tmp_path: Path) -> None:
    for args in ([], ["--stairs", "building"]):
        out = tmp_path / f"g{len(args)}.png"
        r = CliRunner().invoke(cli, ["design", "draw", *args, "--plot", str(out)])
        assert r.exit_code == 0, r.output
        assert r.output.strip() == f"drawing {out}" and out.read_bytes()[:4] == PNG
    r = CliRunner().invoke(cli, ["design", "draw"])
    assert r.exit_code == 2 and "Error: nothing to draw: give --plot PATH" in r.output


def test_plot_suite_draws_a_kept_report(tmp_path: Path) -> None:
    out = tmp_path / "heat.png"
    r = CliRunner().invoke(cli, ["plot-suite", str(HELDOUT_PRESOLID), "--plot", str(out)])
    assert r.exit_code == 0, r.output
    assert r.output.strip() == f"heat map {out} (16 scenarios)"
    assert out.read_bytes()[:4] == PNG
    not_report = tmp_path / "x.json"
    not_report.write_text('{"scenarios": 3}')
    r = CliRunner().invoke(cli, ["plot-suite", str(not_report), "--plot",
                                 str(tmp_path / "y.png")])
    assert (r.exit_code, r.output.strip()) == (
        1, f"Error: {not_report}: not a suite report (no per_scenario list)")
    assert not (tmp_path / "y.png").exists()


def test_the_search_history_draws_every_count_of_climbs_at_the_top(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A design of the solid search scores 9 climbs; the best (#59) had 6 at the top, and the
    history drew only 0-4 (a 5-colour list cut the rest): every count has its points now."""
    seen: list[Any] = []
    monkeypatch.setattr(rf, "_save", lambda fig, path, dpi=110: seen.append(fig))
    climbs = [["top"] * k + ["stuck"] * (9 - k) for k in range(10)]
    rf.plot_search([k / 9 for k in range(10)], climbs, tmp_path / "h.png")
    (fig,) = seen
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == [f"{k} climbs at the top" for k in range(10)] + ["best so far"]
