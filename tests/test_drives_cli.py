"""``stickslip drives scan|status|reset`` against the CiA 402 drive emulator on a virtual bus."""

from __future__ import annotations

import json
import logging
import struct
import threading
import time
import uuid
from collections.abc import Callable, Iterator

import can
import click
import pytest
from can.interfaces.virtual import VirtualBus
from click.testing import CliRunner
from stickslip_cli import cmd_drives
from stickslip_cli.common import Ctx
from stickslip_fw.bringup import drives
from stickslip_fw.wire import ds402
from stickslip_sim.config import build_drives, build_plant, emulator_config
from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode

FAULT_CODE = 0x2310  # overcurrent
FAST = ["--timeout", "0.2"]


@click.group()
@click.pass_context
def root(ctx: click.Context) -> None:
    ctx.obj = Ctx()


for _c in cmd_drives.COMMANDS:
    root.add_command(_c)


class Slaves:
    """The CiA 402 drive emulator (six EPOS4 slaves at most) on a python-can virtual channel.

    A thread receives every frame on the channel, hands it to the emulator's ``handle()`` at
    the wall-clock time it was sent (since start), every queued frame before the timeouts
    are checked, sends the replies, and lets due heartbeats out. ``hooks``
    run after each frame (with the emulator lock held) to fault a drive at a chosen moment.
    """

    def __init__(self, nodes: tuple[int, ...], heartbeat_ms: int = 50) -> None:
        self.channel = f"test-drives-{uuid.uuid4().hex[:8]}"
        self.nodes = nodes
        cfg = emulator_config({})
        self.emu = Cia402DriveEmulatorNode(
            build_plant(cfg, nodes), build_drives(cfg, nodes),
            scale=ds402.TorqueScale(0.177, 80.0, 0.9), heartbeat_period=heartbeat_ms / 1000)
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.lock = threading.Lock()
        self.hooks: list[Callable[[can.Message], None]] = []
        self.cw_writes: dict[int, list[int]] = {n: [] for n in nodes}  # SDO writes of 0x6040
        self._wall0 = time.time()  # the clock the virtual bus stamps frames with
        self._t_emu = 0.0
        self._stop = threading.Event()
        with self.lock:
            self._send(self.emu.power_on(0.0))
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _now(self) -> float:
        return time.time() - self._wall0

    def _send(self, msgs: list[can.Message]) -> None:
        for m in msgs:
            self.bus.send(m)

    def _loop(self) -> None:
        # every queued frame, each at the time it was sent, before the drives' timeouts are
        # checked: a feeder that falls behind must not make a drive see a heartbeat late
        while not self._stop.is_set():
            msg = self.bus.recv(0.002)
            with self.lock:
                while msg is not None:
                    self._t_emu = min(max(self._t_emu, msg.timestamp - self._wall0),
                                      self._now())
                    self._note(msg)
                    self._send(self.emu.handle(msg, self._t_emu))
                    for hook in self.hooks:
                        hook(msg)
                    msg = self.bus.recv(0)
                self._t_emu = max(self._t_emu, self._now())
                self._send(self.emu.heartbeats(self._t_emu))

    def _note(self, msg: can.Message) -> None:
        n = msg.arbitration_id - 0x600
        d = bytes(msg.data)
        download = len(d) == 8 and d[0] & 0xE0 == 0x20
        if n in self.cw_writes and download and d[1:4] == b"\x40\x60\x00":
            self.cw_writes[n].append(struct.unpack_from("<H", d, 4)[0])

    def state(self, n: int) -> ds402.State:
        with self.lock:
            return self.emu.state(n)

    def inject_fault(self, n: int, code: int = FAULT_CODE) -> None:
        """Fault drive ``n`` (from a hook: the lock is held already)."""
        self._send(self.emu.inject_fault(n, code))

    def fault(self, n: int, code: int = FAULT_CODE) -> None:
        with self.lock:
            self.inject_fault(n, code)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.bus.shutdown()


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


