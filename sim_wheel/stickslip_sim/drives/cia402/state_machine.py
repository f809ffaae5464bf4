"""The CiA 402 device of each drive: state machine, setpoint, statusword, live objects.

The transitions are the firmware's table (:func:`stickslip_fw.wire.ds402.transition`, the
one the master's :func:`~stickslip_fw.wire.ds402.controlword_towards` walks). Every
controlword written (by SDO, or by an RPDO at its SYNC) is one command; fault reset acts on
the rising edge of bit 7. A change to a braking setpoint between SYNCs acts at once
(:meth:`DriveModel.apply_now`); torque starts only at a SYNC.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from stickslip_fw.wire import ds402
from stickslip_fw.wire.ds402 import State

from stickslip_sim.drives.cia402.context import DriveContext
from stickslip_sim.drives.cia402.emcy import EMCY_COMMUNICATION
from stickslip_sim.drives.cia402.slave import Slave
from stickslip_sim.drives.model import DriveMode

log = logging.getLogger(__name__)

_ENABLED = (State.SWITCHED_ON, State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)


class StateMachines:
    """The CiA 402 state machine of every drive and what it commands its DriveModel."""

    def __init__(self, node: DriveContext) -> None:
        self.node = node

    def set_state(self, slave: Slave, new: State) -> None:
        """Enter ``new`` (a fault reset clears the error) and react at once if braking."""
        ds = slave.drive_state
        old = ds.state
        if new is old:
            return
        if old is State.FAULT and new is State.SWITCH_ON_DISABLED:
            self.node.emcy.clear(slave)  # transition 15: fault reset
        ds.state = new
        log.debug("drive %d: %s -> %s", slave.nid, old.name, new.name)
        self.react(slave)

    def on_controlword(self, slave: Slave, cw: int) -> None:
        """A controlword written: one command of the state machine."""
        ds = slave.drive_state
        prev, ds.last_cw = ds.last_cw, cw
        self.set_state(slave, ds402.transition(ds.state, cw, prev, slave.value(0x605A)))

    def fault(self, slave: Slave, code: int) -> None:
        """Transitions 13 + 14: FAULT REACTION ACTIVE (the brake engages) -> FAULT."""
        self.node.emcy.error(slave, code)
        self.set_state(slave, State.FAULT)

    def end_quick_stop(self, slave: Slave) -> None:
        """At a SYNC: with 0x605A 0..4 a quick stop ends in SWITCH ON DISABLED (12)."""
        if (slave.drive_state.state is State.QUICK_STOP_ACTIVE
                and not 5 <= slave.value(0x605A) <= 8):
            self.set_state(slave, State.SWITCH_ON_DISABLED)

    def abort_connection(self, slave: Slave, lost: bool = False) -> None:
        """The abort connection option 0x6007 (heartbeat lost, NMT stop, reset communication).

        For NMT events it acts only while the drive is enabled (switched on or beyond).
        """
        ds = slave.drive_state
        if not lost and ds.state not in _ENABLED:
            return
        option = slave.value(0x6007)
        if option == 1:
            if lost:
                self.set_state(slave, State.FAULT)  # the error (0x8130) is raised already
            else:
                self.fault(slave, EMCY_COMMUNICATION)
        elif option in (2, 3):
            cw = ds402.CW_DISABLE_VOLTAGE if option == 2 else ds402.CW_QUICK_STOP
            self.set_state(slave, ds402.transition(ds.state, cw, cw, slave.value(0x605A)))

    def setpoint(self, slave: Slave) -> tuple[float, bool, DriveMode, bool]:
        """(wheel torque [Nm], power stage on, mode, clamped to 0x6072) for the state now."""
        ds = slave.drive_state
        if ds.state is State.OPERATION_ENABLED:
            if slave.value(0x6060) == ds402.MODE_CST:
                pm = slave.value(0x6071)
                mx = slave.value(0x6072)
                c = max(-mx, min(mx, pm))
                return self.node.scale.to_wheel(c), True, DriveMode.TORQUE, c != pm
            return 0.0, True, DriveMode.HOLD, False
        if ds.state is State.QUICK_STOP_ACTIVE:
            return 0.0, True, DriveMode.HOLD, False
        return 0.0, False, DriveMode.HOLD, False  # power stage off, holding brake

    def react(self, slave: Slave) -> None:
        """Between SYNCs: a braking setpoint acts at once; torque waits for the next SYNC."""
        torque, enable, mode, _ = self.setpoint(slave)
        if mode is DriveMode.TORQUE:
            return
        slave.drive_state.cmd_limited = False
        node = self.node
        node.drives[slave.wheel].apply_now(torque, enable, mode, node.plant.t)

    def statusword(self, slave: Slave) -> int:
        """0x6041 of the state now (warning, internal limit, CST drive follows)."""
        ds = slave.drive_state
        oe = ds.state is State.OPERATION_ENABLED
        cst = oe and slave.value(0x6060) == ds402.MODE_CST
        sw = ds402.statusword(
            ds.state,
            warning=bool(ds.error_register) and ds.state not in (State.FAULT,
                                                                 State.FAULT_REACTION_ACTIVE),
            internal_limit=cst and (ds.cmd_limited or ds.model_limited),
        )
        if cst:
            sw |= ds402.SW_DRIVE_FOLLOWS
        return sw

    def reader(self, slave: Slave) -> Callable[..., Any]:
        """The read callback of ``slave``'s live objects (statusword, position, torque...)."""
        node = self.node
        n = slave.wheel

        def read(index: int, subindex: int, od: Any) -> Any:
            if index == 0x6041:
                return self.statusword(slave)
            if index == 0x6064:
                plant = node.plant
                return node.drives[n].count(plant.theta(n) + plant.omega(n) * node.sample_lead)
            if index == 0x6077:
                return node.scale.to_per_mille(node.drives[n].last_torque)
            if index == 0x606C:  # [rpm] of the motor shaft: the wheel's speed x gear ratio
                return round(node.plant.omega(n) * node.scale.gear_ratio * 60.0 / (2 * math.pi))
            if index == 0x6061:
                return slave.value(0x6060)
            if index == 0x1001:
                return slave.drive_state.error_register
            if index == 0x603F:
                return slave.drive_state.error_code
            return None

        return read
