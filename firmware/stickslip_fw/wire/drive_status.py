"""The status bits of DRIVE_FEEDBACK ``status`` (the DBC's comment on the signal): one definition.

The controller reads them (:mod:`stickslip_fw.node`, the daemon's shutdown check), the
simulator's drive model and emulator set them (the simulator may import the firmware; the
firmware never imports the simulator), the fault matrix looks for the watchdog bit.
"""

from __future__ import annotations

from typing import Final

__all__ = ["STATUS_ENABLED", "STATUS_FAULT", "STATUS_TIMEOUT", "STATUS_TORQUE_LIMITED"]

STATUS_ENABLED: Final = 1 << 0  #: the drive's power stage is enabled
STATUS_FAULT: Final = 1 << 1  #: the drive reports a fault
STATUS_TIMEOUT: Final = 1 << 2  #: no valid command within its timeout: the hold is engaged
STATUS_TORQUE_LIMITED: Final = 1 << 3  #: the applied torque was limited by the drive
