"""A row of the fault matrix and the recovery limits every row judges by (shared by the
simulated rows of :mod:`.matrix` and the cross-process rows of :mod:`.processes`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["RECOVERY_TICKS", "SLEW_STEP", "Row"]


@dataclass
class Row:
    """One fault: its name, the path it hits, what must happen, and how to run it."""

    name: str
    path: str  # feedback | command | sync | all | drive | process | tuning | config | disk
    expected: str
    run: Callable[[float], dict[str, Any]]  # (scale) -> result


#: ticks after the fault ends over which the recovery torque step is measured
RECOVERY_TICKS = 2  # the resume itself; later steps are the controller's own dynamics
#                    (e.g. the PID reacting to a wheel breaking away from the drive's hold)
#: [Nm] the largest torque step per tick allowed on recovery (the issue's stall: 3.5 Nm)
SLEW_STEP = 0.5
