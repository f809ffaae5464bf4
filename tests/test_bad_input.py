"""ControllerNode against bad input: counted, never raised, never turned into torque; tuning.

Six traction wheels with Table 2 parameters and wheels standing still (omega = 0), so a
healthy wheel's torque ramps by k_i*dt = 0.04 Nm per tick: 0.04, 0.08, 0.12, ...
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import can
import pytest
from stickslip_fw.core.params import PIDParams, TractionParams
from stickslip_fw.core.traction import TractionState
from stickslip_fw.node import ControllerNode, TuningPolicy, WheelSetup
from stickslip_fw.wire.frames import (
    CanAdapter,
    Command,
    CtrlStatus,
    Feedback,
    Telemetry,
    TuneRequest,
    TuneResponse,
)

TUNING = TuningPolicy(enabled=True, rate=100.0, burst=100)

NODES = (1, 2, 3, 4, 5, 6)
EPS = 1e-12


@pytest.fixture(scope="module")
def adapter() -> CanAdapter:
    return CanAdapter()


@pytest.fixture(scope="module")
def mode(adapter: CanAdapter) -> dict[str, int]:
    return adapter.choices("DRIVE_COMMAND_1", "mode")


@pytest.fixture(scope="module")
def result(adapter: CanAdapter) -> dict[str, int]:
    return adapter.choices("TUNE_RESPONSE", "tune_result")


@pytest.fixture(scope="module")
def pid_of(adapter: CanAdapter) -> dict[str, int]:
    return adapter.choices("TUNE_REQUEST", "tune_param")


@pytest.fixture
def node(adapter: CanAdapter) -> ControllerNode:
    return ControllerNode([WheelSetup(n) for n in NODES], adapter=adapter, tuning=TUNING)


@dataclass
class TickOut:
    cmd: dict[int, Command]
    tel: dict[int, Telemetry]
    status: CtrlStatus
    replies: list[can.Message]


class Driver:
    """Plays the six drives: every wheel stands still, its clock advances 10 ms a tick."""

    def __init__(self, node: ControllerNode, adapter: CanAdapter) -> None:
        self.node, self.a = node, adapter
        self.t_us = 0

    def feedback(self, n: int, sync: int | None = None, count: int = 0) -> can.Message:
        s = self.node.counter if sync is None else sync
        return self.a.to_message(Feedback(n, count, self.t_us, 1, s))

    def tick(self, skip: tuple[int, ...] = (), extra: list[can.Message] | None = None,
             before: list[can.Message] | None = None) -> TickOut:
        self.node.start_tick()
        self.t_us = (self.t_us + 10_000) % (1 << 20)
        replies: list[can.Message] = []
        for m in before or []:
            replies += self.node.handle(m)
        for n in NODES:
            if n not in skip:
                replies += self.node.handle(self.feedback(n))
        for m in extra or []:
            replies += self.node.handle(m)
        out = self.node.finish_tick()
        cmd, tel, status = {}, {}, None
        for m in out:
            f = self.a.from_message(m)
            if isinstance(f, Command):
                cmd[f.node] = f
            elif isinstance(f, Telemetry):
                tel[f.node] = f
            elif isinstance(f, CtrlStatus):
                status = f
        assert set(cmd) == set(NODES) and set(tel) == set(NODES) and status is not None
        return TickOut(cmd, tel, status, replies)


def _torques(o: TickOut) -> list[float]:
    return [o.cmd[n].torque for n in NODES]


def _healthy(node: ControllerNode, adapter: CanAdapter, ticks: int = 3) -> Driver:
    d = Driver(node, adapter)
    for k in range(1, ticks + 1):
        o = d.tick()
        assert _torques(o) == pytest.approx([0.04 * k] * 6, abs=1e-3)
    return d


def test_healthy_ticks(node: ControllerNode, adapter: CanAdapter, mode: dict[str, int]) -> None:
    d = _healthy(node, adapter, 3)
    o = d.tick()
    assert all(c.mode == mode["TORQUE"] and c.enable for c in o.cmd.values())
    assert not any(t.stale or t.safe or t.bad_frame for t in o.tel.values())
    assert [t.ramp_state for t in o.tel.values()] == [3] * 6
    assert (node.dropped_malformed, node.dropped_unknown, node.late_feedback) == (0, 0, 0)


# -- malformed and unknown frames ------------------------------------------------------------


def test_truncated_feedback_is_stale_not_garbage(node: ControllerNode, adapter: CanAdapter,
                                                 mode: dict[str, int]) -> None:
    d = _healthy(node, adapter, 3)
    x_before = node.wheels[2].ctl.x
    good = d.feedback(2, count=5_000_000)  # would be a wild velocity if anything decoded it
    trunc = can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data)[:5],
                                   is_extended_id=False, dlc=5, check=False)
    o = d.tick(skip=(2,), extra=[trunc])
    assert node.dropped_malformed == 1 and node.dropped_unknown == 0
    assert o.cmd[2].torque == pytest.approx(0.12, abs=1e-3)  # held, not 0.16, not garbage
    assert o.cmd[2].mode == mode["TORQUE"]
    assert o.tel[2].bad_frame and o.tel[2].stale and not o.tel[2].safe
    assert node.wheels[2].ctl.x == x_before  # the controller did not step
    for n in (1, 3, 4, 5, 6):
        assert o.cmd[n].torque == pytest.approx(0.16, abs=1e-3)
        assert not o.tel[n].bad_frame and not o.tel[n].stale
    assert o.status.dropped == 1
    o = d.tick()  # feedback back: the ramp continues from where it was
    assert o.cmd[2].torque == pytest.approx(0.16, abs=1e-3)
    assert not o.tel[2].bad_frame and not o.tel[2].stale


def test_unknown_id_counted(node: ControllerNode, adapter: CanAdapter) -> None:
    d = _healthy(node, adapter, 2)
    junk = can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False)
    o = d.tick(extra=[junk], before=[junk])
    assert node.dropped_unknown == 2 and node.dropped_malformed == 0
    assert _torques(o) == pytest.approx([0.12] * 6, abs=1e-3)
    assert not any(t.bad_frame for t in o.tel.values())
    assert o.status.dropped == 2


def test_error_frame_counted(node: ControllerNode, adapter: CanAdapter) -> None:
    d = _healthy(node, adapter, 2)
    o = d.tick(extra=[can.Message(is_error_frame=True)])
    assert node.error_frames == 1
    assert node.dropped == 1
    assert _torques(o) == pytest.approx([0.12] * 6, abs=1e-3)


def test_extended_id_frame_not_taken_as_feedback(node: ControllerNode,
                                                 adapter: CanAdapter) -> None:
    """An extended frame 0x00000182 with a valid-looking payload is not drive 2's feedback."""
    d = _healthy(node, adapter, 3)
    good = d.feedback(2, count=5_000_000)
    ext = can.Message(arbitration_id=0x182, data=bytes(good.data), is_extended_id=True)
    o = d.tick(skip=(2,), extra=[ext])
    assert node.dropped_unknown == 1
    assert o.cmd[2].torque == pytest.approx(0.12, abs=1e-3)
    assert o.tel[2].stale
    ext2 = can.Message(arbitration_id=0x1ABCDEF, data=bytes(8), is_extended_id=True)
    d.tick(extra=[ext2])
    assert node.dropped_unknown == 2


