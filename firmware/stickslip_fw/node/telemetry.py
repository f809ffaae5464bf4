"""What the node reports each tick: per-wheel telemetry, the loop status and CTRL_REJECTS."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import can

from stickslip_fw.core.params import Variant
from stickslip_fw.node.channel import WheelChannel
from stickslip_fw.node.rejects import Rejects
from stickslip_fw.wire.frames import CanAdapter, CtrlRejects

__all__ = ["TickTiming", "friction_message", "rejects_frame", "sends_friction", "status_message",
           "telemetry_message"]


@dataclass(frozen=True, slots=True)
class TickTiming:
    """The loop's own timing for one tick, passed in by whoever runs the loop (the daemon;
    zeros in lockstep) and reported in CTRL_STATUS / CTRL_REJECTS."""

    lateness_us: int = 0  # [us] this tick's wake-up after its deadline
    compute_us: int = 0  # [us] the previous tick's compute time
    overruns: int = 0  # the scheduler's overrun count so far
    bus_errors: int = 0  # send + receive errors so far


def telemetry_message(adapter: CanAdapter, w: WheelChannel, tick: int, timestamp: float
                      ) -> can.Message:
    """CTRL_TELEMETRY of one wheel for this tick (its record and flags)."""
    rec = w.rec
    return adapter.telemetry_message(
        w.setup.node, rec.omega, rec.alpha_hat, rec.torque, rec.state,
        0 if w.setup.kind == "traction" else 1,
        (rec.stale, rec.safe, rec.slip, rec.limited, w.bad_frame), tick, timestamp)


def sends_friction(adapter: CanAdapter, w: WheelChannel) -> bool:
    """The wheel runs the selfcal variant and the DBC has its CTRL_FRICTION frame."""
    s = w.setup
    return (s.kind == "traction" and s.traction.variant is Variant.SELFCAL
            and s.node in adapter.friction)


def friction_message(adapter: CanAdapter, w: WheelChannel, tick: int, timestamp: float
                     ) -> can.Message:
    """CTRL_FRICTION of one selfcal wheel: its friction estimates [Nm] and cycle count."""
    rec = w.rec
    return adapter.friction_message(w.setup.node, rec.friction_s, rec.friction_k,
                                    rec.cal_cycles, tick, timestamp)


def status_message(adapter: CanAdapter, timing: TickTiming, dropped: int, tick: int,
                   timestamp: float) -> can.Message:
    """CTRL_STATUS: the loop's lateness, compute time, overruns and dropped frames."""
    st = adapter.status
    return can.Message(
        timestamp=timestamp, arbitration_id=st.frame_id, is_extended_id=False, check=False,
        data=st.pack(min(max(timing.lateness_us, 0), 65535),
                     min(max(timing.compute_us, 0), 65535),
                     timing.overruns & 0xFFFF, dropped & 0xFF, tick))


def rejects_frame(rejects: Rejects, bus_errors: int, wheels: Sequence[WheelChannel],
                  foreign_seen: int, safe_stop: bool) -> CtrlRejects:
    """The CTRL_REJECTS content now (counters grouped by signal, wrapping)."""
    g = rejects.grouped(bus_errors)
    mism = 0
    for w in wheels:
        if w.mismatch and 1 <= w.setup.node <= 6:
            mism |= 1 << (w.setup.node - 1)
    return CtrlRejects(g["malformed"], g["unknown"], g["error_frames"], g["feedback"],
                       g["foreign"], g["tuning"], g["bus_errors"], mism, foreign_seen > 0,
                       safe_stop)
