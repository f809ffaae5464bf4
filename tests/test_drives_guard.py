"""Issue 24's bring-up findings, in-process (the emulated EPOS4 slaves on a virtual bus, as
tests/test_drives_cli.py): the drive's own guard of ``drives jog``, ``drives set`` refusing
what enables or commands, the only-master listen and its floor, the tools beside a running
(or booting) daemon, ``--settle nan``.

The real SIGKILL of a real ``drives jog`` process is in tests/test_redteam_tools.py (hil).
"""

from __future__ import annotations

import json
import struct
import threading
import time
from collections.abc import Callable, Iterator

import can
import pytest
from stickslip_fw.bringup.drives import DriveLink
from stickslip_fw.bringup.guard import (
    GUARD_ABORT_OPTION,
    GUARD_BEAT_S,
    GUARD_CONSUMER_MS,
    GUARD_ID,
    DriveGuard,
    master_frame,
)
from stickslip_fw.bringup.jog import _step
from stickslip_fw.wire import ds402
from stickslip_sim.config import build_drives, build_plant, emulator_config
from stickslip_sim.drives.cia402 import Cia402DriveEmulatorNode
from test_drives_cli import FAST, Slaves, error_line, run

DISABLED = (ds402.State.READY_TO_SWITCH_ON, ds402.State.SWITCH_ON_DISABLED)


@pytest.fixture
def slaves() -> Iterator[Slaves]:
    s = Slaves((2, 3, 4))
    yield s
    s.close()


def _record(s: Slaves) -> can.BusABC:
    return can.Bus(interface="virtual", channel=s.channel)


def _frames(rec: can.BusABC) -> list[can.Message]:
    out = []
    while (m := rec.recv(0)) is not None:
        out.append(m)
    rec.shutdown()
    return out


def _enable_by_hand(link: DriveLink, node: int, per_mille: int) -> None:
    """What a forced `drives set` sequence (or a jog before its end) leaves: CST, enabled,
    a target torque."""
    link.download(node, 0x6060, 0, struct.pack("<b", ds402.MODE_CST), "mode")
    for cw, st in ((ds402.CW_SHUTDOWN, "READY TO SWITCH ON"), (ds402.CW_SWITCH_ON, "SWITCHED ON"),
                   (ds402.CW_ENABLE_OPERATION, "OPERATION ENABLED")):
        _step(link, node, cw, (st,), 1.0, "step")
    link.download(node, 0x6071, 0, struct.pack("<h", per_mille), "target torque")


# ---------------------------------------------------------------- the drive guards the jog


def test_jog_arms_the_drives_guard_and_restores_what_it_found(slaves: Slaves) -> None:
    emu = slaves.emu.slaves[2]
    found = {k: emu.value(*k) for k in ((0x1016, 1), (0x6007, 0), (0x6060, 0), (0x6071, 0))}
    seen: dict[str, int] = {}

    def during(msg: can.Message) -> None:  # the drive's objects while it is enabled
        if slaves.emu.state(2) is ds402.State.OPERATION_ENABLED and not seen:
            seen["consumer"] = emu.value(0x1016, 1)
            seen["abort"] = emu.value(0x6007)

    slaves.hooks.append(during)
    rec = _record(slaves)
    code, out = run(slaves, "jog", "2", "--torque", "1", "--seconds", "0.3", "--listen", "0.2",
                    "--json", *FAST)
    frames = _frames(rec)
    assert code == 0, out
    res = json.loads(out)
    assert res["ok"] and res["guarded"] and res["restored"] and res["restore_errors"] == []
    # armed before the drive was enabled, with our id and consumer time, 0x6007 disable voltage
    assert seen == {"consumer": GUARD_ID << 16 | GUARD_CONSUMER_MS,
                    "abort": GUARD_ABORT_OPTION}
    # and everything as found afterwards, the drive back in SWITCH ON DISABLED
    assert {k: emu.value(*k) for k in found} == found
    assert slaves.state(2) is ds402.State.SWITCH_ON_DISABLED
    assert emu.value(0x1001) == 0  # our heartbeat stopped after the consumer was released
    beats = [m for m in frames if m.arbitration_id == 0x700 + GUARD_ID]
    assert beats and all(bytes(m.data) == b"\x05" for m in beats)


