"""``stickslip drives scan|status|reset`` against emulated CiA 402 slaves on a virtual bus."""

from __future__ import annotations

import json
import struct
import uuid
from collections.abc import Iterator

import can
import canopen
import click
import pytest
from click.testing import CliRunner
from stickslip_cli import cmd_drives, drives
from stickslip_cli.common import Ctx
from stickslip_dbc import eds_path
from stickslip_fw.shell import ds402

FAULT_CODE = 0x2310  # overcurrent
FAST = ["--timeout", "0.2"]


@click.group()
@click.pass_context
def root(ctx: click.Context) -> None:
    ctx.obj = Ctx()


for _c in cmd_drives.COMMANDS:
    root.add_command(_c)


class Slaves:
    """CiA 402 slaves (canopen LocalNodes from the EDS) answering on a virtual channel."""

    def __init__(self, nodes: tuple[int, ...], heartbeat_ms: int = 50) -> None:
        self.channel = f"test-drives-{uuid.uuid4().hex[:8]}"
        self.nodes = nodes
        self.net = canopen.Network(can.Bus(interface="virtual", channel=self.channel))
        self.net.connect()
        self.local: dict[int, canopen.LocalNode] = {}
        self.cw_writes: dict[int, list[int]] = {n: [] for n in nodes}
        for n in nodes:
            ln = self.net.create_node(n, canopen.import_od(str(eds_path()), n))
            self._set(ln, 0x6041, 0, "<H", ds402.statusword(ds402.State.SWITCH_ON_DISABLED))
            self._set(ln, 0x1017, 0, "<H", heartbeat_ms)
            self._set(ln, 0x1018, 4, "<I", 1000 + n)  # serial: per node
            ln.add_write_callback(self._on_write)
            ln.nmt._state = 127  # PRE-OPERATIONAL, as after boot-up
            if heartbeat_ms:
                ln.nmt.start_heartbeat(heartbeat_ms)
            self.local[n] = ln

    @staticmethod
    def _set(ln: canopen.LocalNode, index: int, sub: int, fmt: str, value: int) -> None:
        ln.data_store.setdefault(index, {})[sub] = struct.pack(fmt, value)

    def _get(self, n: int, index: int, sub: int, fmt: str) -> int:
        return int(struct.unpack(fmt, self.local[n].get_data(index, sub))[0])

    def state(self, n: int) -> ds402.State:
        return ds402.state_of(self._get(n, 0x6041, 0, "<H"))

    def _on_write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        if index != 0x6040:
            return
        ln = next(x for x in self.local.values() if x.object_dictionary[0x6040] is od)
        cw = struct.unpack("<H", data)[0]
        prev = self.cw_writes[ln.id][-1] if self.cw_writes[ln.id] else 0
        self.cw_writes[ln.id].append(cw)
        new = ds402.transition(self.state(ln.id), cw, prev)
        self._set(ln, 0x6041, 0, "<H", ds402.statusword(new))
        if new is not ds402.State.FAULT:
            self._set(ln, 0x1001, 0, "<B", 0)
            self._set(ln, 0x603F, 0, "<H", 0)

    def inject_fault(self, n: int, code: int = FAULT_CODE, register: int = 0x03) -> None:
        ln = self.local[n]
        self._set(ln, 0x6041, 0, "<H", ds402.statusword(ds402.State.FAULT))
        self._set(ln, 0x1001, 0, "<B", register)
        self._set(ln, 0x603F, 0, "<H", code)
        ln.emcy.send(code, register)

    def close(self) -> None:
        for ln in self.local.values():
            ln.nmt.stop_heartbeat()
        self.net.disconnect()


@pytest.fixture
def slaves() -> Iterator[Slaves]:
    s = Slaves((1, 2, 4))
    yield s
    s.close()


def run(s: Slaves, *args: str) -> tuple[int, str]:
    r = CliRunner().invoke(root, ["drives", *args, "-i", "virtual", "-c", s.channel])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.output


def error_line(out: str) -> str:
    lines = [ln for ln in out.splitlines() if ln.startswith("Error:")]
    assert len(lines) == 1, out
    return lines[0]


# ------------------------------------------------------------------------------------ scan