def test_scan_lists_a_stopped_node_by_its_heartbeat(slaves: Slaves) -> None:
    with can.Bus(interface="virtual", channel=slaves.channel) as bus:
        bus.send(can.Message(arbitration_id=0x000, data=[0x02, 4], is_extended_id=False))
    deadline = time.monotonic() + 2
    while slaves.emu.nmt_state(4) != 4 and time.monotonic() < deadline:  # NMT STOPPED
        time.sleep(0.01)
    code, out = run(slaves, "scan", "--json", *FAST)
    assert code == 0, out
    hits = {h["node"]: h for h in json.loads(out)}
    assert sorted(hits) == [1, 2, 4]
    assert (hits[4]["sdo"], hits[4]["nmt"], hits[4]["device_type"]) == (False, "STOPPED", None)
    assert (hits[1]["sdo"], hits[1]["nmt"]) == (True, "PRE-OPERATIONAL")


def test_scan_of_a_range_without_drives_is_one_error_line(slaves: Slaves) -> None:
    code, out = run(slaves, "scan", "--nodes", "5-6,9", *FAST)
    assert code == 1
    assert error_line(out) == ("Error: no node answers (SDO upload of 0x1000 to nodes "
                               "5,6,9, 0.2 s)")


class _FullQueueBus(VirtualBus):
    """A virtual bus whose transmit queue is full on every other send (ENOBUFS on a
    socketcan link with txqueuelen 10: python-can raises CanOperationError)."""

    def __init__(self, channel: str) -> None:
        super().__init__(channel=channel)
        self.sends = self.refused = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sends += 1
        if self.sends % 2:
            self.refused += 1
            raise can.CanOperationError("Failed to transmit: No buffer space available "
                                        "[Error Code 105]")
        super().send(msg, timeout)


def test_scan_finds_the_nodes_with_canopens_node_scanner(
        slaves: Slaves, monkeypatch: pytest.MonkeyPatch) -> None:
    """The discovery is canopen's NodeScanner: its search is the probe of 1..N, and a node
    it hears by a TPDO alone (node 10 here, answering the probe with a PDO, no SDO) is listed
    with nothing but its id; a scan of some ids probes those only (search takes a limit)."""
    import canopen.network

    limits: list[int] = []
    search = canopen.network.NodeScanner.search

    def counted(self: canopen.network.NodeScanner, limit: int = 127) -> None:
        limits.append(limit)
        search(self, limit)

    monkeypatch.setattr(canopen.network.NodeScanner, "search", counted)

    def tpdo_of_10(msg: can.Message) -> None:
        if msg.arbitration_id == 0x60A:
            slaves.bus.send(can.Message(arbitration_id=0x18A, data=b"\x01\x02",
                                        is_extended_id=False))

    slaves.hooks.append(tpdo_of_10)
    probes: list[int] = []
    with can.Bus(interface="virtual", channel=slaves.channel) as spy, \
            drives.DriveLink(can.Bus(interface="virtual", channel=slaves.channel),
                             timeout=0.2) as link:
        hits = link.scan(range(1, 128))
        assert limits == [127]
        assert [(h.node, h.sdo, h.profile, h.nmt) for h in hits] == [
            (1, True, 402, "PRE-OPERATIONAL"), (2, True, 402, "PRE-OPERATIONAL"),
            (4, True, 402, "PRE-OPERATIONAL"), (10, False, None, None)]
        while (m := spy.recv(0)) is not None:  # (the first scan's requests)
            pass
        hits = link.scan([2, 10, 40])
        while (m := spy.recv(0)) is not None:
            if m.arbitration_id & 0x780 == 0x600:
                probes.append(m.arbitration_id - 0x600)
    assert limits == [127] and probes == [2, 10, 40]
    assert [(h.node, h.sdo) for h in hits] == [(2, True), (10, False)]


