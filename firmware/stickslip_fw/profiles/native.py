"""The ``native`` profile's tool end: the DBC's own DRIVE_* frames, torques in Nm.

In a log it is told by 8-byte DRIVE_FEEDBACK frames (0x181..0x1FF; three of them), or by a
SYNC counter of 0 after one (a CiA 301 counter never is 0).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import can

from stickslip_fw.profiles.base import NativeProfile
from stickslip_fw.wire.frames import CanAdapter, Command, Sync

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig
    from stickslip_fw.profiles.base import DriveProfile
    from stickslip_fw.wire.ds402 import TorqueScale

__all__ = ["PLUGIN", "NativePlugin", "NativeSigns"]

#: 8-byte DRIVE_FEEDBACK frames that tell a native log
FEEDBACK_HINTS = 3


class NativeSigns:
    """8-byte feedback on 0x181..0x1FF (:data:`FEEDBACK_HINTS` of them), or a SYNC counter 0
    after one."""

    def __init__(self) -> None:
        self.hints = 0

    def feed(self, msg: can.Message) -> bool:
        fid, n = msg.arbitration_id, len(msg.data)
        if 0x181 <= fid <= 0x1FF and n == 8:
            self.hints += 1
            return self.hints >= FEEDBACK_HINTS
        # SYNC counter 0: never a CiA 301 counter
        return fid == 0x080 and n == 1 and msg.data[0] == 0 and self.hints > 0


class NativePlugin:
    """The native profile's tool end (see the module docstring)."""

    name = "native"
    evidence = "8-byte DRIVE_FEEDBACK frames"

    def make(self, drives: DrivesConfig, period: float,
             adapter: CanAdapter | None = None) -> tuple[CanAdapter, DriveProfile]:
        ad = adapter if adapter is not None else CanAdapter()
        return ad, NativeProfile(ad)

    def adapter(self, adapter: CanAdapter | None = None) -> CanAdapter:
        ok = adapter is not None and "DRIVE_FEEDBACK_1" in adapter.codec.names()
        return adapter if ok and adapter is not None else CanAdapter()

    def torque_scale(self, drives: DrivesConfig) -> TorqueScale | None:
        return None  # DRIVE_COMMAND carries Nm

    def signs(self) -> NativeSigns:
        return NativeSigns()

    def command_reader(self, adapter: CanAdapter, scale: TorqueScale | None
                       ) -> Callable[[can.Message], Command]:
        def read(msg: can.Message) -> Command:
            f = adapter.from_message(msg)
            assert isinstance(f, Command)
            return f
        return read

    def sync_counter(self, adapter: CanAdapter, msg: can.Message) -> int:
        s = adapter.from_message(msg)
        if not isinstance(s, Sync):
            raise ValueError(f"0x{msg.arbitration_id:03X} is not a SYNC")
        return s.counter

    def prepare_replay(self, profile: DriveProfile, drives: DrivesConfig,
                       scale: TorqueScale | None) -> None:
        pass  # the native drives need no boot


PLUGIN = NativePlugin()
