"""EMCY producer (0x1014, default 0x080 + node): error code u16, error register u8, 5 zeros."""

from __future__ import annotations

import struct

from stickslip_fw.wire import nmt

from stickslip_sim.drives.cia402.context import DriveContext
from stickslip_sim.drives.cia402.slave import PDO_INVALID, Slave, nmt_state

EMCY_HEARTBEAT = 0x8130  # CiA 301: life guard error or heartbeat error
EMCY_COMMUNICATION = 0x8100  # CiA 301: communication, generic (NMT stop / reset while enabled)
ERR_GENERIC = 0x01
ERR_CURRENT = 0x02
ERR_VOLTAGE = 0x04
ERR_TEMPERATURE = 0x08
ERR_COMMUNICATION = 0x10


def error_class_bit(code: int) -> int:
    """The error register bit (0x1001) of an EMCY error code's class, besides generic."""
    return {0x2: ERR_CURRENT, 0x3: ERR_VOLTAGE, 0x4: ERR_TEMPERATURE,
            0x8: ERR_COMMUNICATION}.get(code >> 12, 0)


class Emcy:
    """Errors of the drives: 0x603F / 0x1001 and the EMCY frames that report them."""

    def __init__(self, node: DriveContext) -> None:
        self.node = node
        self.sent = 0  # EMCY frames sent

    def error(self, slave: Slave, code: int) -> None:
        """Raise error ``code`` (0x603F, the error register's bits) and send its EMCY."""
        ds = slave.drive_state
        ds.error_code = code
        ds.error_register |= ERR_GENERIC | error_class_bit(code)
        self.send(slave, code)

    def clear(self, slave: Slave) -> None:
        """Clear the error; the EMCY "error reset" (code 0) if there was one."""
        ds = slave.drive_state
        had = ds.error_register or ds.error_code
        ds.error_code = 0
        ds.error_register = 0
        if had:
            self.send(slave, 0x0000)

    def send(self, slave: Slave, code: int) -> None:
        """The EMCY frame of ``code`` (not when the EMCY is invalid or the drive is STOPPED)."""
        cob = slave.value(0x1014)
        if cob & PDO_INVALID or nmt_state(slave) == nmt.STOPPED:
            return
        self.node.send(cob & 0x7FF, struct.pack("<HB5s", code, slave.drive_state.error_register,
                                                b""))
        self.sent += 1
