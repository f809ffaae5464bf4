"""The cia402 profile end to end in lockstep: boot by SDO, PDO loop, faults, heartbeats, and
agreement with the native profile (same controller, same plant)."""

from __future__ import annotations

import time
from typing import Any

import canopen
import pytest
from stickslip_dbc import eds_path
from stickslip_fw.config import DrivesConfig
from stickslip_fw.core.params import PIDParams, TractionParams
from stickslip_fw.node import WheelSetup
from stickslip_fw.profiles.base import BootError
from stickslip_fw.profiles.cia402 import Cia402Profile, cia402_adapter
from stickslip_fw.wire.ds402 import CW_DISABLE_VOLTAGE, CW_FAULT_RESET, State, TorqueScale
from stickslip_sim.drives.canopen_loopback import SyncLoopbackBus
from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode
from stickslip_sim.drives.model import DriveModel, DriveParams
from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario
from stickslip_sim.stairs.scenario import run_stairs

CFG = DrivesConfig(profile="cia402")


def _runner(ctl: str = "velocity", profile: str = "cia402", nodes: tuple[int, ...] = (2,),
            **kw: Any) -> LockstepRunner:
    scn = WheelScenario()
    setups = [WheelSetup(n, ctl, TractionParams(period=scn.period),  # type: ignore[arg-type]
                         PIDParams(period=scn.period, radius=scn.wheel.r)) for n in nodes]
    return LockstepRunner(setups, scn.wheels(nodes), DriveParams(), scn.period,
                          profile=profile, **kw)  # type: ignore[arg-type]


def _ticks(r: LockstepRunner, seconds: float) -> None:
    for _ in range(round(seconds / r.period)):
        r.tick()


# -- boot ------------------------------------------------------------------------------

def test_boot_configures_every_drive_reads_it_back_and_enables_it() -> None:
    r = _runner(nodes=(1, 2, 3, 4, 5, 6))
    rep = r.boot_report
    assert rep is not None and rep.nodes == (1, 2, 3, 4, 5, 6)
    emu = r.emu
    assert isinstance(emu, Cia402DriveEmulatorNode)
    for n in rep.nodes:
        assert emu.state(n) is State.OPERATION_ENABLED
        assert emu.nmt_state(n) == 5
        # what the master configured is what the drive holds (read from the drive's OD)
        assert emu.value(n, 0x6060) == 10
        assert (emu.value(n, 0x1A00, 0), emu.value(n, 0x1A00, 1), emu.value(n, 0x1A00, 2)) == (
            2, 0x60410010, 0x60640020)
        assert (emu.value(n, 0x1600, 0), emu.value(n, 0x1600, 1), emu.value(n, 0x1600, 2)) == (
            2, 0x60400010, 0x60710010)
        assert emu.value(n, 0x1800, 2) == 1 and emu.value(n, 0x1400, 2) == 1
        assert emu.value(n, 0x1017) == CFG.heartbeat_ms
        assert emu.value(n, 0x1016, 1) == (127 << 16) | CFG.consumer_ms
        assert emu.value(n, 0x6007) == 3 and emu.value(n, 0x1006) == 10_000
        info = rep.info[n]
        assert info["identity"]["vendor"] == 0xFB  # type: ignore[index]
        assert info["rated_torque_nm"] == pytest.approx(0.177)
        rb = info["read_back"]
        assert rb["0x1A00:1"] == 0x60410010 and rb["0x6072:0"] == emu.value(n, 0x6072)  # type: ignore[index]
        assert emu.value(n, 0x6072) == round(10.0 / (0.177 * 80 * 0.9) * 1000)


def test_boot_with_a_drive_that_does_not_answer_names_it_and_enables_nothing() -> None:
    scn = WheelScenario()
    plant = scn.wheels((1, 2))
    emu = Cia402DriveEmulatorNode(plant, {n: DriveModel(DriveParams()) for n in (1, 2)},
                                  scale=TorqueScale(0.177, 80.0, 0.9))
    emu.power_on(0.0)
    prof = Cia402Profile(cia402_adapter().codec,
                         DrivesConfig(profile="cia402", boot_timeout=0.3), 0.01)
    bus = SyncLoopbackBus(emu, lambda: 0.0)
    t0 = time.monotonic()
    with pytest.raises(BootError) as ei:
        prof.boot(bus, (1, 2, 3), clock=time.monotonic, sleep=time.sleep)
    bus.shutdown()
    msg = str(ei.value)
    assert "\n" not in msg and "node 3" in msg and "no drive was enabled" in msg
    assert "node 1" not in msg and "node 2" not in msg
    assert time.monotonic() - t0 >= 0.3  # after the timeout (the upper bound is the host's)
    assert all(emu.state(n) is not State.OPERATION_ENABLED for n in (1, 2))
    # nothing but NMT went to the drives: no SDO, no controlword
    assert {m.arbitration_id for m in bus.seen if m.arbitration_id < 0x700} == {0x000}


# -- the loop --------------------------------------------------------------------------

