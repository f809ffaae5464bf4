"""Issue 24's red team against the bring-up tools, as real processes (``make hil``): a real
``stickslip emulate --profile cia402``, real ``stickslip drives`` commands (one killed with
SIGKILL) and a real daemon, on udp_multicast in a private network namespace (or vcan0),
driven by tests/hil/redteam_tools_driver.py.

* ``drives jog 2 --torque 2`` killed by SIGKILL while the drive takes torque: the drive is
  disabled by its own guard (EMCY 0x8130 within 200 ms of the jog's last heartbeat, as the
  recorder heard them; 0x6041 read with canopen afterwards: SWITCH ON DISABLED); a later
  ``drives jog 3`` (exit 0) does not move drive 2 (still disabled, 0x6077 = 0).
* The issue's ``drives set`` commands that enable or command: refused in one line, exit 1.
* ``drives jog --listen 0``: refused in one line.
* A jog listening while a daemon boots (no SYNC yet): refused, naming the daemon's NMT.
* ``drives status/get/reset/set`` beside the running daemon: refused in one line every time
  (never "returned a value for 0x6060:00 instead").

The 200 ms bound is a wall-clock figure across processes on a shared host (the recorder's
receive times of the jog's last heartbeat and of the drive's EMCY); the test prints it.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import pytest
from hil_env import driver_steps, run_driver, step_value
from stickslip_fw.wire import ds402

DRIVER = Path(__file__).parent / "hil" / "redteam_tools_driver.py"
GUARD_BOUND_S = 0.2

pytestmark = pytest.mark.hil


@pytest.fixture(scope="module")
def res(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_driver(DRIVER, tmp_path_factory.mktemp("redteam-tools"), timeout=900)


_steps = driver_steps


_value = step_value


def _one_error(step: dict[str, Any]) -> str:
    assert step["rc"] == 1 and step["out"] == "", step
    lines = step["err"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), step["err"]
    return lines[0]


def test_a_killed_jog_leaves_its_drive_disabled_by_the_drives_own_guard(
        res: dict[str, Any]) -> None:
    kill = res["kill"]
    assert kill["first_line"].startswith("t "), kill  # killed while the drive took torque
    assert kill["rc"] == -9
    t_kill = kill["t"]
    beats = [t for t, i, _ in res["frames"] if i == 0x77E and t <= t_kill + 0.05]
    emcy = [t for t, i, d in res["frames"] if i == 0x082 and t > t_kill - 0.05
            and struct.unpack_from("<H", bytes.fromhex(d))[0] == 0x8130]
    assert beats and emcy, (beats[-3:], emcy)
    took = emcy[0] - max(beats)
    print(f"drive 2 disabled (EMCY 0x8130) {took * 1000:.0f} ms after the killed jog's last "
          f"heartbeat, {(emcy[0] - t_kill) * 1000:.0f} ms after the SIGKILL")
    assert took > 0.1  # not before the consumer time (150 ms, less a late last beat)
    assert took <= GUARD_BOUND_S, f"{took:.3f} s"
    sw, reg = _steps(res, "drives", "get", "2", "0x6041")[0], \
        _steps(res, "drives", "get", "2", "0x1001")[0]
    assert ds402.state_of(_value(sw)) is ds402.State.SWITCH_ON_DISABLED
    assert _value(reg) & 0x10  # communication error: the guard's EMCY 0x8130


def test_a_later_jog_of_another_drive_does_not_move_the_killed_jogs_drive(
        res: dict[str, Any]) -> None:
    (jog3,) = _steps(res, "drives", "jog", "3")
    assert jog3["rc"] == 0, jog3
    j = json.loads(jog3["out"])
    assert j["ok"] and j["guarded"] and j["restored"]
    after = _steps(res, "drives", "get", "2", "0x6041")[1]
    assert ds402.state_of(_value(after)) is ds402.State.SWITCH_ON_DISABLED
    (tq,) = _steps(res, "drives", "get", "2", "0x6077")
    assert _value(tq) == 0


def test_the_issues_sets_that_enable_are_refused(res: dict[str, Any]) -> None:
    sets = _steps(res, "drives", "set", "2")
    first = [s for s in sets if s["argv"][4] != "0x6072"]
    assert [s["argv"][4:6] for s in first] == [
        ["0x6060", "10"], ["0x6040", "6"], ["0x6040", "7"], ["0x6040", "15"], ["0x6071", "500"],
        ["0x1401:1", "0x302"], ["0x1601:0", "1"]]
    mode, *rest = first
    assert mode["rc"] == 0  # the mode of a disabled drive enables nothing: allowed
    for s in rest:
        assert "refused without --force" in _one_error(s)
    sw = _steps(res, "drives", "get", "2", "0x6041")[2]
    assert ds402.state_of(_value(sw)) is ds402.State.SWITCH_ON_DISABLED


def test_listen_zero_is_refused(res: dict[str, Any]) -> None:
    (step,) = [s for s in _steps(res, "drives", "jog", "2") if s["argv"][-1] == "0"]
    assert "below the floor of 0.2 s" in _one_error(step)


def test_a_jog_during_a_daemons_boot_is_refused(res: dict[str, Any]) -> None:
    (step,) = [s for s in _steps(res, "drives", "jog", "2") if s["argv"][-1] == "10"]
    line = _one_error(step)
    assert line.startswith("Error: another master is on the bus (an NMT command (0x000)") or \
        "an SDO request to node" in line, line
    # the daemon booted all six after it and ran (the jog sent nothing it noticed)
    run = res["run"]
    assert run["boot"]["nodes"] == [1, 2, 3, 4, 5, 6]


def test_sdo_tools_beside_a_running_daemon_refuse_every_time(res: dict[str, Any]) -> None:
    for cmd in (("status", "2"), ("get", "2", "0x6041"), ("reset", "2")):
        steps = _steps(res, "drives", *cmd)
        beside = [s for s in steps if "--json" not in s["argv"]]
        assert len(beside) == 5, cmd
        for s in beside:
            line = _one_error(s)
            assert line.startswith("Error: another master is on the bus ("), line
    sets = _steps(res, "drives", "set", "2", "0x6072")
    assert len(sets) == 5
    for s in sets:
        assert _one_error(s).startswith("Error: another master is on the bus (")
