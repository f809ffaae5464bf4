"""PDO mapping, RPDOs and TPDOs of the drives, and the routing of SYNC and RPDO COB-IDs.

The configuration is read from the object dictionary (0x1400/0x1600 RPDO, 0x1800/0x1A00 TPDO)
at NMT start and on every write of it. Synchronous RPDOs (types 0..240) wait for the next SYNC,
254/255 are written at once; TPDOs of type 1..240 go out every n-th SYNC (counted per TPDO
from NMT start or its last reconfiguration), type 0 at a SYNC when their data changed, 254/255
when their data changed, checked after every received frame (inhibit time and event timer are
not modelled). PDOs are sent and received only in OPERATIONAL.
"""

from __future__ import annotations

import logging

from canopen.sdo.exceptions import SdoAbortedError
from stickslip_fw.wire import nmt

from stickslip_sim.drives.cia402.context import DriveContext
from stickslip_sim.drives.cia402.slave import PDO_INVALID, Pdo, Slave, nmt_state

log = logging.getLogger(__name__)


def _read_pdos(slave: Slave, comm_base: int) -> list[Pdo]:
    od = slave.object_dictionary
    out = []
    for k in range(512):
        comm = comm_base + k
        if comm not in od:
            continue
        cob = slave.value(comm, 1)
        n = slave.value(comm + 0x200, 0)
        entries = []
        for s in range(1, n + 1):
            e = slave.value(comm + 0x200, s)
            entries.append((e >> 16, (e >> 8) & 0xFF, (e & 0xFF) // 8))
        out.append(Pdo(k + 1, cob & 0x7FF, not cob & PDO_INVALID, slave.value(comm, 2),
                       entries))
    return out


class Pdos:
    """The PDOs of every drive and the COB-ID routing of SYNC and RPDOs."""

    def __init__(self, node: DriveContext) -> None:
        self.node = node
        self.sync_ids: set[int] = set()
        self.rpdo_ids: dict[int, list[tuple[Slave, Pdo]]] = {}

    def load(self, slave: Slave) -> None:
        """Read the PDO configuration of ``slave`` from its object dictionary."""
        ds = slave.drive_state
        old = {p.number: p for p in ds.tpdos}
        ds.rpdos = _read_pdos(slave, 0x1400)
        ds.tpdos = _read_pdos(slave, 0x1800)
        for p in ds.tpdos:
            q = old.get(p.number)
            if q is not None and q.same_config(p):  # unchanged: keeps its SYNC phase
                p.last_data, p.syncs = q.last_data, q.syncs
        numbers = {p.number for p in ds.rpdos if p.valid}
        ds.rx_pending = {k: v for k, v in ds.rx_pending.items() if k in numbers}

    def route(self) -> None:
        """Rebuild the SYNC and RPDO lookup tables from the object dictionaries."""
        self.sync_ids = set()
        self.rpdo_ids = {}
        for slave in self.node.slaves.values():
            if not slave.drive_state.powered:
                continue
            self.sync_ids.add(slave.value(0x1005) & 0x7FF)
            for p in slave.drive_state.rpdos:
                if p.valid:
                    self.rpdo_ids.setdefault(p.cob_id, []).append((slave, p))

    def received(self, fid: int, data: bytes, plain: bool) -> None:
        """An RPDO frame on COB-ID ``fid`` (every drive it is mapped to)."""
        node = self.node
        for slave, p in self.rpdo_ids[fid]:
            if not plain or nmt_state(slave) != nmt.OPERATIONAL or len(data) != p.length:
                node.dropped += 1
                continue
            node.commands += 1
            if p.trans_type <= 240:
                slave.drive_state.rx_pending[p.number] = data  # written at the next SYNC
            else:
                self.write(slave, p, data)

    def write(self, slave: Slave, p: Pdo, data: bytes) -> None:
        """Write an RPDO's data into the mapped objects (each refused one is dropped)."""
        pos = 0
        for index, sub, nbytes in p.entries:
            try:
                slave.set_data(index, sub, data[pos:pos + nbytes], check_writable=True)
            except SdoAbortedError as exc:
                self.node.dropped += 1
                log.debug("drive %d: RPDO%d 0x%04X:%d refused: %s", slave.nid, p.number,
                          index, sub, exc)
            pos += nbytes

    def write_pending(self, slave: Slave) -> None:
        """At a SYNC: the synchronous RPDOs received since the previous one, in PDO order."""
        ds = slave.drive_state
        pending, ds.rx_pending = ds.rx_pending, {}
        by_number = {p.number: p for p in ds.rpdos}
        for number in sorted(pending):
            self.write(slave, by_number[number], pending[number])

    @staticmethod
    def _data(slave: Slave, p: Pdo) -> bytes:
        return b"".join(bytes(slave.get_data(i, s)) for i, s, _ in p.entries)

    def send_events(self) -> None:
        """Event-driven TPDOs (254/255) whose data changed."""
        node = self.node
        for slave in node.slaves.values():
            if nmt_state(slave) != nmt.OPERATIONAL or not slave.drive_state.powered:
                continue
            for p in slave.drive_state.tpdos:
                if p.valid and p.trans_type >= 254:
                    data = self._data(slave, p)
                    if data != p.last_data:
                        p.last_data = data
                        node.send(p.cob_id, data)

    def send_synchronous(self, slave: Slave) -> None:
        """At a SYNC: the TPDOs of type 0 (if changed) and 1..240 (every n-th SYNC)."""
        node = self.node
        for p in slave.drive_state.tpdos:
            if not p.valid or p.trans_type > 240:
                continue
            p.syncs += 1
            if p.trans_type == 0:
                data = self._data(slave, p)
                if data != p.last_data:
                    p.last_data = data
                    node.send(p.cob_id, data)
            elif p.syncs % p.trans_type == 0:
                data = self._data(slave, p)
                p.last_data = data
                node.send(p.cob_id, data)
