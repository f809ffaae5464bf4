"""``python -m stickslip_cli`` = ``stickslip``."""

from stickslip_cli.main import cli

cli(prog_name="stickslip")
