"""The drive-profile seam: how the controller talks to its drives on the bus.

A profile turns the controller node's per-tick intent into drive frames and the drives'
frames into the node's typed :class:`~stickslip_fw.wire.frames.Feedback`:

* feedback in: encoder count, sample time (20-bit us), status bits, the SYNC answered;
* command out: torque [Nm at the wheel], enable, mode (TORQUE / HOLD / FREEWHEEL);
* the SYNC, any periodic frames of the controller's own (a CANopen heartbeat), and the
  drives' other frames (heartbeats, emergencies) that can take a wheel down;
* boot and shutdown sequences (:meth:`DriveProfile.boot`, :attr:`DriveProfile.shutdown_steps`).

The controller node, the scheduler and the pure core do not change with the profile; the
daemon and the lockstep runner pick one from the config (``[drives] profile``):
``native`` (:class:`NativeProfile`, the DBC's own DRIVE_* frames) or ``cia402``
(:mod:`stickslip_fw.profiles.cia402`, CANopen CiA 402 cyclic synchronous torque).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import can

from stickslip_fw.wire.frames import MODE_HOLD, CanAdapter, Feedback, FrameError


@dataclass(frozen=True, slots=True)
class DriveDown:
    """A drive that cannot take commands now (fault, lost heartbeat, not operational)."""

    node: int
    reason: str


class BootError(RuntimeError):
    """The drives did not come up: one line naming the node and the step; nothing enabled."""


@dataclass(frozen=True, slots=True)
class BootReport:
    """What a boot did: per node what was configured and read back, and how long it took."""

    nodes: tuple[int, ...]
    seconds: float  # [s] wall time of the whole boot
    info: Mapping[int, Mapping[str, object]]  # per node: identity, rated torque, ...


Clock = Callable[[], float]  # [s] monotonic
Sleep = Callable[[float], None]


class DriveProfile(Protocol):
    """What the controller needs of a drive protocol (see the module docstring)."""

    name: str
    nodes: tuple[int, ...]  # node ids the profile's DBC describes
    sync_id: int
    feedback_ids: Mapping[int, int]  # arbitration id -> node
    command_ids: frozenset[int]  # ids only the controller sends to drives
    passive_ids: frozenset[int]  # other drive frames the profile reads (heartbeat, EMCY)
    @property
    def foreign_ids(self) -> Mapping[int, str]:
        """Drive ids only this controller sends on besides the commands (NMT, SDO requests,
        other RPDOs, a SYNC a drive was moved to): id -> service name; a frame there is
        foreign. Read live (a profile may add the ids its read-back shows the drives obey)."""
        ...

    #: set by the node every tick: the latched safe stop holds every wheel
    hold_all: bool
    #: (enable, mode) commanded to every drive in turn at shutdown, each followed by a SYNC;
    #: the last one's statuses confirm the drives are disabled
    shutdown_steps: tuple[tuple[bool, int], ...]

    @property
    def period(self) -> float | None:
        """[s] the loop period the profile was built for (its drives' cycle and heartbeat
        timing), or None if it keeps no timing of its own; it must be the node's."""
        ...

    def sync_message(self, counter: int, timestamp: float) -> can.Message:
        """The SYNC of tick ``counter`` (0..255) sent at ``timestamp`` [s, tick time]."""
        ...

    def sync_sent(self, timestamp: float) -> None:
        """The SYNC actually went out at ``timestamp`` [s, tick time] (the daemon's clock)."""
        ...

    def decode_feedback(self, node: int, msg: can.Message) -> Feedback:
        """The typed feedback of a frame on one of :attr:`feedback_ids`; FrameError if bad."""
        ...

    def command_message(self, node: int, torque: float, enable: bool, mode: int, counter: int,
                        timestamp: float = 0.0) -> can.Message:
        """The command frame for one drive (``torque`` [Nm] at the wheel)."""
        ...

    def drive_frame(self, msg: can.Message) -> str | None:
        """Take a frame on :attr:`passive_ids`; a line to log (an emergency) or None."""
        ...

    def tick_messages(self, tick: int, timestamp: float) -> list[can.Message]:
        """Frames of the controller's own due this tick (e.g. its heartbeat)."""
        ...

    def foreign_frame(self, msg: can.Message, service: str) -> bool:
        """A frame on a drive's command / NMT / SDO / RPDO / SYNC id from another node; True
        if a drive obeys that id (foreign control, which the integrity policy acts on)."""
        ...

    def report(self) -> dict[str, object]:
        """What the profile's supervision did, for the summary; its ``problems`` (lines)
        make a run fail (a safe action not confirmed, an escalation, drift, ...)."""
        ...

    def drives_down(self, timestamp: float) -> list[DriveDown]:
        """Drives that cannot take commands at tick time ``timestamp`` [s]."""
        ...

    def boot(self, bus: can.BusABC, nodes: tuple[int, ...], *, clock: Clock,
             sleep: Sleep) -> BootReport:
        """Bring ``nodes`` up to taking commands; BootError (nothing enabled) if one fails."""
        ...


