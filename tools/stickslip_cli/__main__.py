"""``python -m stickslip_cli`` = ``stickslip``."""

from .main import cli

cli(prog_name="stickslip")