def test_remote_frame_counted(node: ControllerNode, adapter: CanAdapter) -> None:
    d = _healthy(node, adapter, 1)
    rtr = can.Message(arbitration_id=0x183, is_remote_frame=True, dlc=8, is_extended_id=False)
    o = d.tick(skip=(3,), extra=[rtr])
    assert node.dropped == 1
    assert o.tel[3].stale


def test_tune_request_with_nan_is_dropped(node: ControllerNode, adapter: CanAdapter,
                                          pid_of: dict[str, int]) -> None:
    d = _healthy(node, adapter, 1)
    ok = adapter.to_message(TuneRequest(1, 2, pid_of["k_i"], 1, 8.0))
    data = bytes(ok.data)[:4] + struct.pack("<f", math.nan)
    bad = can.Message(arbitration_id=ok.arbitration_id, data=data, is_extended_id=False)
    o = d.tick(extra=[bad])
    assert o.replies == []
    assert node.dropped_malformed == 1
    assert all(w.ctl.params == TractionParams() for w in node.wheels.values())
    assert _torques(o) == pytest.approx([0.08] * 6, abs=1e-3)


def test_garbage_never_raises(node: ControllerNode, adapter: CanAdapter) -> None:
    """A storm of odd frames on every id the DBC knows (and some it does not)."""
    d = _healthy(node, adapter, 1)
    msgs = []
    for fid in [*range(0x000, 0x800, 0x11), 0x080, 0x181, 0x186, 0x201, 0x281, 0x601,
                0x691, 0x6C0, 0x701]:
        for n in (0, 1, 3, 7, 8):
            msgs.append(can.Message(arbitration_id=fid, data=bytes([0xFF] * n), dlc=n,
                                    is_extended_id=False, check=False))
    o = d.tick(extra=msgs)
    assert node.dropped > 0
    assert all(abs(t) < 1.0 for t in _torques(o))


