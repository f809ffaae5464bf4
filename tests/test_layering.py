"""Who may import whom (design.md): the firmware never imports the simulator or the tools, the
pure core imports neither ``can`` nor a clock; shared definitions live on the firmware side."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from stickslip_fw.wire import drive_status
from stickslip_fw.wire.codec import Codec

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_firmware_never_imports_sim_or_tools() -> None:
    bad = {str(p.relative_to(ROOT)): sorted(_imports(p) & {"stickslip_sim", "stickslip_cli"})
           for p in (ROOT / "firmware").rglob("*.py")}
    assert {k: v for k, v in bad.items() if v} == {}


def test_core_is_pure() -> None:
    bad = {str(p.relative_to(ROOT)): sorted(_imports(p) & {"can", "time", "threading"})
           for p in (ROOT / "firmware" / "stickslip_fw" / "core").rglob("*.py")}
    assert {k: v for k, v in bad.items() if v} == {}


def test_drive_status_bits_are_the_dbc_comment() -> None:
    """DRIVE_FEEDBACK status: 'Bit 0 enabled, bit 1 fault, bit 2 command timeout ..., bit 3
    torque limited' in the DBC; the one definition of the bits says the same."""
    sig = Codec().db.get_message_by_name("DRIVE_FEEDBACK_1").get_signal_by_name("status")
    text = str(sig.comment).lower()
    bits = {int(b): what for b, what in re.findall(r"bit (\d) ([a-z ]+?)(?: \(|,|$)", text)}
    assert bits == {0: "enabled", 1: "fault", 2: "command timeout", 3: "torque limited"}
    assert drive_status.STATUS_ENABLED == 1 << 0
    assert drive_status.STATUS_FAULT == 1 << 1
    assert drive_status.STATUS_TIMEOUT == 1 << 2
    assert drive_status.STATUS_TORQUE_LIMITED == 1 << 3


def test_nmt_numbers_are_canopens() -> None:
    """Our one table of NMT numbers (kept free of a canopen import) is canopen's."""
    from canopen.nmt import NMT_COMMANDS, NMT_STATES
    from stickslip_fw.wire import nmt

    for name, value in (("INITIALISING", nmt.INITIALISING), ("STOPPED", nmt.STOPPED),
                        ("OPERATIONAL", nmt.OPERATIONAL),
                        ("PRE-OPERATIONAL", nmt.PRE_OPERATIONAL)):
        assert NMT_STATES[value] == name
    assert (NMT_COMMANDS["OPERATIONAL"], NMT_COMMANDS["STOPPED"], NMT_COMMANDS["PRE-OPERATIONAL"],
            NMT_COMMANDS["RESET"], NMT_COMMANDS["RESET COMMUNICATION"]) == (
        nmt.START, nmt.STOP, nmt.ENTER_PRE_OPERATIONAL, nmt.RESET_NODE, nmt.RESET_COMMUNICATION)


def test_harnesses_do_not_ask_which_drive_protocol() -> None:
    """Both ends of a protocol come from stickslip_sim.drives.protocol: no harness compares the
    profile's name or checks an emulator node's class."""
    from stickslip_fw.profiles.base import PROFILES
    from stickslip_sim.drives.protocol import PROTOCOLS

    assert tuple(PROTOCOLS) == PROFILES
    pat = re.compile(r"profile\s*[!=]=\s*['\"]|isinstance\([^)]*(DriveEmulatorNode|Cia402Drive)")
    bad = [f"{p.relative_to(ROOT)}:{i}" for d in ("sim_wheel", "tools")
           for p in (ROOT / d).rglob("*.py")
           for i, line in enumerate(p.read_text().splitlines(), 1) if pat.search(line)]
    assert bad == []
