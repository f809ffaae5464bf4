"""The drive-protocol seam with two ends: one plug-in per protocol, master side and drive side.

The firmware's :class:`~stickslip_fw.profiles.base.DriveProfile` is the master end (what the
controller sends and expects); this module adds the drive end, the emulator node that plays
the drives in front of a plant, and pairs the two by the profile's name. The firmware never
imports the simulation, so the pairing lives here: :data:`PROTOCOLS` has one
:class:`DriveProtocol` per name of :data:`stickslip_fw.profiles.registry.PROFILES`.

A harness (the lockstep runner, the real-time emulator, the benchmarks) asks
:func:`drive_protocol` for the plug-in of its ``[drives] profile`` and takes both ends from it
(:meth:`DriveProtocol.master`, :meth:`DriveProtocol.drive_node`); it then talks to the drive
end only through :class:`DriveNode`, never asking which protocol it runs.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING, Any, Protocol

import can
from stickslip_fw.profiles.base import DriveProfile
from stickslip_fw.profiles.cia402.guard import VERIFY_EVERY
from stickslip_fw.profiles.registry import PROFILES, profile_of
from stickslip_fw.wire.frames import CanAdapter, Feedback

from stickslip_sim.drives.model import DriveFeedback, DriveModel
from stickslip_sim.plants.base import Plant

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig
    from stickslip_fw.wire.ds402 import TorqueScale

__all__ = ["PROTOCOLS", "BusFrames", "Cia402Protocol", "CoreDriveNode", "DriveNode",
           "DriveProtocol", "NativeProtocol", "drive_protocol"]


class DriveNode(Protocol):
    """The drive end: the emulator node of a protocol (pure: messages and time passed in).

    Times are the node's own [s]: in lockstep the plant's; the real-time emulator gives the
    time since it started until the first SYNC, then :meth:`time_at` of the plant time.
    """

    @property
    def plant(self) -> Plant:
        """The plant behind the drives."""
        ...

    @property
    def drives(self) -> Mapping[int, DriveModel]:
        """Node id -> DriveModel."""
        ...

    syncs: int  # SYNCs answered
    commands: int  # commands taken
    dropped: int  # frames addressed to the drives and refused
    frames_sent: int
    #: [s] how far the SYNC being handled is off its sample instant on the plant's step grid
    #: (set by the real-time emulator around a SYNC; 0 in lockstep)
    sample_lead: float

    def power_on(self, t: float) -> list[can.Message]:
        """Switch the drives on at ``t`` (their boot-up frames, if the protocol has any)."""
        ...

    def idle(self, t: float) -> tuple[list[can.Message], float]:
        """Before the first SYNC, at ``t``: the frames due, and when to call again [s]."""
        ...

    def start_plant(self, offset: float) -> None:
        """Plant time 0 is node time ``offset`` [s] (the first SYNC; again when re-anchored)."""
        ...

    def time_at(self, plant_t: float) -> float:
        """[s] the node's time at plant time ``plant_t``."""
        ...

    def is_sync(self, msg: can.Message) -> bool:
        """Whether ``msg`` is a well-formed SYNC the drives answer."""
        ...

    def handle(self, msg: can.Message, t: float) -> list[can.Message]:
        """Take one received frame at ``t``; the frames to send."""
        ...

    def heartbeats(self, t: float) -> list[can.Message]:
        """The frames due on time at ``t`` (heartbeats, and what timeouts make the drives send)."""
        ...

    def feedback_ids(self, node: int) -> tuple[int, ...]:
        """The ids of drive ``node``'s feedback frames (what a lost drive no longer sends)."""
        ...

    def plant_truth(self) -> list[can.Message]:
        """Simulation-only frames of the plant truth after a SYNC's answers (none if the
        protocol's DBC has no such frame)."""
        ...

    def counters(self) -> dict[str, int]:
        """Counters of the protocol's own, for a run's summary (besides the ones above)."""
        ...

    def drive_report(self, node: int) -> dict[str, Any]:
        """Protocol state of drive ``node`` for a run's summary (e.g. its NMT state)."""
        ...

    def step(self, n: int = 1) -> None:
        """``n`` plant steps under the drives."""
        ...

    def advance(self, duration: float) -> None:
        """Step the plant for ``duration`` [s] (whole steps) under the drives."""
        ...

    def advance_to(self, t: float) -> None:
        """Step the plant to the step boundary nearest ``t`` [s]."""
        ...