# -- late and missing feedback -------------------------------------------------------------


def test_late_feedback_counted_and_not_used(node: ControllerNode, adapter: CanAdapter) -> None:
    d = _healthy(node, adapter, 3)
    x_before = node.wheels[4].ctl.x
    late = d.feedback(4, sync=(node.counter) & 0xFF, count=999_999)  # this is last tick's counter
    o = d.tick(skip=(4,), before=[late])
    assert node.late_feedback == 1
    assert node.dropped == 0
    assert o.cmd[4].torque == pytest.approx(0.12, abs=1e-3)
    assert o.tel[4].stale and not o.tel[4].bad_frame
    assert node.wheels[4].ctl.x == x_before


def test_stale_limit_then_safe_hold_then_recovery(node: ControllerNode, adapter: CanAdapter,
                                                  mode: dict[str, int]) -> None:
    """stale_limit 0.05 s at 10 ms: ticks 1..5 stale hold the torque, tick 6 (0.06 s) is safe."""
    d = _healthy(node, adapter, 3)
    for k in range(1, 6):
        o = d.tick(skip=(5,))
        assert o.cmd[5].torque == pytest.approx(0.12, abs=1e-3), k
        assert o.cmd[5].mode == mode["TORQUE"]
        assert o.tel[5].stale and not o.tel[5].safe
    for _ in range(3):
        o = d.tick(skip=(5,))
        assert o.cmd[5].mode == mode["HOLD"]
        assert o.cmd[5].torque == 0.0
        assert o.tel[5].safe and o.tel[5].stale
        assert o.cmd[1].mode == mode["TORQUE"] and not o.tel[1].safe
    o = d.tick()  # feedback back: restart from X_0, first ramp step
    assert o.cmd[5].mode == mode["TORQUE"]
    assert o.cmd[5].torque == pytest.approx(0.04, abs=1e-3)
    assert not o.tel[5].safe and not o.tel[5].stale
    assert node.wheels[5].ctl.x.tau == pytest.approx(0.04, abs=EPS)


def test_safe_action_zero(adapter: CanAdapter, mode: dict[str, int]) -> None:
    node = ControllerNode([WheelSetup(n, safe_action="zero", stale_limit=0.02) for n in NODES],
                          adapter=adapter)
    d = _healthy(node, adapter, 2)
    o = d.tick(skip=(1,))
    o = d.tick(skip=(1,))
    assert not o.tel[1].safe
    o = d.tick(skip=(1,))
    assert o.tel[1].safe and o.cmd[1].torque == 0.0 and o.cmd[1].mode == mode["TORQUE"]


def test_malformed_only_feedback_many_ticks_goes_safe(node: ControllerNode, adapter: CanAdapter,
                                                      mode: dict[str, int]) -> None:
    d = _healthy(node, adapter, 1)
    for _ in range(6):
        trunc = can.Message(arbitration_id=0x186, data=bytes(3), dlc=3, is_extended_id=False)
        o = d.tick(skip=(6,), extra=[trunc])
        assert o.tel[6].bad_frame
    assert o.tel[6].safe and o.cmd[6].mode == mode["HOLD"] and o.cmd[6].torque == 0.0
    assert node.dropped_malformed == 6


