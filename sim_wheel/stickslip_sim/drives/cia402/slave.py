"""One emulated drive's canopen ``LocalNode`` and its state beside the object dictionary.

Everything here is on canopen's public API (``LocalNode.get_data``/``data_store``, the object
dictionary's ``od[index][sub]``, ``Network``) except setting a LocalNode's NMT state, for
which canopen has no public way without side effects: :func:`set_nmt_state` is that one access.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import canopen
from canopen import objectdictionary
from canopen.nmt import NMT_STATES
from canopen.sdo.exceptions import SdoAbortedError
from stickslip_fw.wire.ds402 import State

PDO_INVALID = 1 << 31  # COB-ID bit 31: the PDO (or EMCY) is not valid
EPS_T = 1e-9  # [s] time comparisons

# SDO abort codes (CiA 301)
ABORT_RANGE = 0x06090030
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_STATE = 0x08000022
ABORT_NOT_IN_OD = 0x06020000
ABORT_NO_SUBINDEX = 0x06090011
ABORT_READ_ONLY = 0x06010002
ABORT_LENGTH = 0x06070010
ABORT_COMMAND = 0x05040001  # client/server command specifier not valid or unknown

NUMBER_TYPES = objectdictionary.NUMBER_TYPES
_NMT_STATE_OF_NAME = {name: code for code, name in NMT_STATES.items()}


class OutboxBus:
    """What canopen's ``Network`` needs of a bus: ``send()`` appends to the outbox."""

    channel_info = "cia402 emulator outbox"

    def __init__(self, outbox: list[can.Message]) -> None:
        self.outbox = outbox

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.outbox.append(msg)

    def send_periodic(self, *args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("no periodic tasks in the cia402 emulator (heartbeats are its own)")

    def shutdown(self) -> None:
        pass


@dataclass
class Pdo:
    """One PDO as configured in the object dictionary."""

    number: int  # 1-based
    cob_id: int  # 11-bit
    valid: bool
    trans_type: int
    entries: list[tuple[int, int, int]]  # (index, subindex, bytes)
    last_data: bytes | None = None  # TPDO: last sent (for event-driven types)
    syncs: int = 0  # TPDO: SYNCs since it was configured or NMT start (every n-th)

    def same_config(self, other: Pdo) -> bool:
        return (self.cob_id, self.valid, self.trans_type, self.entries) == (
            other.cob_id, other.valid, other.trans_type, other.entries)

    @property
    def length(self) -> int:
        return sum(e[2] for e in self.entries)


@dataclass
class DriveState:
    """The emulated drive's state beside its object dictionary."""

    powered: bool = False
    state: State = State.NOT_READY_TO_SWITCH_ON
    last_cw: int = 0
    error_register: int = 0
    error_code: int = 0
    cmd_limited: bool = False  # the setpoint in force is clamped to 0x6072
    model_limited: bool = False  # the DriveModel clipped since the previous SYNC
    rpdos: list[Pdo] = field(default_factory=list)
    tpdos: list[Pdo] = field(default_factory=list)
    rx_pending: dict[int, bytes] = field(default_factory=dict)  # RPDO number -> data
    hb_period: float = 0.0  # [s] producer, 0 = off
    next_hb: float = math.inf  # [s]
    cons_node: int = 0
    cons_time: float = 0.0  # [s], 0 = off
    cons_last: float | None = None  # [s] latest heartbeat received (None: not started)
    cons_lost: bool = False


def od_entry(od: objectdictionary.ObjectDictionary, index: int,
             subindex: int) -> objectdictionary.ODVariable:
    """The variable ``index:subindex`` of ``od`` (public lookup); SdoAbortedError if none."""
    if index not in od:
        raise SdoAbortedError(ABORT_NOT_IN_OD)
    obj = od[index]
    if isinstance(obj, objectdictionary.ODVariable):
        return obj
    if subindex not in obj:
        raise SdoAbortedError(ABORT_NO_SUBINDEX)
    return obj[subindex]


def nmt_state(slave: canopen.LocalNode) -> int:
    """The NMT state byte of ``slave`` (0, 4, 5, 127), from canopen's public state name."""
    return _NMT_STATE_OF_NAME[slave.nmt.state]


def set_nmt_state(slave: canopen.LocalNode, state: int) -> None:
    """Put ``slave`` in NMT state ``state`` (0, 4, 5, 127).

    The one access to a canopen private: ``NmtSlave`` has no public setter of the state
    alone (its ``state`` setter and ``send_command`` also run canopen's own NMT slave: they
    would read 0x1017 and start a periodic heartbeat task; here the emulator is the NMT
    slave, and the heartbeats are its own).
    """
    slave.nmt._state = state


class Slave(canopen.LocalNode):
    """A canopen ``LocalNode`` whose writes are checked and acted on by the emulator.

    ``validate(slave, index, sub, variable, data)`` may abort a write (SdoAbortedError);
    ``written(slave, index, sub)`` acts on it once stored.
    """

    def __init__(self, node_id: int, od: objectdictionary.ObjectDictionary,
                 validate: Callable[[Slave, int, int, Any, bytes], None],
                 written: Callable[[Slave, int, int], None]) -> None:
        super().__init__(node_id, od)
        #: the active node id (CAN ids 0x80/0x180../0x580/0x600/0x700 + nid)
        self.nid = node_id
        #: the DriveModel and plant wheel behind this drive: its power-on node id, kept when
        #: a stored 0x2000 renumbers it (the same drive on the same wheel, a new CAN id)
        self.wheel = node_id
        #: the active 0x2001 CAN bit rate code (taken from 0x2001 at a reset node / power on)
        self.bitrate = 0
        self._validate = validate
        self._written = written
        self.drive_state = DriveState()
        #: parameters stored by 0x1010:1 = "save": (index, sub) -> raw; what a reset restores
        self.saved: dict[tuple[int, int], bytes] = {}

    def set_data(self, index: int, subindex: int, data: bytes,
                 check_writable: bool = False) -> None:
        """An SDO download or RPDO write: checked, stored, acted on.

        The value is stored here rather than by ``LocalNode.set_data``, so that canopen's
        write callbacks (its NMT slave restarting a periodic heartbeat on 0x1017) do not run.
        """
        obj = od_entry(self.object_dictionary, index, subindex)
        if check_writable and not obj.writable:
            raise SdoAbortedError(ABORT_READ_ONLY)
        if obj.data_type in NUMBER_TYPES and 8 * len(data) != len(obj):
            raise SdoAbortedError(ABORT_LENGTH)
        self._validate(self, index, subindex, obj, bytes(data))
        self.data_store.setdefault(index, {})[subindex] = bytes(data)
        self._written(self, index, subindex)

    def value(self, index: int, subindex: int = 0) -> Any:
        """The decoded value of an object (live values through the read callbacks)."""
        obj = od_entry(self.object_dictionary, index, subindex)
        return obj.decode_raw(self.get_data(index, subindex))

    def store(self, index: int, subindex: int, value: Any) -> None:
        """Set an object's value without the SDO checks or the write hooks."""
        obj = od_entry(self.object_dictionary, index, subindex)
        self.data_store.setdefault(index, {})[subindex] = obj.encode_raw(value)