def test_a_killed_jog_leaves_the_drive_disabled_by_its_own_guard(slaves: Slaves) -> None:
    """A jog killed while the drive applies torque (its heartbeat stops, nothing is written
    after): the drive disables itself (0x6007 = disable voltage) and raises EMCY 0x8130, not
    before the consumer time after our last heartbeat; a later jog of another drive (with its
    SYNC) does not move it."""
    rec = _record(slaves)
    link = DriveLink(can.Bus(interface="virtual", channel=slaves.channel), 0.5)
    guard = DriveGuard(link, 2)
    guard.arm()
    _enable_by_hand(link, 2, 157)  # the issue's 157 per mille (2 Nm)
    assert slaves.state(2) is ds402.State.OPERATION_ENABLED
    guard._task.stop()  # SIGKILL: the heartbeat stops, nothing else is sent
    link.network.disconnect()
    t_end = time.monotonic() + 5.0
    while slaves.state(2) is not ds402.State.SWITCH_ON_DISABLED and time.monotonic() < t_end:
        time.sleep(0.01)
    frames = _frames(rec)
    assert slaves.state(2) is ds402.State.SWITCH_ON_DISABLED
    last_beat = max(m.timestamp for m in frames if m.arbitration_id == 0x700 + GUARD_ID)
    emcy = [m for m in frames if m.arbitration_id == 0x082
            and struct.unpack_from("<H", bytes(m.data))[0] == 0x8130]
    assert emcy and emcy[0].timestamp - last_beat >= GUARD_CONSUMER_MS / 1000 - 0.01
    # a later jog of drive 4 sends SYNC: drive 2 stays disabled and applies nothing
    code, out = run(slaves, "jog", "4", "--torque", "1", "--seconds", "0.3", "--listen", "0.2",
                    *FAST)
    assert code == 0, out
    assert slaves.state(2) is ds402.State.SWITCH_ON_DISABLED
    assert slaves.emu.value(2, 0x6077) == 0


def test_the_emulated_drive_disables_itself_within_the_consumer_time() -> None:
    """Lockstep (explicit times): the EPOS4 emulator fires its consumer exactly when the
    consumer time after the last heartbeat has passed, and 0x6007 = 2 disables it."""
    cfg = emulator_config({})
    emu = Cia402DriveEmulatorNode(build_plant(cfg, (2,)), build_drives(cfg, (2,)),
                                  scale=ds402.TorqueScale(rated_torque=0.177))
    emu.power_on(0.0)

    def sdo(t: float, index: int, sub: int, fmt: str, value: int) -> None:
        data = struct.pack(fmt, value)
        cmd = 0x23 | (4 - len(data)) << 2
        frame = bytes([cmd]) + struct.pack("<HB", index, sub) + data.ljust(4, b"\0")
        emu.handle(can.Message(arbitration_id=0x602, data=frame, is_extended_id=False), t)

    def beat(t: float) -> None:
        emu.handle(can.Message(arbitration_id=0x700 + GUARD_ID, data=b"\x05",
                               is_extended_id=False), t)

    t = 0.0
    beat(t)
    sdo(0.001, 0x6007, 0, "<h", GUARD_ABORT_OPTION)
    sdo(0.002, 0x1016, 1, "<I", GUARD_ID << 16 | GUARD_CONSUMER_MS)
    for k, cw in enumerate((ds402.CW_SHUTDOWN, ds402.CW_SWITCH_ON, ds402.CW_ENABLE_OPERATION)):
        sdo(0.003 + 0.001 * k, 0x6040, 0, "<H", cw)
    while t < 0.5:
        t = round(t + GUARD_BEAT_S, 6)
        beat(t)
        emu.heartbeats(t)
        assert emu.state(2) is ds402.State.OPERATION_ENABLED
    last = t
    fired = None
    while fired is None and t < last + 1.0:
        t = round(t + 0.001, 6)
        emu.heartbeats(t)
        if emu.state(2) is not ds402.State.OPERATION_ENABLED:
            fired = t
    assert fired is not None and emu.state(2) is ds402.State.SWITCH_ON_DISABLED
    assert GUARD_CONSUMER_MS / 1000 <= fired - last <= GUARD_CONSUMER_MS / 1000 + 0.002
    assert fired - last <= 0.2  # the issue's bound


def test_jog_refuses_while_another_drive_is_enabled(slaves: Slaves) -> None:
    with DriveLink(can.Bus(interface="virtual", channel=slaves.channel), 0.5) as link:
        _enable_by_hand(link, 2, 0)
    code, out = run(slaves, "jog", "3", "--torque", "1", "--seconds", "0.3", "--listen", "0.2",
                    *FAST)
    assert code == 1
    assert error_line(out).startswith("Error: node 2: OPERATION ENABLED: this jog's SYNC would")
    assert slaves.cw_writes[3] == []
    # reset disables it (controlword 0x0000), then the jog runs
    code, out = run(slaves, "reset", "2", *FAST)
    assert code == 0 and "by disable voltage" in out, out
    assert slaves.state(2) is ds402.State.SWITCH_ON_DISABLED


