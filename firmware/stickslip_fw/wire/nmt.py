"""CiA 301 NMT: the state byte of heartbeats and boot-up, and the command specifiers.

canopen's tables (``canopen.nmt.NMT_STATES`` / ``NMT_COMMANDS``) under the names the cia402
master (:mod:`stickslip_fw.profiles.cia402`), the CiA 402 drive emulator and
``stickslip drives`` use.
"""

from __future__ import annotations

from canopen.nmt import NMT_COMMANDS, NMT_STATES

__all__ = [
    "ENTER_PRE_OPERATIONAL",
    "INITIALISING",
    "OPERATIONAL",
    "PRE_OPERATIONAL",
    "RESET_COMMUNICATION",
    "RESET_NODE",
    "START",
    "STATE_NAMES",
    "STOP",
    "STOPPED",
]

_STATE = {name: code for code, name in NMT_STATES.items()}

# state byte (heartbeat 0x700 + node, toggle bit masked)
INITIALISING: int = _STATE["INITIALISING"]  # also the boot-up frame's byte
STOPPED: int = _STATE["STOPPED"]
OPERATIONAL: int = _STATE["OPERATIONAL"]
PRE_OPERATIONAL: int = _STATE["PRE-OPERATIONAL"]

# command specifier (NMT frame, COB-ID 0: [command, node or 0 for all])
START: int = NMT_COMMANDS["OPERATIONAL"]
STOP: int = NMT_COMMANDS["STOPPED"]
ENTER_PRE_OPERATIONAL: int = NMT_COMMANDS["PRE-OPERATIONAL"]
RESET_NODE: int = NMT_COMMANDS["RESET"]
RESET_COMMUNICATION: int = NMT_COMMANDS["RESET COMMUNICATION"]

#: heartbeat state byte -> name, as a scan reports it (canopen's; 0 is the boot-up frame)
STATE_NAMES: dict[int, str] = {code: name for code, name in NMT_STATES.items()
                               if code in (STOPPED, OPERATIONAL, PRE_OPERATIONAL)} | {
    INITIALISING: "BOOT-UP"}
