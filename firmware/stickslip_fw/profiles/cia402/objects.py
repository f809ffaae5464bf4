"""What the cia402 boot writes to an EPOS4 and reads back: the object table, the PDO
maps, the torque scale and limit, the DBC of the profile's frames."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

from stickslip_dbc import cia402_dbc_path, eds_path

from stickslip_fw.wire.codec import Codec
from stickslip_fw.wire.ds402 import (
    MODE_CST,
    TorqueScale,
)
from stickslip_fw.wire.frames import CanAdapter

if TYPE_CHECKING:
    from stickslip_fw.config import DrivesConfig

SYNC_OVERFLOW = 240  # 0x1019: the SYNC counter runs 1..240
ABORT_QUICK_STOP = 3  # 0x6007 abort connection option: quick stop
QUICK_STOP_STAY = 6  # 0x605A: quick stop ramp, stay in QUICK STOP ACTIVE (holds)

#: plausible motor rated torque 0x6076 in Nm (EPOS4 motors: tens of mNm to a few Nm)
RATED_TORQUE_NM = (0.005, 20.0)
MODE_MIN, MODE_MAX = -128, 127  # 0x6060 is int8 (and CiA 402 modes are -128..10)


def max_per_mille(cfg: DrivesConfig, scale: TorqueScale) -> int:
    """0x6072 for ``cfg.max_torque`` [Nm at the wheel]; ValueError if not plausible."""
    pm = abs(scale.to_per_mille(cfg.max_torque))
    if not 1 <= pm <= 10_000:  # at most 10x the rated torque, and never 0
        raise ValueError(f"max_torque {cfg.max_torque:g} Nm at the wheel is {pm} per mille of "
                         f"the rated torque {scale.rated_torque:g} Nm: not plausible "
                         "(check 0x6076 and [drives] rated_torque_unit, gear_ratio)")
    return pm


def config_writes(cfg: DrivesConfig, period: float, n: int,
                  scale: TorqueScale) -> list[tuple[int, int, int, int, str]]:
    """What the boot writes to drive ``n`` besides the PDOs: (index, sub, value, bytes, what)."""
    return [
        (0x6060, 0, MODE_CST, 1, "modes of operation"),
        (0x6071, 0, 0, 2, "target torque"),
        (0x6072, 0, max_per_mille(cfg, scale), 2, "max torque"),
        (0x1019, 0, SYNC_OVERFLOW, 1, "SYNC counter overflow"),
        (0x1006, 0, round(period * 1e6), 4, "communication cycle period"),
        (0x1017, 0, cfg.heartbeat_ms, 2, "producer heartbeat time"),
        (0x1016, 1, (cfg.controller_id << 16) | cfg.consumer_ms, 4, "consumer heartbeat time"),
        (0x605A, 0, QUICK_STOP_STAY, 2, "quick stop option code"),
        (0x6007, 0, ABORT_QUICK_STOP, 2, "abort connection option code"),
        (0x1005, 0, SYNC_COB_ID, 4, "COB-ID SYNC"),
        (0x1014, 0, 0x080 + n, 4, "COB-ID EMCY"),
    ]


#: every PDO of an EPOS4 (4 TPDOs, 4 RPDOs): (communication object, predefined COB-ID base,
#: mapping); the unused ones (TPDO2-4, RPDO2-4) disabled and their maps cleared at boot, so
#: nothing but RPDO1 (ours) can command the drive, and all of them read back in the loop
_PDOS = ((0x1800, 0x180, (0x60410010, 0x60640020)), (0x1801, 0x280, ()),
         (0x1802, 0x380, ()), (0x1803, 0x480, ()),
         (0x1400, 0x200, (0x60400010, 0x60710010)), (0x1401, 0x300, ()),
         (0x1402, 0x400, ()), (0x1403, 0x500, ()))
#: the (PDO map, number) pairs of :data:`_PDOS` for canopen's ``RemoteNode.tpdo``/``rpdo``
PDO_NUMBERS = tuple(("tpdo" if comm >= 0x1800 else "rpdo", (comm & 0xFF) + 1)
                    for comm, _, _ in _PDOS)
SYNC_COB_ID = 0x080  # 0x1005: the SYNC the drives listen to (ours)


def pdo_config(n: int) -> list[tuple[int, int, int, int]]:
    """The SDO writes that map drive ``n``'s PDOs as the boot does (CiA 301 order: disable,
    clear the map, entries, count, transmission type 1, enable the used ones):
    (index, sub, value, bytes)."""
    out = []
    for comm, base, entries in _PDOS:
        cob = base + n
        out += [(comm, 1, cob | 0x80000000, 4), (comm + 0x200, 0, 0, 1)]
        out += [(comm + 0x200, k + 1, e, 4) for k, e in enumerate(entries)]
        if entries:
            out.append((comm + 0x200, 0, len(entries), 1))
        out.append((comm, 2, 1, 1))
        if entries:
            out.append((comm, 1, cob, 4))
    return out


def pdo_expected(n: int) -> list[tuple[int, int, int, int, str]]:
    """What reading drive ``n``'s PDO configuration back must give: every PDO's COB-ID
    (valid or not), transmission type, number of entries and the used entries."""
    out: list[tuple[int, int, int, int, str]] = []
    for comm, base, entries in _PDOS:
        kind = "TPDO" if comm >= 0x1800 else "RPDO"
        num = (comm & 0xFF) + 1
        if entries:
            out.append((comm, 1, base + n, 4, f"{kind}{num} COB-ID"))
        else:
            out.append((comm, 1, 0x80000000 + base + n, 4, f"{kind}{num} COB-ID (disabled)"))
        out += [(comm, 2, 1, 1, f"{kind}{num} transmission type"),
                (comm + 0x200, 0, len(entries), 1, f"{kind}{num} entries")]
        out += [(comm + 0x200, k + 1, e, 4, f"{kind}{num} entry {k + 1}")
                for k, e in enumerate(entries)]
    return out


def cia402_adapter() -> CanAdapter:
    """The adapter for the controller's own frames over ``cia402.dbc``."""
    return CanAdapter(Codec(cia402_dbc_path()))


@functools.cache
def eds_rated_torque() -> float:
    """0x6076's default in the shipped EDS (raw units), used until a boot reads the drive."""
    import canopen

    var = canopen.import_od(str(eds_path()), 1)[0x6076]
    assert isinstance(var, canopen.objectdictionary.ODVariable)
    return float(var.default or 0)


def default_torque_scale(drives: DrivesConfig) -> TorqueScale:
    """The torque units of an EDS-default drive under ``[drives]``: 0x6076 of the shipped
    EDS in ``rated_torque_unit``, ``gear_ratio``, ``efficiency``. The master's until a boot
    reads the drive's own 0x6076; the emulated drives' (they are that EDS)."""
    return TorqueScale(eds_rated_torque() * drives.rated_torque_unit, drives.gear_ratio,
                       drives.efficiency)


def _masked(idx: int, sub: int, value: int) -> int:
    """A read-back value as compared (bit 30 of a PDO COB-ID, RTR allowed, is the drive's)."""
    if sub == 1 and (0x1400 <= idx <= 0x15FF or 0x1800 <= idx <= 0x19FF):
        return value & 0xBFFFFFFF
    return value


