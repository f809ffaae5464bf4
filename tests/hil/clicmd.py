"""The ``stickslip`` CLI as a child of a HIL driver: the drivers that test the commands
themselves (``run``, ``emulate``, ``drives``, ``tune`` as a user types them) start it so; the
harnesses start the library entry points instead (stickslip_sim.harness.launch)."""

from __future__ import annotations

import sys

#: ``stickslip emulate``'s SCHED_FIFO priority in the HIL runs (launch.EMULATOR_RT, as options)
EMULATOR_RT = ("--rt-priority", "70")


def stickslip_cmd(*args: str) -> list[str]:
    """Command line running ``stickslip ARGS`` with this interpreter."""
    return [sys.executable, "-m", "stickslip_cli", *args]