def test_single_wheel_agrees_with_the_native_profile() -> None:
    """Same controller, same plant: the per-mille torque resolution (0.0127 Nm at the wheel)
    is the only difference. Velocity control: slip and contact work within 0.5 %;
    the literal traction controller (chaotic stick-slip): within 3 %."""
    for ctl, tol in (("velocity", 0.005), ("traction", 0.03)):
        m = {p: _runner(ctl, p).run(WheelScenario().duration).metrics[2]
             for p in ("native", "cia402")}
        for k in ("slip_distance", "contact_work", "work_in"):
            a, b = getattr(m["native"], k), getattr(m["cia402"], k)
            assert b == pytest.approx(a, rel=tol), (ctl, k, a, b)


@pytest.mark.slow
def test_stairs_climb_agrees_with_the_native_profile() -> None:
    """The robot climbs with both profiles; totals within 5 %, arrival within 0.05 s
    (measured: velocity -0.03 % work, traction -3.0 % slip, -3.6 % contact work)."""
    for ctl in ("velocity", "traction"):
        a, b = run_stairs(ctl, profile="native"), run_stairs(ctl, profile="cia402")
        assert a.top and b.top
        assert b.time == pytest.approx(a.time, abs=0.05)
        ta, tb = a.totals(), b.totals()
        for k in ("slip_distance", "contact_work", "motor_energy"):
            assert tb[k] == pytest.approx(ta[k], rel=0.05), (ctl, k, ta[k], tb[k])


def test_drive_heartbeat_loss_gives_the_wheel_its_safe_action() -> None:
    r = _runner("velocity", nodes=(1, 2))
    emu = r.emu
    real = emu.heartbeats

    def without_2(t: float) -> list[Any]:
        return [m for m in real(t) if m.arbitration_id != 0x702]

    _ticks(r, 1.0)
    assert not any(rec.safe for rec in r.node.records())
    emu.heartbeats = without_2  # type: ignore[method-assign]
    safe_at = None
    for k in range(60):
        r.tick()
        recs = {rec.node: rec for rec in r.node.records()}
        assert not recs[1].safe
        if recs[2].safe and safe_at is None:
            safe_at = k
    assert safe_at is not None and 20 <= safe_at <= 45  # consumer time 0.3 s after the last
    assert r.node.rejects_frame().drive_mismatch == 0b10
    assert r.plant.omega(2) == pytest.approx(0.0, abs=0.05)  # quick stop: held


def test_controller_heartbeat_loss_quick_stops_the_drives() -> None:
    """The drives' consumer (0x1016) sees the controller's heartbeat stop: abort connection
    (0x6007 = 3, quick stop) and EMCY 0x8130; the controller sees the EMCY and flags it."""
    r = _runner("velocity", nodes=(1, 2))
    _ticks(r, 1.0)
    prof = r.node.profile
    real = prof.tick_messages
    prof.tick_messages = lambda tick, ts: []  # type: ignore[method-assign]
    _ticks(r, 0.5)
    emu = r.emu
    assert isinstance(emu, Cia402DriveEmulatorNode)
    assert all(emu.state(n) is State.QUICK_STOP_ACTIVE for n in (1, 2))
    assert r.node.drive_events >= 2
    assert all(rec.safe for rec in r.node.records())
    prof.tick_messages = real  # type: ignore[method-assign]


def test_emcy_fault_safe_action_and_explicit_reset() -> None:
    """An injected fault: EMCY, FAULT, the wheel's safe action; the controller never resets it;
    after an explicit fault reset (what ``stickslip drives reset`` does) the drive is
    walked back to OPERATION ENABLED and the wheel resumes."""
    r = _runner("velocity", nodes=(1, 2))
    _ticks(r, 1.0)
    emu = r.emu
    assert isinstance(emu, Cia402DriveEmulatorNode)
    for m in emu.inject_fault(2):  # the EMCY, broadcast: the controller takes it
        assert r.node.handle(m) == []
    _ticks(r, 1.0)
    assert emu.state(2) is State.FAULT and emu.state(1) is State.OPERATION_ENABLED
    recs = {rec.node: rec for rec in r.node.records()}
    assert recs[2].safe and not recs[1].safe and recs[2].torque == 0.0
    assert emu.value(2, 0x603F) == 0x2310
    # the explicit reset, by SDO as a bring-up tool does it
    net = canopen.Network()
    bus = SyncLoopbackBus(emu, r.clock)
    bus.attach_network(net)
    net.bus = bus
    tool = net.add_node(2, str(eds_path()))
    tool.sdo.RESPONSE_TIMEOUT = 0.05
    tool.sdo[0x6040].raw = CW_DISABLE_VOLTAGE
    tool.sdo[0x6040].raw = CW_FAULT_RESET
    bus.shutdown()
    for m in bus.seen:  # the drive's EMCY "error reset" is broadcast: the controller sees it
        if m.arbitration_id == 0x82:
            r.node.handle(m)
    assert any(m.arbitration_id == 0x82 and m.data[:2] == b"\0\0" for m in bus.seen)
    assert emu.state(2) is State.SWITCH_ON_DISABLED and emu.value(2, 0x603F) == 0
    _ticks(r, 1.0)
    assert emu.state(2) is State.OPERATION_ENABLED
    recs = {rec.node: rec for rec in r.node.records()}
    assert not recs[2].safe and recs[2].torque > 0.0