class CoreDriveNode(DriveNode, Protocol):
    """A drive end that the core-only lockstep path runs without frames (``LockstepRunner(...,
    frames=False)``): the content of its frames in and out, judged as the frames' is."""

    def sync_values(self, t: float) -> Mapping[int, DriveFeedback]:
        """Sample every drive at a SYNC at ``t`` (applying its pending command): each one's
        answer (encoder count, sample time, status)."""
        ...

    def take_command(self, node: int, torque: float, enable: bool, mode: int,
                     t: float | None = None) -> bool:
        """A decoded command for drive ``node`` received now (plant time ``t``); False if
        refused."""
        ...


@dataclass(frozen=True)
class BusFrames:
    """The frame families of a protocol's control loop on the bus (names in its DBC, ``_n``
    per node), for bus-load figures."""

    feedback: str  # per drive per tick
    command: str  # per drive per tick
    heartbeat: str  # per drive per heartbeat period
    controller_heartbeat: str | None = None  # the controller's own, if the protocol has one
    #: the master's periodic read-back of the drives' configuration, if any: (request,
    #: answer) families and reads per tick on the whole bus
    readback: tuple[str, str, float] | None = None


class DriveProtocol:
    """One drive protocol's two ends (see the module docstring)."""

    name: str
    bus_frames: BusFrames

    def master(self, drives: DrivesConfig, period: float,
               adapter: CanAdapter | None = None) -> tuple[CanAdapter, DriveProfile]:
        """The master end: the firmware's adapter and :class:`DriveProfile` of this protocol."""
        return profile_of(self.name, drives, period, adapter)

    def drive_node(self, plant: Plant, drives: Mapping[int, DriveModel], *,
                   drives_cfg: DrivesConfig, adapter: CanAdapter | None = None,
                   heartbeat_period: float | None = None,
                   scale: TorqueScale | None = None) -> DriveNode:
        """The drive end: the emulator node for ``drives`` in front of ``plant``.

        ``drives_cfg`` is the master's ``[drives]`` (one source of units for both ends);
        ``heartbeat_period`` [s] the drives' (default: the protocol's); ``scale`` the torque
        units where the protocol has them (default: the ones the master derives).
        """
        raise NotImplementedError

    def feedback_frame(self, adapter: CanAdapter, node: int, count: int,
                       tick: int) -> can.Message:
        """The feedback frame drive ``node`` sends at SYNC ``tick`` with encoder ``count``
        (enabled, taking torque), as the master end decodes it."""
        raise NotImplementedError

    def core_drive_node(self, plant: Plant, drives: Mapping[int, DriveModel], *,
                        drives_cfg: DrivesConfig,
                        adapter: CanAdapter | None = None) -> CoreDriveNode:
        """The drive end for the core-only lockstep path (:meth:`drive_node`'s, whose frames'
        content it takes and gives without the frames); ValueError for a protocol whose
        frames carry more than that (it runs with frames)."""
        raise ValueError(f"frames=False (the core-only lockstep path) models the native "
                         f"drives' frames; the {self.name} profile runs with frames")

    def command_quantiser(self, adapter: CanAdapter, node: int) -> Callable[[float], float]:
        """The torque [Nm] drive ``node``'s command frame delivers for a commanded torque
        (the frame's round trip, without the frame; the core-only path's)."""
        raise ValueError(f"the {self.name} profile runs with frames")


@cache
def _shared_native_adapter() -> CanAdapter:
    """The shipped DBC's adapter, loaded once per process and shared by the native masters
    given none (read-only; loading the DBC costs ~30 ms, a tenth of a lockstep climb)."""
    return CanAdapter()


