"""SDO server (0x600 + n / 0x580 + n): canopen's, with the emulator's checks and write hooks.

Values are checked: read-only objects, sizes, ranges (0x6007 0..3, 0x605A 0..8, 0x1019 0 or
2..240, PDO transmission types 0..240, 254, 255), and PDO mapping as CiA 301 has it: a mapping
is changed only while its PDO is disabled (COB-ID bit 31) and with sub 0 = 0 (else abort
0x08000022), entries must be PDO-mappable objects of the right direction and size
(0x06040041), at most 64 bits (0x06040042); a valid PDO's COB-ID cannot change (0x06090030).
"""

from __future__ import annotations

import struct
from typing import Any

from canopen import objectdictionary
from canopen.sdo.exceptions import SdoAbortedError
from stickslip_fw.wire import nmt

from stickslip_sim.drives.cia402.context import DriveContext
from stickslip_sim.drives.cia402.nmt import BITRATE_KBIT
from stickslip_sim.drives.cia402.slave import (
    ABORT_COMMAND,
    ABORT_NOT_IN_OD,
    ABORT_NOT_MAPPABLE,
    ABORT_PDO_LENGTH,
    ABORT_RANGE,
    ABORT_STATE,
    NUMBER_TYPES,
    PDO_INVALID,
    Slave,
    nmt_state,
    od_entry,
)

#: 0x6060 values an EPOS4 takes (PPM, PVM, HMM, CSP, CSV, CST); others abort (range)
EPOS4_MODES = frozenset({0, 1, 3, 6, 8, 9, 10})  # (0: no mode)
#: 0x1010 store parameters: the signature "save" (CiA 301), any other value aborts
STORE_SIGNATURE = 0x65766173
#: 0x2001 CAN bit rate codes an EPOS4 takes (0 1M, 1 800k, 2 500k, 3 250k, 4 125k, 6 50k,
#: 7 20k, 9 automatic detection)
BITRATE_CODES = frozenset(BITRATE_KBIT)
#: objects a store does not save: commands, and the store object itself
_NOT_SAVED = frozenset({0x6040, 0x6071, 0x1010})
ABORT_STORE = 0x08000020  # data cannot be transferred or stored


