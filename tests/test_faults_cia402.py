"""``stickslip faults --profile cia402``: issue 17's scenarios as fault-matrix rows, each run
with the real Daemon against emulated CiA 402 drives on the simulated clock (one test per row,
a second or two each), and the names the issue asks for."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_sim.harness.faults import matrix as fm
from stickslip_sim.harness.faults.matrix_cia402 import cia402_rows

ROWS = {r.name: r for r in cia402_rows()}


def test_rows_named_for_every_scenario_of_the_issue() -> None:
    names = list(ROWS)
    for tag in ("C1 ", "C2 ", "C3 ", "C4 ", "C5 ", "M1 ", "M2 ", "M3 ", "M4 ", "shutdown"):
        assert any(n.startswith(tag) for n in names), tag
    # C2 both ways, M1 each rogue write, M2 EMCY / heartbeat / NMT stop / NMT reset
    assert sum(n.startswith("C2 ") for n in names) == 2
    for obj in ("0x6060 = 9", "0x6072 = 0", "0x1016 = 0", "0x6007 = 0"):
        assert any(n.startswith("M1 ") and obj in n for n in names), obj
    for what in ("EMCY", "heartbeat", "NMT stop", "NMT reset"):
        assert any(n.startswith("M2 ") and what in n for n in names), what
    assert all(r.expected for r in ROWS.values())


def test_list_profile_cia402_lists_the_new_rows_and_native_keeps_its_41(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["faults", "--list", "--json", "--profile", "cia402"])
    assert r.exit_code == 0, r.output
    assert [x["fault"] for x in json.loads(r.stdout)] == list(ROWS)
    native = fm.select_rows(tmp_path, process_rows=True)
    assert len(native) == 41 and not any(x.name in ROWS for x in native)
    assert any(x.name.startswith("second native controller") for x in native)


def test_rows_named_for_issue_24() -> None:
    """The daemon side's rows: the rogue RPDO2 (on its own COB-ID and on 0x240), the RPDO1
    flood under the default policy, the SYNC COB-ID drift, the forged heartbeat, a stall."""
    names = list(ROWS)
    for tag in ("RPDO2 rogue", "RPDO1 flood default policy", "SYNC COB-ID drift",
                "forged heartbeat", "daemon stall 0.5 s"):
        assert any(n.startswith(tag) for n in names), tag
    assert any(n.startswith("RPDO2 rogue") and "0x240" in n for n in names)


@pytest.mark.parametrize("name", list(ROWS))
def test_row_passes(name: str, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.CRITICAL, "stickslip_fw")
    res = ROWS[name].run(1.0)
    assert res["pass"], res["observed"]


def test_cli_json(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.CRITICAL, "stickslip_fw")
    r = CliRunner().invoke(cli, ["faults", "--profile", "cia402", "--json", "--only",
                                 "shutdown: a clean stop"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout[r.stdout.index("["):])
    assert len(out) == 1 and out[0]["pass"]