class NativeProtocol(DriveProtocol):
    """The DBC's own DRIVE_* frames: :class:`~stickslip_sim.drives.native.DriveEmulatorNode`."""

    name = "native"
    bus_frames = BusFrames("DRIVE_FEEDBACK", "DRIVE_COMMAND", "DRIVE_HEARTBEAT")

    def master(self, drives: DrivesConfig, period: float,
               adapter: CanAdapter | None = None) -> tuple[CanAdapter, DriveProfile]:
        return super().master(drives, period,
                              adapter if adapter is not None else _shared_native_adapter())

    def core_drive_node(self, plant: Plant, drives: Mapping[int, DriveModel], *,
                        drives_cfg: DrivesConfig,
                        adapter: CanAdapter | None = None) -> CoreDriveNode:
        from stickslip_sim.drives.native import DriveEmulatorNode

        return DriveEmulatorNode(plant, drives, adapter, 0.1)

    def command_quantiser(self, adapter: CanAdapter, node: int) -> Callable[[float], float]:
        # DRIVE_COMMAND's torque signal (1 mNm); feedback fields are integers that fit
        q: Callable[[float], float] = adapter.command[node].quantiser("torque")
        return q

    def drive_node(self, plant: Plant, drives: Mapping[int, DriveModel], *,
                   drives_cfg: DrivesConfig, adapter: CanAdapter | None = None,
                   heartbeat_period: float | None = None,
                   scale: TorqueScale | None = None) -> DriveNode:
        from stickslip_sim.drives.native import DriveEmulatorNode

        return DriveEmulatorNode(plant, drives, adapter,
                                 heartbeat_period if heartbeat_period is not None else 0.1)

    def feedback_frame(self, adapter: CanAdapter, node: int, count: int,
                       tick: int) -> can.Message:
        return adapter.to_message(
            Feedback(node, count, (tick * 10_000 + 7 * node) & 0xFFFFF, 1, tick & 0xFF))


class Cia402Protocol(DriveProtocol):
    """CANopen CiA 301 + 402 CST: :class:`~stickslip_sim.drives.cia402.Cia402DriveEmulatorNode`."""

    name = "cia402"
    bus_frames = BusFrames("TPDO1", "RPDO1", "HEARTBEAT", "CTRL_HEARTBEAT",
                           ("SDO_RX", "SDO_TX", 1.0 / VERIFY_EVERY))

    def drive_node(self, plant: Plant, drives: Mapping[int, DriveModel], *,
                   drives_cfg: DrivesConfig, adapter: CanAdapter | None = None,
                   heartbeat_period: float | None = None,
                   scale: TorqueScale | None = None) -> DriveNode:
        from stickslip_fw.profiles.cia402 import default_torque_scale

        from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode

        # the emulated drives' units are their EDS's rated torque (0x6076) in [drives]'s
        # unit, the value the master reads at boot
        return Cia402DriveEmulatorNode(
            plant, drives, scale=scale if scale is not None else default_torque_scale(drives_cfg),
            heartbeat_period=(heartbeat_period if heartbeat_period is not None
                              else drives_cfg.heartbeat_ms * 1e-3),
            controller_id=drives_cfg.controller_id)

    def feedback_frame(self, adapter: CanAdapter, node: int, count: int,
                       tick: int) -> can.Message:
        from stickslip_fw.wire.ds402 import State, statusword

        fc = adapter.codec.message(f"TPDO1_{node}")
        return can.Message(arbitration_id=fc.frame_id, is_extended_id=False,
                           data=fc.pack(statusword(State.OPERATION_ENABLED), count))


#: the drive protocols by the firmware profile's name
PROTOCOLS: Mapping[str, DriveProtocol] = {p.name: p for p in (NativeProtocol(), Cia402Protocol())}
assert tuple(PROTOCOLS) == PROFILES, "every firmware profile needs its drive end"


def drive_protocol(name: str) -> DriveProtocol:
    """The plug-in of drive protocol ``name`` (ValueError naming the known ones)."""
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise ValueError(f"profile: unknown drive protocol {name!r} "
                         f"(known: {', '.join(PROTOCOLS)})") from None