# --------------------------------------------------------------------- drives set refuses


@pytest.mark.parametrize("obj, value", [
    ("0x6040", "6"), ("0x6040", "7"), ("0x6040", "15"), ("0x6071", "500"),
    ("0x1401:1", "0x302"), ("0x1601:0", "1"), ("0x1400:2", "1"), ("0x1A00:0", "0"),
    ("0x1005", "0x81"), ("0x1016:1", "0"), ("0x6007", "0"),
])
def test_set_refuses_what_enables_or_commands_without_force(slaves: Slaves, obj: str,
                                                            value: str) -> None:
    rec = _record(slaves)
    code, out = run(slaves, "set", "2", obj, value, *FAST)
    frames = _frames(rec)
    assert code == 1
    line = error_line(out)
    assert "refused without --force" in line and "nothing was written" in line, line
    downloads = [m for m in frames if m.arbitration_id == 0x602 and m.data[0] & 0xE0 == 0x20]
    assert downloads == []
    assert slaves.state(2) is ds402.State.SWITCH_ON_DISABLED


def test_set_of_the_mode_refused_on_an_enabled_drive_allowed_on_a_disabled_one(
        slaves: Slaves) -> None:
    code, out = run(slaves, "set", "2", "0x6060", "10", *FAST)
    assert code == 0, out  # a disabled drive: the mode alone does not move it
    with DriveLink(can.Bus(interface="virtual", channel=slaves.channel), 0.5) as link:
        _enable_by_hand(link, 2, 0)
    code, out = run(slaves, "set", "2", "0x6060", "10", *FAST)
    assert code == 1 and "of an enabled drive (OPERATION ENABLED)" in error_line(out)


def test_the_issues_five_sets_with_force_are_written_and_said(slaves: Slaves) -> None:
    """The issue's sequence: refused one by one without --force; with it each is written and
    a warning says no tool guards the drive."""
    for obj, v in (("0x6060", "10"), ("0x6040", "6"), ("0x6040", "7"), ("0x6040", "15"),
                   ("0x6071", "500")):
        if obj != "0x6060":
            code, out = run(slaves, "set", "2", obj, v, *FAST)
            assert code == 1 and "refused without --force" in error_line(out)
        code, out = run(slaves, "set", "2", obj, v, "--force", *FAST)
        assert code == 0, out
    assert slaves.state(2) is ds402.State.OPERATION_ENABLED


def test_force_warns_on_stderr() -> None:
    from click.testing import CliRunner
    from test_drives_cli import root

    s = Slaves((2,))
    try:  # click >= 8.2: stderr is kept apart
        r = CliRunner().invoke(root, ["drives", "set", "2", "0x6040", "6", "--force", "-i",
                                      "virtual", "-c", s.channel, *FAST])
    finally:
        s.close()
    assert r.exit_code == 0, r.output
    assert "written with --force; no tool guards the drive" in r.stderr


# ------------------------------------------------------------- the only-master listen


def test_listen_below_its_floor_is_refused_in_one_line(slaves: Slaves) -> None:
    rec = _record(slaves)
    for v in ("0", "0.1", "0.19"):
        code, out = run(slaves, "jog", "2", "--torque", "1", "--seconds", "1", "--listen", v,
                        *FAST)
        assert code == 1
        assert error_line(out) == (f"Error: --listen {float(v):g}: below the floor of 0.2 s "
                                   "(two heartbeat periods of the daemon's producer, [drives] "
                                   "heartbeat_ms = 100)")
    frames = _frames(rec)  # the drives' heartbeats only: nothing from the jog
    assert all(0x700 < m.arbitration_id <= 0x706 for m in frames), frames


def _master(channel: str, send: Callable[[can.BusABC, int], None], stop: threading.Event,
            period: float = 0.01) -> threading.Thread:
    def loop() -> None:
        with can.Bus(interface="virtual", channel=channel) as bus:
            k = 0
            while not stop.is_set():
                send(bus, k)
                k += 1
                time.sleep(period)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    return th


def _msg(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def _booting(bus: can.BusABC, k: int) -> None:
    """A daemon in its boot: an NMT reset communication, then SDO requests (no SYNC, no
    heartbeat yet)."""
    if k == 0:
        bus.send(_msg(0x000, bytes([0x82, 0])))
    else:
        bus.send(_msg(0x600 + 2 + k % 3, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])))