class NativeProfile:
    """The DBC's own drive frames: DRIVE_FEEDBACK / DRIVE_COMMAND / DRIVE_HEARTBEAT, SYNC echo.

    The drives need no boot (they take commands from the first SYNC) and their heartbeats
    are informational; a drive reports disabled, fault and watchdog hold in its status bits.
    """

    name: str = "native"
    period: float | None = None  # no timing of its own: the drives follow the SYNC
    shutdown_steps: tuple[tuple[bool, int], ...] = ((False, MODE_HOLD), (False, MODE_HOLD))

    def __init__(self, adapter: CanAdapter) -> None:
        self.adapter = adapter
        self.nodes: tuple[int, ...] = adapter.nodes
        self.sync_id: int = adapter.sync.frame_id
        self.feedback_ids: Mapping[int, int] = {
            fc.frame_id: n for n, fc in adapter.feedback.items()}
        self.command_ids: frozenset[int] = frozenset(
            fc.frame_id for fc in adapter.command.values())
        self.passive_ids: frozenset[int] = frozenset(
            fc.frame_id for fc in adapter.heartbeat.values())
        self._sync = adapter.sync
        self._feedback = adapter.feedback
        self.foreign_ids: Mapping[int, str] = {}
        self.hold_all = False

    def sync_message(self, counter: int, timestamp: float) -> can.Message:
        return can.Message(timestamp=timestamp, arbitration_id=self.sync_id,
                           is_extended_id=False, check=False, data=self._sync.pack(counter))

    def sync_sent(self, timestamp: float) -> None:
        pass  # the drives timestamp their samples themselves

    def decode_feedback(self, node: int, msg: can.Message) -> Feedback:
        f = self.adapter.from_message(msg)
        if not isinstance(f, Feedback):  # pragma: no cover - ids are the adapter's own
            raise FrameError(f"0x{msg.arbitration_id:03X} is not feedback", "unknown")
        return f

    def command_message(self, node: int, torque: float, enable: bool, mode: int, counter: int,
                        timestamp: float = 0.0) -> can.Message:
        return self.adapter.command_message(node, torque, enable, mode, counter, timestamp)

    def drive_frame(self, msg: can.Message) -> str | None:
        return None  # heartbeats: the status bits in the feedback carry what matters

    def tick_messages(self, tick: int, timestamp: float) -> list[can.Message]:
        return []

    def drives_down(self, timestamp: float) -> list[DriveDown]:
        return []

    def foreign_frame(self, msg: can.Message, service: str) -> bool:
        return service == "command"

    def report(self) -> dict[str, object]:
        return {"problems": []}

    def boot(self, bus: can.BusABC, nodes: tuple[int, ...], *, clock: Clock,
             sleep: Sleep) -> BootReport:
        return BootReport(tuple(nodes), 0.0, {})
