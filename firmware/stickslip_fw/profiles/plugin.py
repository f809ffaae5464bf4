"""The tools' end of a drive profile: what replay, decode, monitor, plot and the harness need
of a drive protocol besides the loop's :class:`~stickslip_fw.profiles.base.DriveProfile`.

One :class:`ProfilePlugin` per profile (:func:`stickslip_fw.profiles.registry.plugin`): the
profile itself (:meth:`ProfilePlugin.make`), its DBC and adapter, its torque scale, how its
commands decode, what its SYNC carries, and the frames that tell it in a log (a
:class:`LogSigns` per log). No caller asks a profile's name.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import can

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig
    from stickslip_fw.profiles.base import DriveProfile
    from stickslip_fw.wire.ds402 import TorqueScale
    from stickslip_fw.wire.frames import CanAdapter, Command

__all__ = ["LogSigns", "ProfilePlugin"]


class LogSigns(Protocol):
    """Frames in, one by one (data frames with 11-bit ids only); True once they tell this
    profile."""

    def feed(self, msg: can.Message) -> bool: ...


class ProfilePlugin(Protocol):
    """A drive profile's tool end (see the module docstring)."""

    #: the profile's name (``[drives] profile``, ``--profile``)
    name: str
    #: what tells this profile in a log, for the one-line error of a wrong ``--profile``
    evidence: str

    def make(self, drives: DrivesConfig, period: float,
             adapter: CanAdapter | None = None) -> tuple[CanAdapter, DriveProfile]:
        """The adapter and the loop's profile under ``[drives]`` and the loop ``period`` [s];
        ``adapter`` is used when its DBC carries this profile."""
        ...

    def adapter(self, adapter: CanAdapter | None = None) -> CanAdapter:
        """``adapter`` if its DBC carries this profile's frames, else the shipped DBC's."""
        ...

    def torque_scale(self, drives: DrivesConfig) -> TorqueScale | None:
        """The per-mille torque scale of the commands on the bus (as the daemon uses it until
        a boot reads the drives), None if they carry Nm."""
        ...

    def signs(self) -> LogSigns:
        """A fresh reader of the frames that tell this profile."""
        ...

    def command_reader(self, adapter: CanAdapter, scale: TorqueScale | None
                       ) -> Callable[[can.Message], Command]:
        """Command frame -> Command [Nm at the wheel] (counter -1 if the frame carries none)."""
        ...

    def sync_counter(self, adapter: CanAdapter, msg: can.Message) -> int:
        """The tick counter a SYNC of this profile carries for the commands (0..255), -1 if
        its commands carry none; ValueError if ``msg`` is not such a SYNC."""
        ...

    def prepare_replay(self, profile: DriveProfile, drives: DrivesConfig,
                       scale: TorqueScale | None) -> None:
        """Set ``profile`` up as the boot would have left it, for an offline replay."""
        ...
