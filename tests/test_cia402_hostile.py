"""Issue 17: the cia402 profile on a hostile bus, in lockstep (simulated clock, deterministic).

Each test feeds the original input of the issue from a third node on the bus (a third
endpoint of the lockstep channel: the controller and the drives both hear it) and checks what
the drive does (its applied torque), what the controller counted and reported.
"""

from __future__ import annotations

import struct
from typing import Any

import can
import pytest
from stickslip_fw.config import ConfigError, DrivesConfig, config_from_dict
from stickslip_fw.core.params import PIDParams, TractionParams
from stickslip_fw.node import WheelSetup
from stickslip_fw.node.setup import IntegrityPolicy
from stickslip_fw.profiles.base import BootError
from stickslip_fw.profiles.cia402 import Cia402Profile, cia402_adapter
from stickslip_fw.profiles.cia402.guard import sdo_download
from stickslip_fw.wire.ds402 import State, TorqueScale
from stickslip_fw.wire.frames import FrameError
from stickslip_sim.drives.canopen_loopback import SyncLoopbackBus
from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode
from stickslip_sim.drives.model import DriveMode, DriveModel, DriveParams
from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario


class Rig:
    """A booted cia402 lockstep run of wheels 1 and 2 and a rogue node on the same bus."""

    def __init__(self, **integrity: Any) -> None:
        scn = WheelScenario()
        setups = [WheelSetup(n, "velocity", TractionParams(period=scn.period),
                             PIDParams(period=scn.period, radius=scn.wheel.r)) for n in (1, 2)]
        self.r = LockstepRunner(setups, scn.wheels((1, 2)), DriveParams(), scn.period,
                                profile="cia402")
        if integrity:
            self.r.node.supervisor.policy = IntegrityPolicy(**integrity)
        self.rogue = self.r.channel.bus()
        emu = self.r.emu
        assert isinstance(emu, Cia402DriveEmulatorNode)
        self.emu = emu
        prof = self.r.node.profile
        assert isinstance(prof, Cia402Profile)
        self.prof = prof
        self.torque: list[float] = []  # [Nm] drive 2's torque in force per tick (HOLD: 0)

    def send(self, can_id: int, data: bytes) -> None:
        self.rogue.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def ticks(self, n: int, each: Any = None) -> None:
        for _ in range(n):
            if each is not None:
                each()
            self.r.tick()
            self.rogue.drain()
            a = self.emu.drives[2].applied  # the torque command in force in the drive
            self.torque.append(a.torque if a.enable and a.mode is DriveMode.TORQUE else 0.0)

    def rec(self, node: int) -> Any:
        return {x.node: x for x in self.r.node.records()}[node]

    def report(self, node: int = 2) -> dict[str, Any]:
        rep = self.prof.report()["drives"]
        assert isinstance(rep, dict)
        out = rep[str(node)]
        assert isinstance(out, dict)
        return out

    def first_zero(self, start: int) -> int:
        """Ticks from ``start`` until drive 2 applies no torque."""
        return next(k for k, t in enumerate(self.torque[start:]) if abs(t) < 1e-9)


def booted() -> Rig:
    g = Rig()
    g.ticks(100)
    assert abs(g.torque[-1]) > 0.1 and g.emu.state(2) is State.OPERATION_ENABLED
    return g


def test_c1_foreign_pre_operational_escalates_to_sdo_then_reboots() -> None:
    g = booted()
    before = g.torque[-1]
    g.send(0x000, bytes([0x80, 0x02]))  # 000#8002
    start = len(g.torque)
    g.ticks(300)
    assert g.r.node.rejected["foreign_nmt"] == 1 and g.r.node.foreign_seen == 1
    stop = g.first_zero(start)
    assert stop <= 6, stop  # quick stop by SDO at tick 3 (PDO ignored in PRE-OPERATIONAL)
    rep = g.report()
    assert rep["sdo_escalations"] == 1 and rep["safe_action_failed"] == 0
    assert rep["foreign"] == {"nmt": 1}
    assert any("quick stop by SDO" in p for p in g.prof.problems)  # said so: non-zero exit
    assert any("foreign NMT command 0x80" in p for p in g.prof.problems)
    # (the drive's NMT state showed it: no guess, no precaution; the re-boot is said)
    assert g.prof.warnings == ["drive 2: re-boot 1 (NMT state 127)"], g.prof.warnings
    # then re-booted (bounded) and back in OPERATION ENABLED, taking torque again
    assert rep["reboots"] == 1 and rep["reboot_failures"] == 0
    assert g.emu.nmt_state(2) == 5 and g.emu.state(2) is State.OPERATION_ENABLED
    assert abs(g.torque[-1]) > 0.1 and rep["down_ticks"] > 0
    print(f"C1: torque {before:.2f} Nm -> 0 in {stop} ticks")