# -- tuning --------------------------------------------------------------------------------


def _req(pid_of: dict[str, int], name: str, value: float, wheel: int = 2, op: int = 1,
         seq: int = 5) -> TuneRequest:
    return TuneRequest(op, wheel, pid_of[name], seq, value)


def test_tune_valid_set(node: ControllerNode, adapter: CanAdapter, result: dict[str, int],
                        pid_of: dict[str, int]) -> None:
    d = _healthy(node, adapter, 1)
    r = node.tune(_req(pid_of, "k_i", 8.0))
    assert r == TuneResponse(result["OK"], 2, pid_of["k_i"], 5, 8.0)
    assert node.wheels[2].ctl.params.k_i == 8.0
    assert node.setups()[1].traction.k_i == 8.0
    assert node.wheels[1].ctl.params.k_i == 4.0
    o = d.tick()
    assert o.cmd[2].torque == pytest.approx(0.04 + 0.08, abs=1e-3)
    assert o.cmd[1].torque == pytest.approx(0.08, abs=1e-3)


def test_tune_all_wheels(node: ControllerNode, result: dict[str, int],
                         pid_of: dict[str, int]) -> None:
    r = node.tune(_req(pid_of, "alpha_max", 2.0, wheel=0))
    assert r.result == result["OK"]
    assert all(w.ctl.params.alpha_max == 2.0 for w in node.wheels.values())


def test_tune_get(node: ControllerNode, result: dict[str, int], pid_of: dict[str, int]) -> None:
    r = node.tune(_req(pid_of, "alpha_min", 0.0, op=0))
    assert (r.result, r.value) == (result["OK"], -0.7)


def test_tune_over_the_bus(node: ControllerNode, adapter: CanAdapter, result: dict[str, int],
                           pid_of: dict[str, int]) -> None:
    d = _healthy(node, adapter, 1)
    o = d.tick(extra=[adapter.to_message(_req(pid_of, "k_d", 6.0, wheel=3, seq=77))])
    assert len(o.replies) == 1
    resp = adapter.from_message(o.replies[0])
    assert resp == TuneResponse(result["OK"], 3, pid_of["k_d"], 77, 6.0)
    assert node.wheels[3].ctl.params.k_d == 6.0
    assert node.tune_requests == 1


@pytest.mark.parametrize("name, value", [("alpha_max", -1.0), ("alpha_min", 1.5), ("k_i", 0.0),
                                         ("k_i", -4.0), ("k_d", 0.0), ("sigma", -1.0),
                                         ("tau_max", -1.0), ("tau_min", 50.0),
                                         ("k_i", math.inf), ("tau_v", math.nan)])
@pytest.mark.parametrize("wheel", [2, 0])
def test_tune_invalid_value_changes_nothing(node: ControllerNode, adapter: CanAdapter,
                                            result: dict[str, int], pid_of: dict[str, int],
                                            name: str, value: float, wheel: int) -> None:
    d = _healthy(node, adapter, 2)
    xs = {n: w.ctl.x for n, w in node.wheels.items()}
    setups = node.setups()
    r = node.tune(_req(pid_of, name, value, wheel=wheel))
    assert r.result == result["INVALID_VALUE"]
    assert r.value == getattr(TractionParams(), name)  # the value still in effect
    assert node.setups() == setups
    assert all(w.ctl.params == TractionParams() for w in node.wheels.values())
    assert {n: w.ctl.x for n, w in node.wheels.items()} == xs
    assert _torques(d.tick()) == pytest.approx([0.12] * 6, abs=1e-3)


def test_tune_unknown_param(node: ControllerNode, result: dict[str, int],
                            pid_of: dict[str, int]) -> None:
    assert 99 not in pid_of.values() and 0 not in pid_of.values()
    for pid in (0, 99, 255):
        r = node.tune(TuneRequest(1, 2, pid, 1, 1.0))
        assert r.result == result["UNKNOWN_PARAM"]
    assert all(w.ctl.params == TractionParams() for w in node.wheels.values())


