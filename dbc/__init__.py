"""The DBC database shipped with stickslip (the single source of truth for frames)."""

from importlib.resources import files
from pathlib import Path

DBC_NAME = "stickslip.dbc"


def dbc_path() -> Path:
    """Filesystem path of the shipped ``stickslip.dbc``."""
    return Path(str(files(__name__) / DBC_NAME))