class SdoServer:
    """Serves SDO requests through canopen; checks and acts on every write."""

    def __init__(self, node: DriveContext) -> None:
        self.node = node

    def request(self, slave: Slave, fid: int, data: bytes, plain: bool) -> None:
        """An SDO request frame to ``slave`` (answered in PRE-OPERATIONAL and OPERATIONAL)."""
        node = self.node
        if (not plain or len(data) != 8 or not slave.drive_state.powered
                or nmt_state(slave) not in (nmt.PRE_OPERATIONAL, nmt.OPERATIONAL)):
            node.dropped += 1
            return
        try:
            node.network.notify(fid, bytearray(data), node.t)
        except Exception:  # canopen's server fails on a segment with no transfer
            node.dropped += 1
            node.send(0x580 + slave.nid, struct.pack("<BHBL", 0x80, 0, 0, ABORT_COMMAND))

    # ------------------------------------------------------------------ checks

    def validate(self, slave: Slave, index: int, sub: int, obj: Any, data: bytes) -> None:
        """Abort (SdoAbortedError) a write the drive refuses."""
        if obj.data_type not in NUMBER_TYPES:
            return
        value: int = obj.decode_raw(data)
        if index == 0x6007 and not 0 <= value <= 3:
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x6060 and value not in EPOS4_MODES:
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x605A and not 0 <= value <= 8:
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x1019 and (value == 1 or value > 240):
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x1005 and value & ((1 << 30) | (1 << 29)):
            raise SdoAbortedError(ABORT_RANGE)  # no SYNC producer, no 29-bit ids
        if index == 0x1014 and value & (1 << 29):
            raise SdoAbortedError(ABORT_RANGE)
        if index == 0x1010 and value != STORE_SIGNATURE:
            raise SdoAbortedError(ABORT_STORE)  # only the "save" signature stores
        if index == 0x2001 and value not in BITRATE_CODES:
            raise SdoAbortedError(ABORT_RANGE)
        if 0x1400 <= index <= 0x15FF or 0x1800 <= index <= 0x19FF:
            self._validate_comm(slave, index, sub, value)
        elif 0x1600 <= index <= 0x17FF or 0x1A00 <= index <= 0x1BFF:
            self._validate_mapping(slave, index, sub, value)

    @staticmethod
    def _validate_comm(slave: Slave, index: int, sub: int, value: int) -> None:
        if sub == 1:
            if value & (1 << 29):
                raise SdoAbortedError(ABORT_RANGE)
            cur = slave.value(index, 1)
            if not cur & PDO_INVALID and not value & PDO_INVALID and (
                    (cur & 0x7FF) != (value & 0x7FF)):
                raise SdoAbortedError(ABORT_RANGE)  # change the COB-ID of a disabled PDO only
        elif sub == 2 and not (value <= 240 or value in (254, 255)):
            raise SdoAbortedError(ABORT_RANGE)

    def _validate_mapping(self, slave: Slave, index: int, sub: int, value: int) -> None:
        rx = index < 0x1A00
        comm = index - 0x200
        if not slave.value(comm, 1) & PDO_INVALID:
            raise SdoAbortedError(ABORT_STATE)  # disable the PDO (COB-ID bit 31) first
        if sub == 0:
            if value > 8:
                raise SdoAbortedError(ABORT_RANGE)
            bits = 0
            for k in range(1, value + 1):
                bits += self._check_entry(slave, rx, slave.value(index, k))
            if bits > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
        else:
            if slave.value(index, 0) != 0:
                raise SdoAbortedError(ABORT_STATE)  # set sub 0 to 0 first
            if value:
                self._check_entry(slave, rx, value)

    @staticmethod
    def _check_entry(slave: Slave, rx: bool, entry: int) -> int:
        """Bits of a mapping entry ``index << 16 | sub << 8 | bits``; aborts if not mappable."""
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        od = slave.object_dictionary
        if index not in od:
            raise SdoAbortedError(ABORT_NOT_IN_OD)
        obj = od[index]
        if not isinstance(obj, objectdictionary.ODVariable):
            if sub not in obj:
                raise SdoAbortedError(ABORT_NOT_IN_OD)
            obj = obj[sub]
        elif sub != 0:
            raise SdoAbortedError(ABORT_NOT_IN_OD)
        if (not obj.pdo_mappable or obj.data_type not in NUMBER_TYPES or bits != len(obj)
                or bits % 8 or (rx and not obj.writable) or (not rx and not obj.readable)):
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        return bits

    @staticmethod
    def save(slave: Slave) -> None:
        """Store parameters (0x1010:1 = "save"): every writable parameter set now, restored
        by every later reset (the node id 0x2000 and bit rate 0x2001 included)."""
        saved = {}
        for index, subs in slave.data_store.items():
            for sub, raw in subs.items():
                if index not in _NOT_SAVED and od_entry(slave.object_dictionary, index,
                                                        sub).writable:
                    saved[index, sub] = raw
        slave.saved = saved

    # ------------------------------------------------------------------ hooks

    def written(self, slave: Slave, index: int, sub: int) -> None:
        """Act on a stored write (controlword, mode, heartbeat, SYNC and PDO parameters)."""
        node = self.node
        if index == 0x6040:
            node.states.on_controlword(slave, slave.value(0x6040))
        elif index == 0x6060:
            node.states.react(slave)  # leaving CST in OPERATION ENABLED holds at once
        elif index == 0x1010:
            self.save(slave)
            slave.store(0x1010, sub, 1)  # reads the capability: 1 = saves on command
        elif index == 0x1017:
            node.heartbeat.restart_producer(slave)
        elif index == 0x1016:
            node.heartbeat.configure_consumer(slave)
        elif index == 0x1005:
            node.pdo.route()
        elif 0x1400 <= index <= 0x1BFF:
            node.pdo.load(slave)
            node.pdo.route()