def test_tune_bad_wheel(adapter: CanAdapter, result: dict[str, int],
                        pid_of: dict[str, int]) -> None:
    node = ControllerNode([WheelSetup(n) for n in (1, 2, 3)], adapter=adapter, tuning=TUNING)
    for wheel in (4, 6, 7):
        r = node.tune(_req(pid_of, "k_i", 5.0, wheel=wheel))
        assert r.result == result["BAD_WHEEL"]
    six = ControllerNode([WheelSetup(n) for n in NODES], adapter=adapter, tuning=TUNING)
    assert six.tune(_req(pid_of, "k_i", 5.0, wheel=7)).result == result["BAD_WHEEL"]


def test_tune_pid_param_on_traction_wheel(node: ControllerNode, result: dict[str, int],
                                          pid_of: dict[str, int]) -> None:
    for name in ("kp", "ki", "kd", "v_ref"):
        r = node.tune(_req(pid_of, name, 1.0, wheel=2))
        assert r.result == result["NOT_APPLICABLE"]
        assert node.tune(_req(pid_of, name, 1.0, wheel=0)).result == result["NOT_APPLICABLE"]
    assert node.wheels[2].setup.pid == PIDParams()


def test_tune_mixed_wheels(adapter: CanAdapter, result: dict[str, int],
                           pid_of: dict[str, int]) -> None:
    """Wheel 1 (front) on PID, as in the paper; wheels 2-6 traction."""
    node = ControllerNode([WheelSetup(1, kind="velocity")] + [WheelSetup(n) for n in NODES[1:]],
                          adapter=adapter)
    assert node.tune(_req(pid_of, "k_i", 5.0, wheel=1)).result == result["NOT_APPLICABLE"]
    r = node.tune(_req(pid_of, "v_ref", 0.12, wheel=1))
    assert r.result == result["OK"]
    assert node.wheels[1].ctl.params.omega_ref == pytest.approx(2.0, rel=1e-6)
    r = node.tune(_req(pid_of, "kp", -1.0, wheel=1))
    assert r.result == result["INVALID_VALUE"]
    assert node.wheels[1].ctl.params.kp == 3.0
    r = node.tune(_req(pid_of, "k_i", 5.0, wheel=0))  # all traction wheels, not the PID one
    assert r.result == result["OK"]
    assert [w.ctl.params.k_i for n, w in node.wheels.items() if n != 1] == [5.0] * 5


def test_tune_bad_op(node: ControllerNode, result: dict[str, int], pid_of: dict[str, int]) -> None:
    r = node.tune(_req(pid_of, "k_i", 5.0, op=2))
    assert r.result == result["BAD_REQUEST"]
    assert node.wheels[2].ctl.params.k_i == 4.0


def test_state_untouched_by_tuning_same_direction(node: ControllerNode, adapter: CanAdapter,
                                                  result: dict[str, int],
                                                  pid_of: dict[str, int]) -> None:
    _healthy(node, adapter, 2)
    x = node.wheels[2].ctl.x
    assert x != TractionState()
    assert node.tune(_req(pid_of, "sigma", 50.0)).result == result["OK"]
    assert node.wheels[2].ctl.x == x


def test_one_missed_feedback_does_not_trip_alpha_max(adapter: CanAdapter) -> None:
    """A wheel accelerating at 0.8 rad/s^2 (below alpha_max) misses one answer: no slip flag."""
    from stickslip_fw.node import ControllerNode, WheelSetup
    from stickslip_fw.wire.frames import Feedback

    node = ControllerNode([WheelSetup(2, "traction")], adapter, tuning=TUNING)
    alpha, dt, cpr = 0.8, 0.01, 160_000
    slips = []
    for k in range(300):
        node.start_tick()
        if k != 200:  # drive 2's answer to SYNC 200 is lost
            theta = 0.5 * alpha * (k * dt) ** 2
            count = round(theta / (2 * 3.141592653589793) * cpr)
            node.handle(adapter.to_message(Feedback(2, count, (k * 10_000) & 0xFFFFF, 1,
                                                    node.counter)))
        node.finish_tick()
        slips.append(node.records()[0].slip)
    assert not any(slips[150:])
    assert node.records()[0].alpha_hat == pytest.approx(alpha, abs=0.05)
