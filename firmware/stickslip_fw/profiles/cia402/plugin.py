"""The ``cia402`` profile's tool end: ``cia402.dbc``, torques in per mille of the motor rated
torque, RPDO1 commands (controlword, target torque).

In a log it is told by a 6-byte TPDO1 (0x181..0x1FF), or by a CiA 301 service only CANopen
drives use: NMT (0x000, 2 bytes), EMCY (0x081..0x0FF), SDO (0x581..0x67F).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import can

from stickslip_fw.profiles.cia402.objects import (
    cia402_adapter,
    default_torque_scale,
    max_per_mille,
)
from stickslip_fw.profiles.cia402.profile import Cia402Profile
from stickslip_fw.wire.ds402 import CW_DISABLE_VOLTAGE, CW_QUICK_STOP, CW_SHUTDOWN
from stickslip_fw.wire.frames import MODE_HOLD, MODE_TORQUE, CanAdapter, Command

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig
    from stickslip_fw.profiles.base import DriveProfile
    from stickslip_fw.wire.ds402 import TorqueScale

__all__ = ["PLUGIN", "Cia402Plugin", "Cia402Signs"]


class Cia402Signs:
    """A 6-byte TPDO1, an NMT command, an EMCY or an SDO frame."""

    def feed(self, msg: can.Message) -> bool:
        fid, n = msg.arbitration_id, len(msg.data)
        if 0x181 <= fid <= 0x1FF:
            return n == 6
        return (fid == 0x000 and n == 2) or 0x081 <= fid <= 0x0FF or 0x581 <= fid <= 0x67F


class Cia402Plugin:
    """The cia402 profile's tool end (see the module docstring)."""

    name = "cia402"
    evidence = "CANopen frames"

    def make(self, drives: DrivesConfig, period: float,
             adapter: CanAdapter | None = None) -> tuple[CanAdapter, DriveProfile]:
        ad = self.adapter(adapter)
        return ad, Cia402Profile(ad.codec, drives, period)

    def adapter(self, adapter: CanAdapter | None = None) -> CanAdapter:
        # a DBC without the CiA 402 PDOs (the native default) cannot carry this profile
        ok = adapter is not None and "TPDO1_1" in adapter.codec.names()
        return adapter if ok and adapter is not None else cia402_adapter()

    def torque_scale(self, drives: DrivesConfig) -> TorqueScale | None:
        return default_torque_scale(drives)

    def signs(self) -> Cia402Signs:
        return Cia402Signs()

    def command_reader(self, adapter: CanAdapter, scale: TorqueScale | None
                       ) -> Callable[[can.Message], Command]:
        """RPDO1's per mille through ``scale``; enable unless the controlword disables
        (shutdown, disable voltage), mode hold for a quick stop; no counter (-1)."""
        assert scale is not None
        codec = adapter.codec

        def read(msg: can.Message) -> Command:
            fc = codec.by_id(msg.arbitration_id)
            assert fc is not None
            cw, pm = (int(v) for v in fc.unpack(bytes(msg.data)))
            mode = MODE_HOLD if cw == CW_QUICK_STOP else MODE_TORQUE
            return Command(int(fc.name.split("_")[1]), pm * scale.wheel_per_mille,
                           cw not in (CW_SHUTDOWN, CW_DISABLE_VOLTAGE), mode, -1)
        return read

    def sync_counter(self, adapter: CanAdapter, msg: can.Message) -> int:
        if len(msg.data) != 1:
            raise ValueError(f"SYNC of {len(msg.data)} bytes: not the CiA 301 counter")
        return -1  # the RPDOs carry no counter

    def prepare_replay(self, profile: DriveProfile, drives: DrivesConfig,
                       scale: TorqueScale | None) -> None:
        """0x6072 on every drive as the boot writes it (the commands' clamp)."""
        if isinstance(profile, Cia402Profile) and scale is not None:
            max_pm = max_per_mille(drives, scale)
            for drv in profile.drives.values():
                drv.max_pm = max_pm


PLUGIN = Cia402Plugin()