def test_scan_finds_exactly_the_emulated_nodes(slaves: Slaves) -> None:
    code, out = run(slaves, "scan", "--json", *FAST)
    assert code == 0, out
    hits = json.loads(out)
    assert [h["node"] for h in hits] == [1, 2, 4]
    assert all(h["sdo"] and h["profile"] == 402 and h["device_type"] == 0x00020192
               for h in hits)
    assert [h["wheel"] for h in hits] == ["left front", "left middle", "right front"]
    code, out = run(slaves, "scan", *FAST)
    assert code == 0
    assert out.splitlines()[-1] == "3 node(s) answer SDO (asked 1..127, 0.2 s)"


def test_scan_of_a_range_without_drives_is_one_error_line(slaves: Slaves) -> None:
    code, out = run(slaves, "scan", "--nodes", "5-6,9", *FAST)
    assert code == 1
    assert error_line(out) == ("Error: no node answers (SDO upload of 0x1000 to nodes "
                               "5,6,9, 0.2 s)")


# ---------------------------------------------------------------------------------- status


def test_status_reports_identity_nmt_and_402_state(slaves: Slaves) -> None:
    code, out = run(slaves, "status", "--json", "--listen", "0.5", *FAST)
    assert code == 0, out
    st = {s["node"]: s for s in json.loads(out)}
    assert sorted(st) == [1, 2, 4]  # default: the nodes found
    s = st[2]
    assert s["identity"]["vendor_id"] == 0xFB
    assert s["identity"]["serial"] == 1002
    assert s["device_name"] == "EPOS4"
    assert s["heartbeat_ms"] == 50
    assert s["nmt"] == "PRE-OPERATIONAL"
    assert s["state"] == "SWITCH ON DISABLED"
    assert s["error_register"] == 0 and s["error_code"] == 0
    assert s["error_text"] == "no error"


def test_status_after_an_injected_fault(slaves: Slaves) -> None:
    slaves.inject_fault(4)
    code, out = run(slaves, "status", "2", "4", "--listen", "0.3", *FAST)
    assert code == 0, out
    state_table = out.split("\n\n")[0]
    rows = {ln.split()[0]: ln for ln in state_table.splitlines() if ln[:1].isdigit()}
    assert "FAULT" in rows["4"] and "0x2310 overcurrent" in rows["4"]
    assert "0x03 generic, current" in rows["4"]
    assert "SWITCH ON DISABLED" in rows["2"] and "FAULT" not in rows["2"]
    code, out = run(slaves, "status", "4", "--json", "--listen", "0.3", *FAST)
    (s,) = json.loads(out)
    assert (s["state"], s["error_register"], s["error_code"]) == ("FAULT", 0x03, FAULT_CODE)


def test_status_lists_an_emcy_sent_while_it_listens(slaves: Slaves) -> None:
    sent: list[int] = []

    def fault_on_first_read(index: int, subindex: int, od: object) -> None:
        if index == 0x1000 and not sent:  # status reads 0x1000 first
            sent.append(index)
            slaves.inject_fault(4, code=0x8130, register=0x11)
    slaves.local[4].add_read_callback(fault_on_first_read)
    code, out = run(slaves, "status", "4", "--listen", "0.3", *FAST)
    assert code == 0, out
    assert out.splitlines()[-1] == ("node 4: EMCY 0x8130 CAN heartbeat / life guard error, "
                                    "error register 0x11")
    code, out = run(slaves, "status", "4", "--listen", "0.3", *FAST)
    assert "EMCY" not in out  # only what was heard while it listened


def test_status_of_a_missing_node_names_it_and_still_prints_the_others(slaves: Slaves) -> None:
    code, out = run(slaves, "status", "1", "3", "--listen", "0", *FAST)
    assert code == 1
    assert error_line(out) == ("Error: node 3: does not answer (no SDO response to 0x1000 "
                               "device type within 0.2 s)")
    assert any(ln.startswith("1 ") and "left front" in ln for ln in out.splitlines())


