"""``stickslip faults --list`` names the matrix's rows without running them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_sim.harness.faults import matrix as fm


@pytest.fixture
def no_running(monkeypatch: pytest.MonkeyPatch) -> None:
    """Running a row (or the matrix) fails the test."""
    def refuse(*a: Any, **k: Any) -> Any:
        raise AssertionError("--list ran the matrix")

    monkeypatch.setattr(fm, "run_matrix", refuse)
    monkeypatch.setattr(fm, "_sim", refuse)


def test_list_json_is_every_row_in_order(no_running: None, tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["faults", "--list", "--json"])
    assert r.exit_code == 0, r.output
    listed = json.loads(r.stdout)
    rows = fm.select_rows(tmp_path)
    assert [x["fault"] for x in listed] == [row.name for row in rows]
    assert [(x["path"], x["expected"]) for x in listed] == [(row.path, row.expected)
                                                             for row in rows]
    assert all(set(x) == {"fault", "path", "expected"} and x["expected"] for x in listed)
    paths = {x["path"] for x in listed}
    assert {"feedback", "command", "sync", "process", "disk"} <= paths


def test_list_follows_only_and_no_processes(no_running: None) -> None:
    r = CliRunner().invoke(cli, ["faults", "--list", "--json", "--no-processes"])
    every = json.loads(CliRunner().invoke(cli, ["faults", "--list", "--json"]).stdout)
    listed = json.loads(r.stdout)
    # the rows that start real processes say so in their names
    assert [x for x in every if "(processes)" not in x["fault"]] == listed
    assert len(every) - len(listed) == 4
    r = CliRunner().invoke(cli, ["faults", "--list", "--json", "--only", "SYNC:"])
    assert {x["path"] for x in json.loads(r.stdout)} == {"sync"}
    r = CliRunner().invoke(cli, ["faults", "--list", "--only", "no such row"])
    assert r.exit_code == 1 and r.output.strip() == "Error: no row matches 'no such row'"


def test_list_table(no_running: None, tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["faults", "--list"])
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[0] == "| # | fault | path | expected |"
    n = len(fm.select_rows(tmp_path))
    body = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| #")]
    assert len(body) == n
    assert body[0].startswith("| 1 | no fault (baseline) | - | ")
    assert lines[-1] == f"{n} rows (not run; run them without --list)"
    assert "PASS" not in r.stdout and "FAIL" not in r.stdout
