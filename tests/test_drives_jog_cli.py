"""``stickslip drives jog`` and ``drives scan``'s heartbeat listen against emulated EPOS4
slaves on a virtual bus (in-process, as tests/test_drives_cli.py)."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator

import can
import pytest
from stickslip_fw.wire import ds402
from test_drives_cli import FAST, Slaves, error_line, run


@pytest.fixture
def slaves() -> Iterator[Slaves]:
    s = Slaves((2, 4))
    yield s
    s.close()


@pytest.mark.parametrize("torque", [2.0, -2.0])
def test_jog_turns_the_wheel_with_the_torque_and_ends_disabled(slaves: Slaves,
                                                               torque: float) -> None:
    code, out = run(slaves, "jog", "2", "--torque", str(torque), "--seconds", "0.5",
                    "--listen", "0.2", "--json", *FAST)
    assert code == 0, out
    res = json.loads(out)
    assert res["ok"] and res["enabled"] and res["disabled"]
    assert res["final_state"] in ("READY TO SWITCH ON", "SWITCH ON DISABLED")
    assert len(res["samples"]) >= 2
    assert res["moved"] * torque > 0  # the position changes in the torque's direction
    assert any(s["torque_per_mille"] * torque > 0 for s in res["samples"])
    assert slaves.state(2) in (ds402.State.READY_TO_SWITCH_ON,
                               ds402.State.SWITCH_ON_DISABLED)
    assert slaves.cw_writes[2][:3] == [ds402.CW_SHUTDOWN, ds402.CW_SWITCH_ON,
                                       ds402.CW_ENABLE_OPERATION]
    # shutdown (the torque off), then back to SWITCH ON DISABLED, where it was found
    assert slaves.cw_writes[2][-2:] == [ds402.CW_SHUTDOWN, ds402.CW_DISABLE_VOLTAGE]
    assert slaves.cw_writes[4] == []
    assert slaves.emu.slaves[2].value(0x6071) == 0


def test_jog_prints_position_and_torque(slaves: Slaves) -> None:
    code, out = run(slaves, "jog", "4", "--torque", "1", "--seconds", "0.3", "--listen",
                    "0.2", *FAST)
    assert code == 0, out
    lines = out.splitlines()
    assert any(ln.startswith("t ") and "position" in ln and "Nm)" in ln for ln in lines)
    assert lines[-1].startswith("node 4: 1 Nm (") and "ends " in lines[-1]


@pytest.mark.parametrize("args, text", [
    (["--torque", "10.5", "--seconds", "1"], "beyond the [drives] max_torque 10 Nm"),
    (["--torque", "1", "--seconds", "11"], "must be > 0 and <= 10 s"),
    (["--torque", "1", "--seconds", "0"], "must be > 0 and <= 10 s"),
])
def test_jog_limits_are_refused_in_one_line(slaves: Slaves, args: list[str],
                                            text: str) -> None:
    code, out = run(slaves, "jog", "2", *args, *FAST)
    assert code == 1 and text in error_line(out), out
    assert slaves.cw_writes[2] == []


def test_jog_refuses_a_foreign_sync_and_sends_nothing(slaves: Slaves) -> None:
    """A SYNC producer on the bus (as a running daemon): one line, exit 1, and not one frame
    from the jog (no SYNC, SDO, RPDO or NMT). Deterministic: the listen ends at the first SYNC
    heard, so the long --listen only bounds a hang."""
    stop = threading.Event()
    recorder = can.Bus(interface="virtual", channel=slaves.channel)  # queues every frame

    def master() -> None:
        with can.Bus(interface="virtual", channel=slaves.channel) as bus:
            k = 0
            while not stop.is_set():  # CiA 301 SYNC with its counter: 1 byte, as the daemon's
                bus.send(can.Message(arbitration_id=0x080, data=[k % 240 + 1],
                                     is_extended_id=False))
                k += 1
                time.sleep(0.01)

    th = threading.Thread(target=master, daemon=True)
    th.start()
    try:
        code, out = run(slaves, "jog", "2", "--torque", "1", "--seconds", "1", "--listen", "30",
                        *FAST)
    finally:
        stop.set()
        th.join(2)
    frames = []
    while (m := recorder.recv(0)) is not None:
        frames.append(m)
    recorder.shutdown()
    assert code == 1, out
    assert error_line(out).startswith("Error: another master is on the bus (a SYNC (0x080), "
                                      "heard "), out
    assert len([ln for ln in out.splitlines() if ln.strip()]) == 1, out
    ours = [m for m in frames if not (m.arbitration_id == 0x080 and len(m.data) == 1)
            and not 0x700 < m.arbitration_id <= 0x77F]  # but the master's and heartbeats
    assert ours == [], ours
    assert any(m.arbitration_id == 0x080 for m in frames)  # the recorder heard the master
    assert slaves.cw_writes[2] == []
    assert slaves.state(2) is ds402.State.SWITCH_ON_DISABLED
    assert slaves.emu.slaves[2].value(0x6071) == 0


def test_listen_for_sync_ends_at_the_first_sync_or_after_the_window(slaves: Slaves) -> None:
    from stickslip_fw.bringup.drives import DriveLink
    from stickslip_fw.bringup.jog import listen_for_sync

    with DriveLink(can.Bus(interface="virtual", channel=slaves.channel)) as link:
        assert listen_for_sync(link, 0.05) is None  # the drives send no SYNC
        with can.Bus(interface="virtual", channel=slaves.channel) as other:
            timer = threading.Timer(0.05, other.send, [can.Message(
                arbitration_id=0x080, data=[], is_extended_id=False)])
            timer.start()
            heard = listen_for_sync(link, 30.0)
            timer.join()
        assert heard is not None and heard < 30.0


def test_jog_refuses_a_drive_in_fault(slaves: Slaves) -> None:
    slaves.fault(2)
    code, out = run(slaves, "jog", "2", "--torque", "1", "--seconds", "1", "--listen",
                    "0.2", *FAST)
    assert code == 1 and "in FAULT" in error_line(out)
    assert slaves.cw_writes[2] == []


def test_scan_shows_the_heartbeat_states(slaves: Slaves) -> None:
    code, out = run(slaves, "scan", "--json", "--listen", "0.2", *FAST)
    assert code == 0, out
    assert {h["node"]: h["nmt"] for h in json.loads(out)} == {2: "PRE-OPERATIONAL",
                                                               4: "PRE-OPERATIONAL"}
    code, out = run(slaves, "scan", "--nodes", "1-6", *FAST)  # default: the EDS's 0x1017
    assert code == 0, out
    assert "not heard" not in out and out.count("PRE-OPERATIONAL") == 2