def test_c2_rpdo1_invalidated_by_sdo_is_drift_stopped_and_repaired() -> None:
    g = booted()
    g.send(0x602, sdo_download(2, 0x1400, 1, 0x80000202, 4).data)
    start = len(g.torque)
    g.ticks(300)
    assert g.r.node.rejected["foreign_sdo"] == 1
    assert g.r.node.rejected["unknown"] == 0
    rep = g.report()
    assert rep["drifts"] == 1 and rep["sdo_escalations"] == 1
    stop = g.first_zero(start)
    assert stop <= 25, stop
    assert any("0x1400:1" in p for p in g.prof.problems)
    assert rep["reboots"] == 1 and g.emu.value(2, 0x1400, 1) & 0x80000000 == 0
    assert abs(g.torque[-1]) > 0.1
    print(f"C2: torque to 0 in {stop} ticks after the SDO write")


def test_c2_rpdo1_moved_and_a_rogue_on_the_new_id_is_foreign() -> None:
    g = booted()
    g.send(0x602, sdo_download(2, 0x1400, 1, 0x80000202, 4).data)
    g.send(0x602, sdo_download(2, 0x1400, 1, 0x302, 4).data)
    g.ticks(3, each=lambda: g.send(0x302, struct.pack("<Hh", 0x0F, 500)))
    assert g.r.node.rejected["foreign_rpdo"] == 3
    g.ticks(30, each=lambda: g.send(0x302, struct.pack("<Hh", 0x0F, 500)))
    rep = g.report()
    assert rep["drifts"] == 1 and g.prof.problems
    assert g.rec(2).safe  # its wheel is down; the rogue's id is counted, never trusted


def test_c3_implausible_rated_torque_refused() -> None:
    with pytest.raises(ConfigError):
        config_from_dict({"drives": {"rated_torque_unit": 1e-9}}, "x.toml")
    scn = WheelScenario()
    emu = Cia402DriveEmulatorNode(scn.wheels((1,)), {1: DriveModel(DriveParams())},
                                  scale=TorqueScale(0.177, 80.0, 0.9))
    emu.power_on(0.0)
    emu.slaves[1].store(0x6076, 0, 1)  # the pre-boot SDO write 0x6076 = 1
    prof = Cia402Profile(cia402_adapter().codec, DrivesConfig(profile="cia402"), 0.01)
    bus = SyncLoopbackBus(emu, lambda: 0.0)
    with pytest.raises(BootError, match=r"0x6076 = 1 .*not plausible"):
        prof.boot(bus, (1,))
    bus.shutdown()
    assert emu.value(1, 0x6072) == 1000  # nothing written
    assert emu.state(1) is not State.OPERATION_ENABLED


def test_c3_no_command_beyond_the_configured_limit() -> None:
    g = booted()
    m = g.prof.command_message(2, 1e6, True, 0, 0)
    pm = struct.unpack("<Hh", bytes(m.data))[1]
    assert pm == g.emu.value(2, 0x6072) == 785


def test_c4_unknown_statusword_is_a_named_fault_not_an_exception() -> None:
    g = booted()
    fc = cia402_adapter().codec.message("TPDO1_2")
    msg = can.Message(arbitration_id=0x182, data=fc.pack(0x0001, 0), is_extended_id=False)
    with pytest.raises(FrameError):  # what the daemon's shutdown wait catches
        g.prof.decode_feedback(2, msg)
    g.ticks(5, each=lambda: g.send(0x182, bytes(msg.data)))
    rej = g.r.node.rejected
    assert rej["internal"] == 0 and rej["bad_statusword"] >= 5
    assert g.report()["unknown_statuswords"] >= 5