def test_status_without_heartbeat(slaves: Slaves) -> None:
    s = Slaves((5,), heartbeat_ms=0)
    try:
        code, out = run(s, "status", "--json", "--listen", "0.2", *FAST)
    finally:
        s.close()
    assert code == 0, out
    (st,) = json.loads(out)
    assert st["nmt"] is None and st["heartbeat_ms"] == 0
    s2 = Slaves((5,), heartbeat_ms=0)
    try:
        code, out = run(s2, "status", "--listen", "0.2", *FAST)
    finally:
        s2.close()
    assert "no heartbeat" in out


# ----------------------------------------------------------------------------------- reset


def test_reset_clears_a_fault(slaves: Slaves) -> None:
    slaves.inject_fault(2)
    code, out = run(slaves, "reset", "2", "4", *FAST)
    assert code == 0, out
    assert "node 2 (left middle): FAULT -> SWITCH ON DISABLED (statusword 0x0250), " \
           "error code 0x0000 (no error)" in out
    assert "node 4 (right front): not in FAULT (SWITCH ON DISABLED), nothing written" in out
    assert slaves.state(2) is ds402.State.SWITCH_ON_DISABLED
    assert slaves.cw_writes[2] == [0x0000, 0x0080]  # the rising edge of bit 7
    assert slaves.cw_writes[4] == []  # a node not in FAULT is left alone


def test_reset_refuses_a_node_that_does_not_answer_and_writes_nothing(slaves: Slaves) -> None:
    slaves.inject_fault(1)
    code, out = run(slaves, "reset", "1", "7", *FAST)
    assert code == 1
    assert error_line(out) == ("Error: node 7: does not answer (no SDO response to 0x6041 "
                               "statusword within 0.2 s)")
    assert slaves.cw_writes[1] == []
    assert slaves.state(1) is ds402.State.FAULT


def test_reset_of_a_persisting_fault_exits_nonzero(slaves: Slaves) -> None:
    slaves.inject_fault(1)
    slaves.local[1].add_write_callback(  # the fault comes back at once
        lambda index, subindex, od, data: index == 0x6040 and data == b"\x80\x00"
        and slaves.inject_fault(1))
    code, out = run(slaves, "reset", "1", "--settle", "0.1", *FAST)
    assert code == 1
    assert error_line(out) == ("Error: node 1: still FAULT after the fault reset (error code "
                               "0x2310 overcurrent): its cause persists")


# ---------------------------------------------------------------------------------- errors


def test_no_bus_configured_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    from stickslip_cli import busopts

    monkeypatch.setattr(busopts, "python_can_config", lambda: {})
    for args in (["scan"], ["status"], ["reset", "1"]):
        r = CliRunner().invoke(root, ["drives", *args])
        assert r.exit_code != 0
        assert error_line(r.output).startswith("Error: no CAN interface configured")
        assert len(r.output.strip().splitlines()) == 1


def test_reset_needs_a_node() -> None:
    r = CliRunner().invoke(root, ["drives", "reset", "-i", "virtual"])
    assert r.exit_code == 2 and "Missing argument 'NODES...'" in r.output


def test_sdo_abort_is_named_with_its_meaning(slaves: Slaves) -> None:
    bus = can.Bus(interface="virtual", channel=slaves.channel)
    with drives.DriveLink(bus, timeout=0.2) as link:
        with pytest.raises(drives.SdoAbortError) as ei:
            link.upload(1, 0x2345, 0, "no such object")
        assert str(ei.value) == ("node 1: SDO abort 0x06020000 (object does not exist) on "
                                 "reading 0x2345:00 no such object")
        with pytest.raises(drives.SdoAbortError, match="attempt to write a read only object"):
            link.download(1, 0x6041, 0, b"\x00\x00", "statusword")
        assert link.upload(1, 0x2345, 0, "optional", optional=True) is None


def test_texts() -> None:
    assert drives.error_code_text(0x8130) == "CAN heartbeat / life guard error"
    assert drives.error_code_text(0x2399) == "current error"  # by its CiA 301 class
    assert drives.error_code_text(0xFF12) == "device specific error"
    assert drives.error_register_text(0x91) == "generic, communication, manufacturer"
    assert drives.error_register_text(0) == "none"
    assert cmd_drives._parse_nodes("1-3,6,2") == [1, 2, 3, 6]
    with pytest.raises(click.BadParameter):
        cmd_drives._parse_nodes("0-5")
