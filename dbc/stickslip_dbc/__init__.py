"""The DBC database shipped with stickslip (the single source of truth for frames), and the
EDS of the Maxon EPOS4 drives (the CiA 402 object dictionary the cia402 profile and the drive
emulator use)."""

from importlib.resources import files
from pathlib import Path

DBC_NAME = "stickslip.dbc"
EDS_NAME = "epos4.eds"


def dbc_path() -> Path:
    """Filesystem path of the shipped ``stickslip.dbc``."""
    return Path(str(files(__name__) / DBC_NAME))


def eds_path() -> Path:
    """Filesystem path of the shipped ``epos4.eds`` (CiA 306; objects documented in its header).

    ``canopen.import_od`` wants a ``str``: ``canopen.import_od(str(eds_path()), node_id)``.
    """
    return Path(str(files(__name__) / EDS_NAME))


CIA402_DBC_NAME = "cia402.dbc"


def cia402_dbc_path() -> Path:
    """Filesystem path of the shipped ``cia402.dbc`` (the CiA 402 PDOs, NMT, SYNC, EMCY, SDO,
    heartbeats, and the controller's own frames; built by ``stickslip_dbc.build_cia402``)."""
    return Path(str(files(__name__) / CIA402_DBC_NAME))