def _heartbeat_only(bus: can.BusABC, k: int) -> None:
    bus.send(_msg(0x77F, b"\x05"))


def _sync(bus: can.BusABC, k: int) -> None:
    bus.send(_msg(0x080, bytes([k % 240 + 1])))


@pytest.mark.parametrize("master, heard", [
    (_booting, "an NMT command (0x000)"),
    (_heartbeat_only, "the daemon's heartbeat (0x77F, node 127)"),
    (_sync, "a SYNC (0x080)"),
])
def test_jog_is_refused_beside_a_booting_or_running_daemon(slaves: Slaves, master: Callable[
        [can.BusABC, int], None], heard: str) -> None:
    stop = threading.Event()
    rec = _record(slaves)
    th = _master(slaves.channel, master, stop, 0.02 if master is _booting else 0.05)
    try:
        code, out = run(slaves, "jog", "2", "--torque", "1", "--seconds", "1", "--listen", "30",
                        *FAST)
    finally:
        stop.set()
        th.join(2)
    frames = _frames(rec)
    assert code == 1, out
    line = error_line(out)
    assert line.startswith(f"Error: another master is on the bus ({heard}") or (
        master is _booting and "an SDO request to node" in line), line
    assert line.endswith("nothing was sent")
    assert slaves.cw_writes[2] == []
    ours = [m for m in frames if m.arbitration_id == 0x700 + GUARD_ID]
    assert ours == []


@pytest.mark.parametrize("argv", [
    ["status", "2"], ["get", "2", "0x6041"], ["set", "2", "0x6072", "30"], ["reset", "2"],
    ["scan", "--nodes", "1-6"],
])
def test_tools_beside_a_running_daemon_refuse_in_one_line_and_send_nothing(
        slaves: Slaves, argv: list[str]) -> None:
    """Beside a daemon (its SYNC and heartbeat) the SDO tools refuse before their first
    request: the daemon's own read-back shares the drives' SDO servers, answers of one would be
    taken for the other's (the issue's "returned a value for 0x6060:00 instead")."""

    def daemon(bus: can.BusABC, k: int) -> None:
        _sync(bus, k)
        if k % 10 == 0:
            _heartbeat_only(bus, k)

    stop = threading.Event()
    th = _master(slaves.channel, daemon, stop)
    time.sleep(0.05)
    rec = _record(slaves)
    try:
        code, out = run(slaves, *argv, *FAST)
    finally:
        stop.set()
        th.join(2)
    frames = _frames(rec)
    assert code == 1, out
    assert error_line(out).startswith("Error: another master is on the bus ("), out
    assert [m for m in frames if 0x600 < m.arbitration_id < 0x680 or m.arbitration_id == 0] \
        == []


def test_master_frames() -> None:
    assert master_frame(0x080, 127) is not None and master_frame(0x082, 127) is None  # EMCY
    assert master_frame(0x000, 127) is not None
    assert master_frame(0x602, 127) is not None and master_frame(0x582, 127) is None
    assert master_frame(0x302, 127) is not None and master_frame(0x282, 127) is None
    assert master_frame(0x77F, 127) is not None and master_frame(0x702, 127) is None
    assert master_frame(0x77E, 127) is not None  # another tool's guard


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1"])
def test_reset_settle_must_be_a_finite_number(slaves: Slaves, value: str) -> None:
    code, out = run(slaves, "reset", "2", "--settle", value, *FAST)
    assert code == 2
    assert "Invalid value for '--settle'" in error_line(out)


def test_the_cia402_fault_matrix_has_the_tool_rows() -> None:
    """Their pass is judged with every other row's (tests/test_faults_cia402.py)."""
    from stickslip_sim.harness.faults.matrix_cia402 import cia402_rows

    names = [r.name for r in cia402_rows()]
    assert any(n.startswith("jog killed") for n in names)
    assert any(n.startswith("set that enables") for n in names)


@pytest.mark.parametrize("args", [["--torque", "nan", "--seconds", "1"],
                                  ["--torque", "1", "--seconds", "nan"],
                                  ["--torque", "-inf", "--seconds", "1"]])
def test_jog_torque_and_seconds_must_be_finite(slaves: Slaves, args: list[str]) -> None:
    code, out = run(slaves, "jog", "2", *args, *FAST)
    assert code == 2 and "is not a finite number" in error_line(out)
    assert slaves.cw_writes[2] == []
