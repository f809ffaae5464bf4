"""NMT slave (COB-ID 0) of the drives: start, stop, pre-operational, the two resets, boot-up.

Reset node (0x81): application and communication objects back to their defaults, CiA 402
SWITCH ON DISABLED, faults cleared; reset communication (0x82): objects 0x1000-0x1FFF only;
both send the boot-up frame (0x700 + n, data 0x00) and enter PRE-OPERATIONAL. Start (0x01)
enters OPERATIONAL and (re)reads the PDO configuration; stop (0x02) STOPPED. Stop and reset
communication while the drive is enabled trigger the abort connection option (0x6007).
A reset restores the parameters last stored by 0x1010:1 = "save" (``Slave.saved``), as an
EPOS4 does. A reset node (and a power cycle) then makes the stored node id 0x2000 the drive's
CAN node id (boot-up and everything after it on the new id: the node renumbers it) and the
stored 0x2001 its active bit rate; the emulator's bus has one speed, so a bit rate other than
the bus's (if it has one) is reported, not applied.
"""

from __future__ import annotations

import logging

from stickslip_fw.bringup.params import BITRATES
from stickslip_fw.wire import nmt
from stickslip_fw.wire.ds402 import State

from stickslip_sim.drives.cia402.context import DriveContext
from stickslip_sim.drives.cia402.slave import Slave, nmt_state, set_nmt_state

log = logging.getLogger(__name__)

#: EPOS4 0x2001 code -> bit rate [kbit/s] ("auto": automatic detection)
BITRATE_KBIT: dict[int, str] = {code: kbit for kbit, code in BITRATES.items()}


def bitrate_matches(code: int, bus_bitrate: int | None) -> bool | None:
    """Whether a drive at 0x2001 ``code`` talks on a bus of ``bus_bitrate`` [bit/s] (None:
    the bus has no bit rate, a virtual one). Automatic detection (9) matches any."""
    if bus_bitrate is None:
        return None
    kbit = BITRATE_KBIT.get(code)
    return kbit == "auto" or (kbit is not None and int(kbit) * 1000 == bus_bitrate)


class Nmt:
    """The drives' NMT state machine and their resets."""

    def __init__(self, node: DriveContext) -> None:
        self.node = node

    def command(self, cmd: int, target: int) -> None:
        """NMT command ``cmd`` to node ``target`` (0: all)."""
        node = self.node
        slaves = node.slaves
        targets = list(slaves.values()) if target == 0 else (
            [slaves[target]] if target in slaves else [])
        for slave in targets:
            ds = slave.drive_state
            if not ds.powered:
                continue
            st = nmt_state(slave)
            if cmd == nmt.START:
                if st != nmt.OPERATIONAL:
                    node.pdo.load(slave)
                    ds.rx_pending.clear()
                    for p in ds.tpdos:
                        p.last_data = None
                        p.syncs = 0
                    set_nmt_state(slave, nmt.OPERATIONAL)
            elif cmd == nmt.STOP:
                if st != nmt.STOPPED:
                    node.states.abort_connection(slave)
                set_nmt_state(slave, nmt.STOPPED)
            elif cmd == nmt.ENTER_PRE_OPERATIONAL:
                set_nmt_state(slave, nmt.PRE_OPERATIONAL)
            elif cmd == nmt.RESET_NODE:
                self.reset_node(slave)
            elif cmd == nmt.RESET_COMMUNICATION:
                node.states.abort_connection(slave)
                self.boot(slave)
            else:
                node.dropped += 1
        node.pdo.route()

    def reset_node(self, slave: Slave) -> Slave:
        """Reset node (or power on): application objects back, the stored node id and bit
        rate made active, boot-up on the (new) id. Returns the drive as now."""
        self.reset_application(slave)
        slave = self.apply_stored_ids(slave)
        self.boot(slave)
        return slave

    def apply_stored_ids(self, slave: Slave) -> Slave:
        """0x2000 (as restored) becomes the CAN node id, 0x2001 the active bit rate."""
        node = self.node
        new = int(slave.value(0x2000))
        if new != slave.nid:
            if new in node.slaves or new == node.controller_id:
                log.error("drive %d: stored node id %d is taken on this bus: kept %d",
                          slave.nid, new, slave.nid)
            else:
                slave = node.renumber(slave, new)
                self.reset_application(slave)
        code = int(slave.value(0x2001))
        if code != slave.bitrate:
            slave.bitrate = code
            ok = bitrate_matches(code, node.bus_bitrate)
            kbit = BITRATE_KBIT.get(code, str(code))
            if ok is False:
                log.warning("drive %d: CAN bit rate %s kbit/s active, the bus runs at %d bit/s "
                            "(a real drive would be off the bus; the emulator still answers)",
                            slave.nid, kbit, node.bus_bitrate)
            else:
                log.info("drive %d: CAN bit rate %s active", slave.nid, kbit)
        return slave

    def boot(self, slave: Slave) -> None:
        """Initialisation (communication reset) -> boot-up frame -> PRE-OPERATIONAL;
        heartbeat from now."""
        set_nmt_state(slave, nmt.INITIALISING)
        self.reset_communication(slave)
        self.node.send(0x700 + slave.nid, bytes([nmt.INITIALISING]))
        set_nmt_state(slave, nmt.PRE_OPERATIONAL)
        self.node.heartbeat.restart_producer(slave)

    def _stored(self, slave: Slave) -> dict[tuple[int, int], int]:
        """Parameters the emulated drive has stored (its power-on values beside the EDS)."""
        node = self.node
        return {
            (0x1017, 0): round(node.heartbeat_period * 1000),
            (0x1016, 1): node.controller_id << 16,
            # serial number: the power-on node id, so a scan tells them apart (kept when the
            # drive renumbers: the same drive)
            (0x1018, 4): slave.wheel,
            (0x2000, 0): slave.wheel,  # node id at delivery (DIP switches); 0x2000 stores one
        }

    @staticmethod
    def _restore_saved(slave: Slave, indices: range) -> None:
        """The parameters stored by 0x1010 (``slave.saved``) within ``indices`` back."""
        for (index, sub), raw in slave.saved.items():
            if index in indices:
                slave.data_store.setdefault(index, {})[sub] = raw

    def reset_communication(self, slave: Slave) -> None:
        """Objects 0x1000-0x1FFF back to their power-on values; PDOs and consumer re-read."""
        for index in [i for i in slave.data_store if 0x1000 <= i <= 0x1FFF]:
            del slave.data_store[index]
        for (index, sub), v in self._stored(slave).items():
            if 0x1000 <= index <= 0x1FFF:
                slave.store(index, sub, v)
        self._restore_saved(slave, range(0x1000, 0x2000))
        self.node.pdo.load(slave)
        slave.drive_state.rx_pending.clear()
        self.node.heartbeat.configure_consumer(slave)

    def reset_application(self, slave: Slave) -> None:
        """Objects from 0x2000 back to their defaults; SWITCH ON DISABLED, no error."""
        for index in [i for i in slave.data_store if i >= 0x2000]:
            del slave.data_store[index]
        for (index, sub), v in self._stored(slave).items():
            if index >= 0x2000:
                slave.store(index, sub, v)
        self._restore_saved(slave, range(0x2000, 0x10000))
        ds = slave.drive_state
        ds.state = State.SWITCH_ON_DISABLED  # NOT READY TO SWITCH ON -> 1, automatic
        ds.last_cw = 0
        ds.error_register = 0
        ds.error_code = 0
        ds.cmd_limited = False
        self.node.states.react(slave)
