"""Heartbeat producer (0x700 + node, NMT state byte, every 0x1017 ms) and consumer (0x1016).

The consumer (0x1016 sub 1 = node id << 16 | time ms) starts monitoring at the first heartbeat
of that node received after 0x1016 was set; no heartbeat for longer than the time: EMCY
0x8130 and the abort connection option 0x6007. A heartbeat coming back re-arms it (and,
outside FAULT, clears the error).
"""

from __future__ import annotations

import logging
import math

from stickslip_fw.wire.ds402 import State

from stickslip_sim.drives.cia402.context import DriveContext
from stickslip_sim.drives.cia402.emcy import EMCY_HEARTBEAT
from stickslip_sim.drives.cia402.slave import EPS_T, Slave, nmt_state

log = logging.getLogger(__name__)


class Heartbeats:
    """The drives' heartbeat producers and consumers."""

    def __init__(self, node: DriveContext) -> None:
        self.node = node

    def restart_producer(self, slave: Slave) -> None:
        """(Re)start the producer from 0x1017, counting from now."""
        ds = slave.drive_state
        ds.hb_period = slave.value(0x1017) / 1000.0
        ds.next_hb = self.node.t + ds.hb_period if ds.hb_period > 0 else math.inf

    def produce(self, t: float) -> None:
        """The heartbeats due at ``t`` [s] (a drive that fell behind skips ahead, no burst)."""
        for n, slave in self.node.slaves.items():
            ds = slave.drive_state
            if not ds.powered or ds.hb_period <= 0 or t + EPS_T < ds.next_hb:
                continue
            self.node.send(0x700 + n, bytes([nmt_state(slave)]))
            ds.next_hb += ds.hb_period
            if ds.next_hb <= t + EPS_T:
                ds.next_hb = t + ds.hb_period

    def configure_consumer(self, slave: Slave) -> None:
        """Read 0x1016 sub 1; monitoring starts at the next heartbeat received."""
        ds = slave.drive_state
        v = slave.value(0x1016, 1)
        ds.cons_node = (v >> 16) & 0x7F
        ds.cons_time = (v & 0xFFFF) / 1000.0
        ds.cons_last = None
        ds.cons_lost = False

    def received(self, node_id: int) -> None:
        """A heartbeat of ``node_id`` was heard now."""
        node = self.node
        for slave in node.slaves.values():
            ds = slave.drive_state
            if not ds.powered or ds.cons_time <= 0 or ds.cons_node != node_id:
                continue
            ds.cons_last = node.t
            if ds.cons_lost:
                ds.cons_lost = False
                if ds.state is not State.FAULT and ds.error_code == EMCY_HEARTBEAT:
                    node.emcy.clear(slave)

    def check_consumers(self, t: float) -> None:
        """At ``t`` [s]: a monitored heartbeat that is overdue is lost (EMCY, 0x6007)."""
        node = self.node
        for slave in node.slaves.values():
            ds = slave.drive_state
            if (not ds.powered or ds.cons_time <= 0 or ds.cons_last is None or ds.cons_lost
                    or t - ds.cons_last <= ds.cons_time + EPS_T):
                continue
            ds.cons_lost = True
            log.info("drive %d: heartbeat of node %d lost", slave.nid, ds.cons_node)
            node.emcy.error(slave, EMCY_HEARTBEAT)
            node.states.abort_connection(slave, lost=True)