def test_c5_foreign_rpdo_flood_is_stopped_by_nmt_stop_confirmed() -> None:
    g = booted()
    g.r.node.supervisor.policy = IntegrityPolicy(foreign_controller="safe_stop")
    flood = struct.pack("<Hh", 0x0F, 785)  # 10 Nm at the wheel, 50 per tick (5 kHz)

    def burst() -> None:
        for _ in range(50):
            g.send(0x202, flood)
    start = len(g.torque)
    g.ticks(60, each=burst)
    assert g.r.node.safe_stop_reason is not None
    rep = g.report()
    assert rep["nmt_escalations"] >= 1 and rep["safe_action_failed"] == 0
    assert g.emu.nmt_state(2) == 4  # STOPPED: RPDOs ignored, 0x6007 quick stop applied
    assert all(abs(t) < 1e-9 for t in g.torque[-30:])
    held = g.first_zero(start + 5)
    print(f"C5: max torque in the flood {max(map(abs, g.torque[start:])):.2f} Nm, "
          f"0 from tick {held + 5}, confirm {rep['confirm_ticks_max']} ticks")


@pytest.mark.parametrize("index,value", [(0x6060, 9), (0x6072, 0), (0x1016, 0), (0x6007, 0)])
def test_m1_rogue_sdo_writes_are_read_back_and_repaired(index: int, value: int) -> None:
    g = booted()
    sub = 1 if index == 0x1016 else 0
    size = {0x6060: 1, 0x6072: 2, 0x1016: 4, 0x6007: 2}[index]
    g.send(0x602, sdo_download(2, index, sub, value, size).data)
    start = len(g.torque)
    g.ticks(300)
    rep = g.report()
    assert rep["drifts"] == 1 and rep["reboots"] == 1, rep
    assert g.emu.value(2, 0x6060) == 10 and g.emu.value(2, 0x6072) == 785
    assert g.emu.value(2, 0x1016, 1) != 0 and g.emu.value(2, 0x6007) == 3
    assert g.emu.state(2) is State.OPERATION_ENABLED
    before = max(abs(t) for t in g.torque[start - 20:start])
    zero = start + g.first_zero(start)
    after = max(abs(t) for t in g.torque[zero:])
    # no wind-up step on restore (it stepped to 4.4 Nm): the PID resumes bumpless from zero
    # torque, so the first command and every rise after it is about one integrator step
    # ki e T at rest (e = omega_ref), not the error integrated over the ticks it was down
    pid = PIDParams(period=0.01, radius=WheelScenario().wheel.r)
    step = pid.ki * pid.omega_ref * pid.period  # [Nm] 0.3
    rise = [b - a for a, b in zip(g.torque[zero:], g.torque[zero + 1:], strict=False)]
    assert max(rise) <= 3 * step, (max(rise), step)
    print(f"M1 0x{index:04X}={value}: torque {before:.2f} Nm, 0 after {zero - start} ticks, "
          f"largest after restore {after:.2f} Nm")


@pytest.mark.parametrize("frame", [
    (0x082, bytes([0x10, 0x23, 0x01, 0, 0, 0, 0, 0])),  # forged EMCY 0x2310
    (0x702, bytes([0x04])),  # forged heartbeat: STOPPED
    (0x000, bytes([0x02, 0x02])),  # foreign NMT stop
    (0x000, bytes([0x82, 0x02])),  # foreign NMT reset communication
])
def test_m2_a_wheel_taken_down_comes_back(frame: tuple[int, bytes]) -> None:
    g = booted()
    g.send(*frame)
    g.ticks(400)
    rep = g.report()
    if frame[0] != 0x702:  # (a forged heartbeat may be overtaken by the drive's own at once)
        assert rep["down_ticks"] > 0
    assert g.emu.state(2) is State.OPERATION_ENABLED and g.emu.nmt_state(2) == 5
    assert not g.rec(2).safe and abs(g.torque[-1]) > 0.1
    if frame[0] == 0x082:
        assert rep["emcy_unconfirmed"] == 1


