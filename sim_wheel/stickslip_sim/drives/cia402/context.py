"""What the services of :mod:`stickslip_sim.drives.cia402` need of each other and of the node.

Each service (NMT, SDO, PDO, heartbeat, EMCY, CiA 402 state machine) is given a
:class:`DriveContext`, implemented by :class:`~stickslip_sim.drives.cia402.node.
Cia402DriveEmulatorNode`; the services it calls are seen through the small protocols below.
This module imports nothing from the services, so the services import no one but it and
:mod:`~stickslip_sim.drives.cia402.slave`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import canopen
from stickslip_fw.wire.ds402 import TorqueScale

from stickslip_sim.drives.cia402.slave import Slave
from stickslip_sim.drives.model import DriveModel
from stickslip_sim.plants.base import Plant


class EmcyService(Protocol):
    """The EMCY producer: the error register and 0x1001/0x603F with an EMCY frame."""

    def error(self, slave: Slave, code: int) -> None: ...

    def clear(self, slave: Slave) -> None: ...


class StateService(Protocol):
    """The CiA 402 state machines."""

    def on_controlword(self, slave: Slave, cw: int) -> None: ...

    def abort_connection(self, slave: Slave, lost: bool = False) -> None: ...

    def react(self, slave: Slave) -> None: ...


class PdoService(Protocol):
    """The PDOs and the routing of SYNC and RPDO COB-IDs."""

    def load(self, slave: Slave) -> None: ...

    def route(self) -> None: ...


class HeartbeatService(Protocol):
    """The heartbeat producers and consumers."""

    def restart_producer(self, slave: Slave) -> None: ...

    def configure_consumer(self, slave: Slave) -> None: ...


class DriveContext(Protocol):
    """The node as its services see it: time, the drives, the frame sink, the other services
    and the counters they keep."""

    commands: int  # RPDOs taken
    dropped: int  # malformed or unacceptable frames addressed to the drives

    @property
    def t(self) -> float: ...

    @property
    def slaves(self) -> Mapping[int, Slave]: ...

    @property
    def drives(self) -> Mapping[int, DriveModel]: ...

    @property
    def plant(self) -> Plant: ...

    @property
    def scale(self) -> TorqueScale: ...

    @property
    def network(self) -> canopen.Network: ...

    @property
    def heartbeat_period(self) -> float: ...

    @property
    def bus_bitrate(self) -> int | None: ...

    def renumber(self, slave: Slave, new: int) -> Slave: ...

    @property
    def controller_id(self) -> int: ...

    @property
    def sample_lead(self) -> float: ...

    @property
    def emcy(self) -> EmcyService: ...

    @property
    def states(self) -> StateService: ...

    @property
    def pdo(self) -> PdoService: ...

    @property
    def heartbeat(self) -> HeartbeatService: ...

    def send(self, can_id: int, data: bytes) -> None: ...
