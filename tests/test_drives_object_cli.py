"""``stickslip drives get|set`` against emulated EPOS4 slaves on a virtual bus (in-process)."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
from test_drives_cli import FAST, Slaves, error_line, run


@pytest.fixture
def slaves() -> Iterator[Slaves]:
    s = Slaves((2,))
    yield s
    s.close()


def test_get_statusword(slaves: Slaves) -> None:
    code, out = run(slaves, "get", "2", "0x6041", *FAST)
    assert code == 0, out
    assert out.strip() == "node 2: 0x6041:00 Statusword = 0x0250 (592)"
    code, out = run(slaves, "get", "2", "0x1018:1", "--json", *FAST)
    assert code == 0, out
    assert json.loads(out)["value"] == 0xFB  # maxon's vendor id
    code, out = run(slaves, "get", "2", "0x6502", *FAST)
    assert code == 0 and "0x000003A5" in out, out


def test_set_range_checks_writes_and_reads_back(slaves: Slaves) -> None:
    code, out = run(slaves, "set", "2", "0x6072", "500", "--json", *FAST)
    assert code == 0, out
    assert json.loads(out)["value"] == 500
    assert slaves.emu.slaves[2].value(0x6072) == 500
    code, out = run(slaves, "set", "2", "0x6060", "200", *FAST)  # i8
    assert code == 1 and "out of range -128..127" in error_line(out)
    code, out = run(slaves, "set", "2", "0x6060", "77", *FAST)  # the drive's own range
    assert code == 1 and "0x06090030" in error_line(out)
    code, out = run(slaves, "set", "2", "0x6041", "1", *FAST)
    assert code == 1 and "read-only" in error_line(out)


def test_bad_object_and_missing_node_are_one_error_line(slaves: Slaves) -> None:
    code, out = run(slaves, "get", "2", "0x7777", *FAST)
    assert code == 1 and "not in the EDS" in error_line(out)
    code, out = run(slaves, "get", "2", "zz", *FAST)
    assert code == 1 and "INDEX[:SUB]" in error_line(out)
    code, out = run(slaves, "get", "9", "0x6041", *FAST)
    assert code == 1 and "node 9" in error_line(out)
