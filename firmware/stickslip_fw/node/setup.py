"""What the controller node is built from: each wheel's setup and the node's policies.

Plain data (no bus, no clock): the config builds these, the node runs them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from stickslip_fw.core.params import PIDParams, TractionParams

__all__ = ["ControllerKind", "IntegrityPolicy", "Reaction", "SafeAction", "TuningPolicy",
           "WheelRecord", "WheelSetup"]

ControllerKind = Literal["traction", "velocity"]
SafeAction = Literal["hold", "zero"]
Reaction = Literal["warn", "safe_stop"]


@dataclass(frozen=True, slots=True)
class TuningPolicy:
    """Tuning over CAN: off unless enabled; a token bucket of ``rate`` requests/s, ``burst``."""

    enabled: bool = False
    rate: float = 10.0  # [requests/s]
    burst: int = 10


@dataclass(frozen=True, slots=True)
class IntegrityPolicy:
    """Reactions to a second controller on the bus and to drives not in the commanded state
    (a second controller: the safe stop by default; ``warn`` is an explicit opt-in)."""

    foreign_controller: Reaction = "safe_stop"
    drive_state: Reaction = "warn"


@dataclass(frozen=True, slots=True)
class WheelSetup:
    """Configuration of one wheel channel."""

    node: int  # drive node id 1..6
    kind: ControllerKind = "traction"
    traction: TractionParams = field(default_factory=TractionParams)
    pid: PIDParams = field(default_factory=PIDParams)
    stale_limit: float = 0.05  # [s] feedback missing this long -> safe action
    safe_action: SafeAction = "hold"  # command HOLD (brake) or zero torque

    @property
    def period(self) -> float:
        """[s] the sampling time of this wheel's controller."""
        return self.traction.period if self.kind == "traction" else self.pid.period


@dataclass(slots=True)
class WheelRecord:
    """What one wheel did in one tick (the controller's side of a trace row)."""

    node: int
    omega: float = 0.0  # [rad/s]
    alpha_hat: float = 0.0  # [rad/s^2]
    state: int = 0  # 2/3 traction ramp state, 0 for PID
    torque: float = 0.0  # [Nm] commanded
    stale: bool = False
    safe: bool = False
    limited: bool = False
    slip: bool = False
    #: [Nm] the selfcal variant's friction estimates (0: none yet, or not selfcal)
    friction_s: float = 0.0  # breakaway torque ~ static friction x N x r
    friction_k: float = 0.0  # kinetic level ~ kinetic friction x N x r
    cal_cycles: int = 0  # accepted stick-slip cycles
