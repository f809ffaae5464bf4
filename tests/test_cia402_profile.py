"""The cia402 drive profile, loop side: frames in and out, no bus (see also test_cia402_boot)."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import can
import cantools
import pytest
from stickslip_dbc import cia402_dbc_path, dbc_path
from stickslip_dbc.build_cia402 import build
from stickslip_fw.config import DrivesConfig, default_config
from stickslip_fw.node import ControllerNode, WheelSetup
from stickslip_fw.profiles.cia402 import SYNC_OVERFLOW, Cia402Profile, cia402_adapter
from stickslip_fw.profiles.registry import make_profile
from stickslip_fw.wire.drive_status import (
    STATUS_ENABLED,
    STATUS_FAULT,
    STATUS_TIMEOUT,
)
from stickslip_fw.wire.drive_status import STATUS_TORQUE_LIMITED as STATUS_LIMITED
from stickslip_fw.wire.ds402 import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    SW_INTERNAL_LIMIT,
    State,
    TorqueScale,
    statusword,
)
from stickslip_fw.wire.frames import MODE_HOLD, MODE_TORQUE

CANTOOLS = Path(sys.executable).with_name("cantools")


@pytest.fixture
def prof() -> Cia402Profile:
    ad = cia402_adapter()
    p = Cia402Profile(ad.codec, DrivesConfig(profile="cia402"), 0.01)
    for d in p.drives.values():
        d.scale = TorqueScale(0.177, 80.0, 0.9)
    return p


def _tpdo(p: Cia402Profile, node: int, sw: int, pos: int) -> can.Message:
    fc = p.codec.message(f"TPDO1_{node}")
    return can.Message(arbitration_id=fc.frame_id, data=fc.pack(sw, pos), is_extended_id=False)


def _rpdo(p: Cia402Profile, msg: can.Message) -> tuple[int, int]:
    name, sig = p.codec.decode(msg.arbitration_id, bytes(msg.data))
    assert name.startswith("RPDO1_")
    return int(sig["controlword"]), int(sig["target_torque"])


# -- the DBC -------------------------------------------------------------------------------

def test_the_shipped_cia402_dbc_is_what_the_generator_builds() -> None:
    assert cia402_dbc_path().read_text() == build()


def test_cantools_dump_reads_the_cia402_dbc() -> None:
    r = subprocess.run([str(CANTOOLS), "dump", str(cia402_dbc_path())], capture_output=True,
                       text=True, timeout=60, check=False)
    assert r.returncode == 0, r.stderr
    assert "TPDO1_3" in r.stdout and "0x183" in r.stdout and "RPDO1_6" in r.stdout


def test_cia402_dbc_ids_and_the_controller_frames_are_the_native_ones() -> None:
    db = cantools.database.load_file(str(cia402_dbc_path()))
    native = cantools.database.load_file(str(dbc_path()))
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids["NMT"] == 0 and ids["SYNC"] == 0x080 and ids["CTRL_HEARTBEAT"] == 0x77F
    for n in range(1, 7):
        assert (ids[f"EMCY_{n}"], ids[f"TPDO1_{n}"], ids[f"RPDO1_{n}"], ids[f"SDO_TX_{n}"],
                ids[f"SDO_RX_{n}"], ids[f"HEARTBEAT_{n}"]) == (
            0x80 + n, 0x180 + n, 0x200 + n, 0x580 + n, 0x600 + n, 0x700 + n)
    assert len(set(ids.values())) == len(ids)
    for m in native.messages:
        if m.name.startswith(("CTRL_", "TUNE_")):
            c = db.get_message_by_name(m.name)
            assert c.frame_id == m.frame_id
            assert [(s.name, s.start, s.length, s.is_signed, s.scale, s.is_float, s.choices)
                    for s in c.signals] == [
                (s.name, s.start, s.length, s.is_signed, s.scale, s.is_float, s.choices)
                for s in m.signals]


def test_every_pdo_round_trips(prof: Cia402Profile) -> None:
    for n in prof.nodes:
        m = _tpdo(prof, n, 0x1237, -2**31)
        assert prof.codec.message(f"TPDO1_{n}").unpack(m.data) == (0x1237, -2**31)
        r = prof.codec.message(f"RPDO1_{n}")
        assert r.unpack(r.pack(0x000F, -32768)) == (0x000F, -32768)


# -- SYNC, feedback, status ----------------------------------------------------------------

def test_sync_counter_runs_1_to_240_across_the_node_counter_wrap(prof: Cia402Profile) -> None:
    seen = [prof.sync_message(k & 0xFF, k * 0.01).data[0] for k in range(600)]
    assert seen[:3] == [1, 2, 3] and seen[239] == 240 and seen[240] == 1
    assert all(b == a % SYNC_OVERFLOW + 1 for a, b in itertools.pairwise(seen))


def test_feedback_sample_time_is_the_sync_time_and_answers_the_current_sync(
        prof: Cia402Profile) -> None:
    prof.sync_message(17, 2.5)
    fb = prof.decode_feedback(3, _tpdo(prof, 3, statusword(State.OPERATION_ENABLED), 1234))
    assert (fb.node, fb.count, fb.sync) == (3, 1234, 17)
    assert fb.sample_time_us == 2_500_000 & 0xFFFFF
    prof.sync_sent(2.5004)  # the daemon's actual send time
    fb = prof.decode_feedback(3, _tpdo(prof, 3, statusword(State.OPERATION_ENABLED), 1234))
    assert fb.sample_time_us == 2_500_400 & 0xFFFFF


@pytest.mark.parametrize(("state", "mode", "bits"), [
    (State.OPERATION_ENABLED, MODE_TORQUE, STATUS_ENABLED),
    (State.QUICK_STOP_ACTIVE, MODE_HOLD, STATUS_ENABLED),
    (State.QUICK_STOP_ACTIVE, MODE_TORQUE, STATUS_ENABLED | STATUS_TIMEOUT),
    (State.SWITCHED_ON, MODE_TORQUE, 0),
    (State.SWITCH_ON_DISABLED, MODE_TORQUE, 0),
    (State.FAULT, MODE_TORQUE, STATUS_FAULT),
    (State.FAULT_REACTION_ACTIVE, MODE_TORQUE, STATUS_FAULT),
])
def test_statusword_maps_to_the_node_status_bits(prof: Cia402Profile, state: State, mode: int,
                                                 bits: int) -> None:
    prof.command_message(2, 0.0, True, mode, 0)
    fb = prof.decode_feedback(2, _tpdo(prof, 2, statusword(state), 0))
    assert fb.status == bits
    fb = prof.decode_feedback(2, _tpdo(prof, 2, statusword(state) | SW_INTERNAL_LIMIT, 0))
    assert fb.status == bits | STATUS_LIMITED


# -- commands ------------------------------------------------------------------------------

@pytest.mark.parametrize(("state", "enable", "mode", "cw"), [
    (State.SWITCH_ON_DISABLED, True, MODE_TORQUE, CW_SHUTDOWN),
    (State.READY_TO_SWITCH_ON, True, MODE_TORQUE, CW_SWITCH_ON),
    (State.SWITCHED_ON, True, MODE_TORQUE, CW_ENABLE_OPERATION),
    (State.OPERATION_ENABLED, True, MODE_TORQUE, CW_ENABLE_OPERATION),
    (State.OPERATION_ENABLED, True, MODE_HOLD, CW_QUICK_STOP),
    (State.QUICK_STOP_ACTIVE, True, MODE_HOLD, CW_QUICK_STOP),
    (State.QUICK_STOP_ACTIVE, True, MODE_TORQUE, CW_ENABLE_OPERATION),
    (State.QUICK_STOP_ACTIVE, False, MODE_HOLD, CW_DISABLE_VOLTAGE),
    (State.OPERATION_ENABLED, False, MODE_HOLD, CW_SHUTDOWN),
    (State.FAULT, True, MODE_TORQUE, CW_DISABLE_VOLTAGE),  # never a fault reset
    (State.FAULT, False, MODE_HOLD, CW_DISABLE_VOLTAGE),
])
def test_controlword_for_each_state_and_command(prof: Cia402Profile, state: State, enable: bool,
                                                mode: int, cw: int) -> None:
    prof.decode_feedback(4, _tpdo(prof, 4, statusword(state), 0))
    got, _ = _rpdo(prof, prof.command_message(4, 1.0, enable, mode, 0))
    assert got == cw


def test_target_torque_in_per_mille_of_the_rated_motor_torque(prof: Cia402Profile) -> None:
    prof.decode_feedback(1, _tpdo(prof, 1, statusword(State.OPERATION_ENABLED), 0))
    per_pm = 0.177e-3 * 80 * 0.9  # [Nm at the wheel] per unit
    for tq in (0.0, 1.0, -2.5, 7.3):
        _, pm = _rpdo(prof, prof.command_message(1, tq, True, MODE_TORQUE, 0))
        assert pm == round(tq / per_pm)
        assert abs(pm * per_pm - tq) <= per_pm / 2 + 1e-12
    _, pm = _rpdo(prof, prof.command_message(1, 5.0, True, MODE_HOLD, 0))
    assert pm == 0  # hold: no torque asked
    prof.decode_feedback(1, _tpdo(prof, 1, statusword(State.SWITCHED_ON), 0))
    _, pm = _rpdo(prof, prof.command_message(1, 5.0, True, MODE_TORQUE, 0))
    assert pm == 0  # not enabled yet: enabling goes with zero torque


# -- drive frames: heartbeats and emergencies ----------------------------------------------

def _hb(node: int, state: int = 5) -> can.Message:
    return can.Message(arbitration_id=0x700 + node, data=bytes([state]), is_extended_id=False)


def _emcy(node: int, code: int, reg: int) -> can.Message:
    return can.Message(arbitration_id=0x80 + node,
                       data=code.to_bytes(2, "little") + bytes([reg, 0, 0, 0, 0, 0]),
                       is_extended_id=False)


def _enabled(p: Cia402Profile) -> None:
    for n in p.nodes:
        p.decode_feedback(n, _tpdo(p, n, statusword(State.OPERATION_ENABLED), 0))


def test_heartbeat_loss_takes_a_drive_down_after_the_consumer_time(prof: Cia402Profile) -> None:
    _enabled(prof)
    assert prof.drives_down(0.0) == []
    for k in range(1, 45):  # 0.44 s; drive 5 stops at 0.1 s, consumer time 0.3 s
        t = k * 0.01
        prof.sync_message(k, t)
        for n in prof.nodes:
            if n != 5 or t <= 0.1:
                prof.drive_frame(_hb(n))
        down = prof.drives_down(t)
        if t <= 0.1 + 0.3 + 1e-9:
            assert down == [], t
    assert [d.node for d in down] == [5] and "heartbeat" in down[0].reason


def test_nmt_not_operational_takes_a_drive_down(prof: Cia402Profile) -> None:
    _enabled(prof)
    prof.drive_frame(_hb(2, 127))
    assert [d.node for d in prof.drives_down(0.0)] == [2]


def test_emcy_is_decoded_and_latched_until_the_drive_is_reset(prof: Cia402Profile) -> None:
    _enabled(prof)
    prof.sync_message(1, 0.01)
    note = prof.drive_frame(_emcy(3, 0x2310, 0x03))
    assert note is not None and "0x2310" in note and "overcurrent" in note and "0x03" in note
    assert prof.emergencies == 1
    # a sample taken before the EMCY arrived still shows OPERATION ENABLED: still down
    prof.decode_feedback(3, _tpdo(prof, 3, statusword(State.OPERATION_ENABLED), 0))
    assert [d.node for d in prof.drives_down(0.01)] == [3]  # pending until the error reset
    prof.sync_message(2, 0.02)
    prof.decode_feedback(3, _tpdo(prof, 3, statusword(State.FAULT), 0))
    assert [d.node for d in prof.drives_down(0.02)] == [3]
    # in FAULT the controller never resets it; after `drives reset` it comes back (the
    # drive's EMCY "error reset" clears the pending error)
    _, _ = _rpdo(prof, prof.command_message(3, 1.0, True, MODE_TORQUE, 2))
    prof.sync_message(3, 0.03)
    prof.decode_feedback(3, _tpdo(prof, 3, statusword(State.SWITCH_ON_DISABLED), 0))
    down = prof.drives_down(0.03)
    assert [d.node for d in down] == [3] and "0x2310" in down[0].reason  # EMCY pending
    assert "error reset" in (prof.drive_frame(_emcy(3, 0x0000, 0)) or "")
    down = prof.drives_down(0.03)
    assert [d.node for d in down] == [3] and "enabling" in down[0].reason
    cw, pm = _rpdo(prof, prof.command_message(3, 1.0, True, MODE_TORQUE, 3))
    assert (cw, pm) == (CW_SHUTDOWN, 0)  # walks up again with zero torque
    prof.sync_message(4, 0.04)
    prof.decode_feedback(3, _tpdo(prof, 3, statusword(State.OPERATION_ENABLED), 0))
    assert prof.drives_down(0.04) == []


def test_controller_heartbeat_every_heartbeat_ms(prof: Cia402Profile) -> None:
    sent = [k for k in range(100) if prof.tick_messages(k, k * 0.01)]
    assert sent == list(range(0, 100, 10))
    (m,) = prof.tick_messages(0, 0.0)
    assert (m.arbitration_id, bytes(m.data)) == (0x77F, b"\x05")


# -- in the node ---------------------------------------------------------------------------

def test_the_node_runs_unchanged_on_the_cia402_profile() -> None:
    """A down drive (EMCY, then FAULT) gets the safe action (0 Nm, quick stop), flagged in
    telemetry and CTRL_REJECTS; the others keep going."""
    cfg = default_config()
    ad, prof = make_profile(cfg, name="cia402")
    assert isinstance(prof, Cia402Profile)
    node = ControllerNode([WheelSetup(1, "velocity"), WheelSetup(2, "velocity")], ad, 0.01,
                          profile=prof)
    ids = {m.name: m.frame_id for m in ad.codec.db.messages}
    tq: dict[int, list[tuple[int, int]]] = {1: [], 2: []}
    for k in range(30):
        sync = node.start_tick(k * 0.01)
        assert sync.arbitration_id == 0x080 and len(sync.data) == 1
        for n in (1, 2):
            st = State.FAULT if n == 2 and k > 20 else State.OPERATION_ENABLED
            node.handle(_tpdo(prof, n, statusword(st), 0))
            node.handle(_hb(n))
        if k == 20:
            node.handle(_emcy(2, 0x2310, 1))
        out = node.finish_tick(k * 0.01)
        for m in out:
            if m.arbitration_id in (ids["RPDO1_1"], ids["RPDO1_2"]):
                tq[m.arbitration_id - 0x200].append(_rpdo(prof, m))
    assert all(cw == CW_ENABLE_OPERATION for cw, _ in tq[1])
    assert tq[1][-1][1] > 0  # PID pushes to reach v_ref
    assert tq[2][19][1] > 0
    assert tq[2][20] == (CW_QUICK_STOP, 0)  # EMCY: the safe action at once
    assert tq[2][-1] == (CW_DISABLE_VOLTAGE, 0)  # in FAULT: no torque, never a reset
    recs = {r.node: r for r in node.records()}
    assert recs[2].safe and not recs[1].safe
    assert node.rejects_frame().drive_mismatch == 0b10
    assert node.drive_events == 1


def test_hostile_frames_on_the_cia402_ids_never_raise_and_are_counted() -> None:
    """Wrong lengths on TPDO1, EMCY and heartbeat ids, remote/extended/error frames: taken,
    rejected and counted, never an exception; commands stay encodable."""
    cfg = default_config()
    ad, prof = make_profile(cfg, name="cia402")
    node = ControllerNode([WheelSetup(n, "velocity") for n in (1, 2)], ad, 0.01, profile=prof)
    node.start_tick(0.0)
    junk = []
    for fid in (0x181, 0x182, 0x081, 0x082, 0x701, 0x702, 0x080, 0x201):
        for n in (0, 1, 3, 5, 7, 8):
            junk.append(can.Message(arbitration_id=fid, data=bytes([0xFF] * n), dlc=n,
                                    is_extended_id=False, check=False))
        junk.append(can.Message(arbitration_id=fid, is_remote_frame=True, is_extended_id=False,
                                check=False))
        junk.append(can.Message(arbitration_id=fid, is_error_frame=True, check=False))
    for m in junk:
        assert node.handle(m) == []
    assert node.rejected["internal"] == 0
    assert node.rejected["malformed"] >= 2 * 5  # TPDO1 of a wrong length, both drives
    assert node.rejected["foreign_sync"] > 0 and node.rejected["foreign_command"] > 0
    assert node.drive_events > 0  # the malformed EMCYs were reported
    out = node.finish_tick(0.0)
    assert len([m for m in out if m.arbitration_id in (0x201, 0x202)]) == 2
