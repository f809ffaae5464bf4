"""``stickslip drives info|dump|restore|store|nmt|node-id|bitrate`` against the emulator."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterator
from pathlib import Path

import canopen
import pytest
from stickslip_dbc import eds_path
from stickslip_fw.bringup.params import boot_objects
from test_drives_cli import FAST, Slaves, error_line, run


@pytest.fixture
def slaves() -> Iterator[Slaves]:
    s = Slaves((1, 2))
    yield s
    s.close()


def test_eds_device_info_counts_the_pdos_it_defines() -> None:
    od = canopen.import_od(str(eds_path()), 1)
    text = eds_path().read_text()
    rx = sum(1 for i in range(0x1400, 0x1600) if i in od)
    tx = sum(1 for i in range(0x1800, 0x1A00) if i in od)
    assert (rx, tx) == (4, 4)
    assert f"NrOfRXPDO={rx}\n" in text and f"NrOfTXPDO={tx}\n" in text
    for index in (0x1008, 0x1009, 0x100A, 0x2000, 0x2001):
        assert index in od, hex(index)


def test_info_reads_names_versions_and_identity(slaves: Slaves) -> None:
    code, out = run(slaves, "info", "2", "--json", *FAST)
    assert code == 0, out
    d = json.loads(out)
    assert d["device_type"] == 0x00020192 and d["profile"] == 402
    assert (d["device_name"], d["hardware_version"], d["software_version"]) == \
        ("EPOS4", "emulated", "stickslip emulator")
    assert d["identity"]["vendor_id"] == 0xFB and d["identity"]["serial"] == 2
    code, out = run(slaves, "info", "7", *FAST)
    assert code == 1
    assert error_line(out) == ("Error: node 7: does not answer (no SDO response to 0x1000 "
                               "device type within 0.2 s)")


def _dump(slaves: Slaves, node: int, path: Path) -> dict[str, int]:
    code, out = run(slaves, "dump", str(node), *FAST)
    assert code == 0, out
    path.write_text(out)
    doc = tomllib.loads(out)
    assert doc["node"] == node
    return dict(doc["objects"])


def test_dump_lists_every_boot_object_and_restore_round_trips(slaves: Slaves,
                                                              tmp_path: Path) -> None:
    f = tmp_path / "node2.toml"
    before = _dump(slaves, 2, f)
    assert len(before) == len(boot_objects()) == 10 + 8 * 11
    assert before["0x1017:00"] == 50 and before["0x1A00:01"] == 0x60410010
    # change two plain objects, then restore: only those are written, all read back
    assert run(slaves, "set", "2", "0x6072", "30", *FAST)[0] == 0
    assert run(slaves, "set", "2", "0x1017", "200", *FAST)[0] == 0
    code, out = run(slaves, "restore", "2", str(f), *FAST)
    assert code == 0, out
    assert out.splitlines() == [
        "node 2: 0x6072:00 0x1e -> 0x3e8", "node 2: 0x1017:00 0xc8 -> 0x32",
        f"node 2: 2 object(s) written, {len(before) - 2} unchanged, all {len(before)} read "
        "back as in node2.toml"]
    assert _dump(slaves, 2, tmp_path / "again.toml") == before
    # restoring again writes nothing
    code, out = run(slaves, "restore", "2", str(f), *FAST)
    assert code == 0 and out.startswith("node 2: 0 object(s) written"), out


def test_restore_of_guarded_objects_needs_force_and_rewrites_a_pdo(slaves: Slaves,
                                                                   tmp_path: Path) -> None:
    f = tmp_path / "node1.toml"
    before = _dump(slaves, 1, f)
    # the boot's PDO mapping (TPDO1 statusword + position) and consumer heartbeat in the file
    text = f.read_text().replace('"0x1A00:00" = 1', '"0x1A00:00" = 2').replace(
        '"0x1A00:02" = 0x00000000', '"0x1A00:02" = 0x60640020').replace(
        f'"0x1016:01" = 0x{before["0x1016:01"]:08X}', '"0x1016:01" = 0x007F012C')
    f.write_text(text)
    code, out = run(slaves, "restore", "1", str(f), *FAST)
    assert code == 1
    assert error_line(out) == ("Error: node 1: refused without --force: 0x1016, 0x1A00 "
                               "differ (objects that decide which frames the drive obeys "
                               "or its guard); nothing was written")
    assert _dump(slaves, 1, tmp_path / "same.toml") == before
    code, out = run(slaves, "restore", "1", str(f), "--force", *FAST)
    assert code == 0, out
    after = _dump(slaves, 1, tmp_path / "after.toml")
    assert after["0x1A00:00"] == 2 and after["0x1A00:02"] == 0x60640020
    assert after["0x1016:01"] == 0x007F012C


def test_restore_refuses_bad_files_in_one_line(slaves: Slaves, tmp_path: Path) -> None:
    f = tmp_path / "node2.toml"
    _dump(slaves, 2, f)
    code, out = run(slaves, "restore", "1", str(f), *FAST)
    assert code == 1 and "a dump of node 2, not of node 1" in error_line(out)
    bad = tmp_path / "bad.toml"
    bad.write_text('node = 2\n[objects]\n"0x6041:00" = 1\n')
    code, out = run(slaves, "restore", "2", str(bad), *FAST)
    assert code == 1 and "0x6041:00: not an object the boot writes" in error_line(out)
    bad.write_text('node = 2\n[objects]\n"0x1019:00" = 300\n')
    code, out = run(slaves, "restore", "2", str(bad), *FAST)
    assert code == 1 and "300 out of range 0..255" in error_line(out), out
    bad.write_text("node = [\n")
    code, out = run(slaves, "restore", "2", str(bad), *FAST)
    assert code == 1 and "not TOML" in error_line(out)


def test_store_survives_a_reset_and_set_of_0x1010_is_not_an_error(slaves: Slaves) -> None:
    assert run(slaves, "set", "2", "0x6072", "30", *FAST)[0] == 0
    code, out = run(slaves, "nmt", "reset", "2", *FAST)
    assert code == 0, out
    assert run(slaves, "get", "2", "0x6072", "--json", *FAST)[1].count('"value": 1000') == 1
    assert run(slaves, "set", "2", "0x6072", "30", *FAST)[0] == 0
    code, out = run(slaves, "store", "2", *FAST)
    assert code == 0, out
    assert out == "node 2: parameters stored (0x1010:1 reads 0x00000001: saves on command)\n"
    code, out = run(slaves, "nmt", "reset", "2", *FAST)
    assert code == 0, out
    assert out == "node 2: NMT reset: PRE-OPERATIONAL -> PRE-OPERATIONAL\n"
    assert '"value": 30' in run(slaves, "get", "2", "0x6072", "--json", *FAST)[1]
    code, out = run(slaves, "set", "2", "0x1010:1", "0x65766173", *FAST)
    assert code == 0, out
    assert out == ("node 2: 0x1010:01 Save all parameters: written; it reads the storage "
                   "capability 0x00000001 (saves on command), not the signature\n")
    code, out = run(slaves, "set", "2", "0x1010:1", "5", *FAST)
    assert code == 1 and "0x08000020" in error_line(out), out


def test_nmt_commands_are_confirmed_by_the_heartbeat(slaves: Slaves) -> None:
    code, out = run(slaves, "nmt", "start", "1", *FAST)
    assert code == 1
    assert error_line(out).startswith("Error: node 1: NMT start refused without --force")
    assert slaves.emu.nmt_state(1) == 127  # PRE-OPERATIONAL: nothing sent
    code, out = run(slaves, "nmt", "start", "1", "--force", *FAST)
    assert (code, out) == (0, "node 1: NMT start: PRE-OPERATIONAL -> OPERATIONAL\n")
    code, out = run(slaves, "nmt", "stop", "1", *FAST)
    assert (code, out) == (0, "node 1: NMT stop: OPERATIONAL -> STOPPED\n")
    code, out = run(slaves, "nmt", "preop", "1", *FAST)
    assert (code, out) == (0, "node 1: NMT preop: STOPPED -> PRE-OPERATIONAL\n")
    code, out = run(slaves, "nmt", "reset-comm", "1", *FAST)
    assert (code, out) == (0, "node 1: NMT reset-comm: PRE-OPERATIONAL -> PRE-OPERATIONAL\n")
    code, out = run(slaves, "nmt", "stop", "9", "--listen", "0.3", *FAST)
    assert code == 1
    assert error_line(out) == ("Error: node 9: NMT stop sent, no heartbeat within 0.3 s "
                               "(wanted STOPPED)")


def test_node_id_and_bitrate_are_written_and_stored(slaves: Slaves) -> None:
    code, out = run(slaves, "node-id", "2", "1", *FAST)
    assert code == 1 and "node 1 answers already" in error_line(out)
    code, out = run(slaves, "set", "2", "0x2001", "5", *FAST)  # reserved code
    assert code == 1 and "0x06090030" in error_line(out), out
    code, out = run(slaves, "node-id", "2", "5", *FAST)
    assert (code, out) == (0, "node 2: node id 0x2000 = 5, stored; active after `stickslip "
                              "drives nmt reset 2` or a power cycle\n")
    code, out = run(slaves, "bitrate", "2", "500", *FAST)
    assert code == 0, out
    assert out.startswith("node 2: CAN bit rate 0x2001 = 2 (500 kbit/s), stored")
    # stored, not yet active: the drive still answers as 2 at the old bit rate
    assert slaves.emu.drive_report(2)["node_id"] == 2
    assert slaves.emu.drive_report(2)["bitrate"] == "1000"


def test_a_stored_node_id_and_bit_rate_are_active_after_reset_node(slaves: Slaves) -> None:
    """As an EPOS4: 0x2000 / 0x2001 stored, then NMT reset node: the drive boots as the new
    node (its default COB-IDs with it) at the new bit rate; the old id is silent."""
    assert run(slaves, "set", "2", "0x1017", "70", *FAST)[0] == 0  # a stored parameter
    # a stored COB-ID at its default id (TPDO 1 disabled): it follows the new id
    assert run(slaves, "set", "2", "0x1800:1", "0x80000182", "--force", *FAST)[0] == 0
    assert run(slaves, "node-id", "2", "5", *FAST)[0] == 0
    assert run(slaves, "bitrate", "2", "250", *FAST)[0] == 0
    code, out = run(slaves, "nmt", "reset", "2", *FAST)
    assert (code, out) == (0, "node 2: NMT reset: PRE-OPERATIONAL -> PRE-OPERATIONAL, "
                              "now node 5\n")
    code, out = run(slaves, "info", "2", *FAST)
    assert code == 1 and "node 2: does not answer" in error_line(out)
    code, out = run(slaves, "info", "5", "--json", *FAST)
    assert code == 0, out
    assert json.loads(out)["identity"]["serial"] == 2  # the same drive
    for obj, value in (("0x2000", 5), ("0x2001", 3), ("0x1017", 70),
                       ("0x1800:1", 0x80000185), ("0x1801:1", 0x285), ("0x1014", 0x85)):
        code, out = run(slaves, "get", "5", obj, "--json", *FAST)
        assert code == 0 and json.loads(out)["value"] == value, (obj, out)
    rep = slaves.emu.drive_report(2)  # the emulator's report: the drive on wheel 2
    assert (rep["node_id"], rep["bitrate"], rep["bitrate_matches_bus"]) == (5, "250", None)
    # and back: renumbered to 2 it answers as 2 again, node 1 untouched throughout
    assert run(slaves, "node-id", "5", "2", *FAST)[0] == 0
    code, out = run(slaves, "nmt", "reset", "5", "--json", *FAST)
    assert code == 0 and json.loads(out)["node_id"] == 2, out
    assert json.loads(run(slaves, "get", "2", "0x1800:1", "--json", *FAST)[1])["value"] == \
        0x80000182
    assert run(slaves, "info", "1", *FAST)[0] == 0


def test_the_emulator_reports_a_bit_rate_other_than_the_bus() -> None:
    from stickslip_sim.drives.cia402.nmt import bitrate_matches

    assert bitrate_matches(0, 1_000_000) and bitrate_matches(9, 125_000)
    assert bitrate_matches(2, 1_000_000) is False and bitrate_matches(2, None) is None


def test_the_daemon_and_the_tools_name_an_error_code_alike() -> None:
    from stickslip_fw.bringup.drives import error_code_text
    from stickslip_fw.profiles.cia402 import error_text

    for code in (0x4210, 0x8130, 0x2310, 0x8199, 0x2399, 0xFF12):
        assert error_text(code) == f"0x{code:04X} {error_code_text(code)}"
    assert error_text(0x4210) == "0x4210 thermal overload"  # (the daemon said overtemperature)
    assert error_code_text(0x8199) == "communication error"  # CAN class, not "monitoring"
    assert error_code_text(0x5001) == "device hardware error"  # canopen's EmcyError class
