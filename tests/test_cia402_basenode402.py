"""canopen's own CiA 402 master (``BaseNode402``) against the emulated EPOS4: the EDS has what
it needs (0x6502 for ``op_mode``, the PDO parameters it reads), the emulator serves them."""

from __future__ import annotations

import threading
import time
import uuid

import can
import canopen
import pytest
from canopen.profiles.p402 import BaseNode402
from stickslip_dbc import eds_path
from stickslip_fw.config import default_config
from stickslip_sim.harness.realtime import RealtimeEmulator


def test_eds_has_what_basenode402_and_the_boot_use() -> None:
    od = canopen.import_od(str(eds_path()), 2)
    for index in (0x1010, 0x1017, 0x606C, 0x60C2, 0x6502):
        assert index in od, hex(index)
    assert od[0x1017].default == 100  # [ms] what the emulator beats
    assert od[0x6502].default & (1 << 9)  # CST supported
    assert [i for i in range(0x1400, 0x1600) if i in od] == [0x1400, 0x1401, 0x1402, 0x1403]
    assert [i for i in range(0x1600, 0x1800) if i in od] == [0x1600, 0x1601, 0x1602, 0x1603]
    assert [i for i in range(0x1800, 0x1A00) if i in od] == [0x1800, 0x1801, 0x1802, 0x1803]
    assert [i for i in range(0x1A00, 0x1C00) if i in od] == [0x1A00, 0x1A01, 0x1A02, 0x1A03]
    assert od[0x1401][1].default == 0x80000302  # RPDO2..4, TPDO3/4: disabled by default
    assert od[0x1803][1].default == 0x80000482


@pytest.mark.slow
def test_basenode402_drives_an_emulated_node_through_its_state_machine() -> None:
    """Wall clock, threads (as canopen runs): generous timeouts, outcome-only assertions."""
    channel = f"bn402-{uuid.uuid4().hex}"
    net = canopen.Network()
    node = BaseNode402(2, str(eds_path()))
    net.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = 2.0
    node.TIMEOUT_SWITCH_OP_MODE = node.TIMEOUT_SWITCH_STATE_FINAL = 5.0
    node.TIMEOUT_SWITCH_STATE_SINGLE = node.TIMEOUT_CHECK_TPDO = 2.0
    net.connect(interface="virtual", channel=channel, receive_own_messages=False)
    ebus = can.Bus(interface="virtual", channel=channel)
    emu = RealtimeEmulator(default_config(), ebus, profile="cia402")
    stop = threading.Event()
    runner = threading.Thread(target=emu.run, kwargs={"stop_event": stop}, daemon=True)
    try:
        runner.start()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            try:
                node.sdo[0x1000].raw  # noqa: B018  # the drive is up
                break
            except canopen.SdoCommunicationError:
                time.sleep(0.01)
        node.sdo[0x1400][2].raw = 255  # RPDO1 (controlword) applied at once
        node.nmt.state = "PRE-OPERATIONAL"
        node.setup_402_state_machine()  # reads all 4 + 4 PDO configurations by SDO
        assert len(node.tpdo.map) == 4 and len(node.rpdo.map) == 4
        net.sync.start(0.01)  # TPDO1 (statusword) every SYNC
        node.nmt.state = "OPERATIONAL"
        assert node.is_op_mode_supported("CYCLIC SYNCHRONOUS TORQUE")  # 0x6502
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"  # was KeyError 0x6502
        assert node.sdo[0x6061].raw == 10 and node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED"
        assert node.sdo[0x6041].raw & 0x6F == 0x27
        node.state = "SWITCH ON DISABLED"
        assert node.state == "SWITCH ON DISABLED"
        assert node.sdo[0x1017].raw == 100
        assert isinstance(node.sdo[0x606C].raw, int)
        node.sdo[0x1010][1].raw = 0x65766173  # "save"
        assert node.sdo[0x1010][1].raw == 1
    finally:
        stop.set()
        net.sync.stop()
        runner.join(5)
        net.disconnect()
        ebus.shutdown()
