"""CiA 301 NMT: the state byte of heartbeats and boot-up, and the command specifiers.

The one definition of these numbers on our side, used by the cia402 master
(:mod:`stickslip_fw.profiles.cia402`), the CiA 402 drive emulator and ``stickslip drives``.
They are canopen's (``canopen.nmt.NMT_STATES`` / ``NMT_COMMANDS``; a test checks), kept
here as plain constants so that importing the firmware does not import canopen.
"""

from __future__ import annotations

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

# state byte (heartbeat 0x700 + node, toggle bit masked)
INITIALISING = 0  # also the boot-up frame's byte
STOPPED = 4
OPERATIONAL = 5
PRE_OPERATIONAL = 127

# command specifier (NMT frame, COB-ID 0: [command, node or 0 for all])
START = 0x01
STOP = 0x02
ENTER_PRE_OPERATIONAL = 0x80
RESET_NODE = 0x81
RESET_COMMUNICATION = 0x82

#: heartbeat state byte -> name, as a scan reports it (0 is the boot-up frame)
STATE_NAMES: dict[int, str] = {INITIALISING: "BOOT-UP", STOPPED: "STOPPED",
                               OPERATIONAL: "OPERATIONAL", PRE_OPERATIONAL: "PRE-OPERATIONAL"}
