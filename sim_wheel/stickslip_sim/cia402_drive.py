"""Moved: the CiA 402 drive emulator is :mod:`stickslip_sim.cia402` (one module per service).

This name stays for code on other branches; import from :mod:`stickslip_sim.cia402`.
"""

from __future__ import annotations

from .cia402 import EMCY_COMMUNICATION, EMCY_HEARTBEAT, Cia402DriveEmulatorNode

__all__ = ["EMCY_COMMUNICATION", "EMCY_HEARTBEAT", "Cia402DriveEmulatorNode"]