def test_m3_second_master_resets_every_drive_counted_foreign_and_rebooted() -> None:
    g = booted()
    g.send(0x000, bytes([0x82, 0x00]))
    g.ticks(10)
    assert g.r.node.rejected["foreign_nmt"] == 1 and g.r.node.foreign_seen == 1
    assert g.rec(1).safe and g.rec(2).safe
    g.ticks(400)
    for n in (1, 2):
        assert g.report(n)["reboots"] == 1
        assert g.emu.state(n) is State.OPERATION_ENABLED


def test_m4_drive_disabled_by_another_node_is_not_re_enabled() -> None:
    g = booted()
    g.send(0x602, sdo_download(2, 0x6040, 0, 0x0006, 2).data)  # shutdown by SDO
    g.ticks(100)
    assert g.emu.state(2) in (State.READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED)
    assert all(abs(t) < 1e-9 for t in g.torque[-97:])
    assert g.report()["disabled_by_other"] and g.prof.problems
    assert not g.rec(1).safe


def test_shutdown_leaves_no_latched_error() -> None:
    g = booted()
    node, emu = g.r.node, g.emu
    t = g.r.clock()
    for step in range(len(node.profile.shutdown_steps)):
        for m in node.shutdown_messages(t, step):
            emu.handle(m, t)
        sync = node.start_tick(t)
        for m in emu.handle(sync, t):
            if m.arbitration_id in node.feedback_ids:
                node.profile.decode_feedback(node.feedback_ids[m.arbitration_id], m)
        emu.advance(0.01)
        t += 0.01
    released = set()
    for m in g.prof.release_messages():
        for a in emu.handle(m, t):
            n = g.prof.released(a)
            if n is not None:
                released.add(n)
    assert released == {1, 2}
    emu.advance(2.0)  # our heartbeat is gone now
    emu.heartbeats(emu.t)
    for n in (1, 2):
        assert emu.value(n, 0x1001) == 0
        assert emu.state(n) in (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON)


def test_modes_of_operation_range_checked() -> None:
    """0x6060 = 77 is refused with an SDO abort (range); 9 (CSV) is an EPOS4 mode."""
    g = booted()
    g.send(0x602, sdo_download(2, 0x6060, 0, 77, 1).data)
    g.r.tick()
    answers = [m for m in g.rogue.drain() if m.arbitration_id == 0x582]
    assert answers and answers[0].data[0] == 0x80
    assert struct.unpack_from("<L", answers[0].data, 4)[0] == 0x06090030
    assert g.emu.value(2, 0x6060) == 10


@pytest.mark.parametrize("late", [5, 12])
def test_late_answers_of_a_starved_host_are_not_taken_for_a_drive_ignoring_its_safe_action(
        late: int) -> None:
    """Drive 2's answers reach the loop ``late`` ticks late from some tick on (a host that
    starves the drives: CI failed on it). The loop goes safe on the silence; the answers then
    owed still show OPERATION ENABLED, and they are not taken for a drive that ignores its
    quick stop: no escalation, no problem, and the first answer after the quick stop took
    effect confirms it. (An escalation on the late answers made the run fail.)"""
    g = booted()
    cb = g.r.ctrl_bus
    drain = cb.drain
    held: list[tuple[int, can.Message]] = []
    calls = [0]

    def starved() -> list[can.Message]:
        calls[0] += 1
        out = []
        for m in drain():
            if m.arbitration_id == 0x182:  # drive 2's TPDO1
                held.append((calls[0], m))
            else:
                out.append(m)
        while held and held[0][0] <= calls[0] - late:
            out.append(held.pop(0)[1])
        return out

    cb.drain = starved  # type: ignore[method-assign]
    start = len(g.torque)
    g.ticks(120)
    rep = g.report()
    assert g.rec(2).stale is False  # the late answers are taken again
    assert g.r.node.supervisor.safe_stop_reason is None
    assert rep["sdo_escalations"] == 0 and rep["nmt_escalations"] == 0, rep
    assert rep["safe_action_failed"] == 0 and g.prof.problems == [], g.prof.problems
    assert rep["down_ticks"] >= 1 and g.first_zero(start) <= 10  # the drive did stop