def test_scan_waits_for_a_full_transmit_queue_where_canopens_search_fails(
        slaves: Slaves) -> None:
    """canopen's NodeScanner.search sends 127 requests back to back; on a link whose
    transmit queue fills (every other send refused here) it raises at the first refusal
    (canopen issue #670). Through the DriveLink's network, whose send_message retries for up
    to 0.1 s, the same search finds every node."""
    import canopen

    bus = _FullQueueBus(channel=slaves.channel)
    net = canopen.Network(bus)
    net.connect()
    try:
        with pytest.raises(can.CanOperationError, match="No buffer space"):
            net.scanner.search()
    finally:
        net.disconnect()
    bus = _FullQueueBus(channel=slaves.channel)
    with drives.DriveLink(bus, timeout=0.2) as link:
        hits = link.scan(range(1, 128))
    assert bus.refused >= 127 and [h.node for h in hits if h.sdo] == [1, 2, 4]


# ---------------------------------------------------------------------------------- status


def test_status_reports_identity_nmt_and_402_state(slaves: Slaves) -> None:
    code, out = run(slaves, "status", "--json", "--listen", "0.5", *FAST)
    assert code == 0, out
    st = {s["node"]: s for s in json.loads(out)}
    assert sorted(st) == [1, 2, 4]  # default: the nodes found
    s = st[2]
    assert s["identity"]["vendor_id"] == 0xFB
    assert s["identity"]["serial"] == 2  # the emulator's serial number is the node id
    assert s["device_name"] == "EPOS4"
    assert s["heartbeat_ms"] == 50
    assert s["nmt"] == "PRE-OPERATIONAL"
    assert s["state"] == "SWITCH ON DISABLED"
    assert s["error_register"] == 0 and s["error_code"] == 0
    assert s["error_text"] == "no error"


def test_status_after_an_injected_fault(slaves: Slaves) -> None:
    slaves.fault(4)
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

    def fault_at_first_read(msg: can.Message) -> None:
        # status reads 0x1000 first: the drive faults right after that request
        if msg.arbitration_id == 0x604 and bytes(msg.data[:4]) == b"\x40\x00\x10\x00" \
                and not sent:
            sent.append(1)
            slaves.inject_fault(4, code=0x8130)
    slaves.hooks.append(fault_at_first_read)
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
    slaves.fault(2)
    code, out = run(slaves, "reset", "2", "4", *FAST)
    assert code == 0, out
    assert "node 2 (left middle): FAULT -> SWITCH ON DISABLED (statusword 0x0250), " \
           "error code 0x0000 (no error)" in out
    assert "node 4 (right front): not in FAULT (SWITCH ON DISABLED), nothing written" in out
    assert slaves.state(2) is ds402.State.SWITCH_ON_DISABLED
    assert slaves.cw_writes[2] == [0x0000, 0x0080]  # the rising edge of bit 7
    assert slaves.cw_writes[4] == []  # a node not in FAULT is left alone


def test_reset_refuses_a_node_that_does_not_answer_and_writes_nothing(
        slaves: Slaves, caplog: pytest.LogCaptureFixture) -> None:
    slaves.fault(1)
    with caplog.at_level(logging.WARNING):
        code, out = run(slaves, "reset", "1", "7", *FAST)
    assert code == 1
    assert len(out.splitlines()) == 1  # nothing but the error line...
    assert not [r for r in caplog.records if r.name.startswith("canopen")]  # ...not on stderr
    assert error_line(out) == ("Error: node 7: does not answer (no SDO response to 0x6041 "
                               "statusword within 0.2 s)")
    assert slaves.cw_writes[1] == []
    assert slaves.state(1) is ds402.State.FAULT


def test_reset_of_a_persisting_fault_exits_nonzero(slaves: Slaves) -> None:
    slaves.fault(1)

    def fault_again(msg: can.Message) -> None:  # the cause persists: FAULT again at once
        if msg.arbitration_id == 0x601 and bytes(msg.data[:6]) == b"\x2b\x40\x60\x00\x80\x00":
            slaves.inject_fault(1)
    slaves.hooks.append(fault_again)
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
