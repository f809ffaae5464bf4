"""Issue 17's must-shows against real processes: ``stickslip emulate --profile cia402``, ``stickslip
run --profile cia402`` and the ``drives`` commands as OS processes on one bus (udp_multicast in
a private network namespace, or vcan0), driven by tests/hil/cia402_tools_driver.py.

* After a clean ``run`` stop every emulated drive reports 0x1001 = 0 and SWITCH ON DISABLED or
  READY TO SWITCH ON (``drives get N 0x1001`` / ``0x6041``, N = 1..6).
* ``drives get``, ``drives set`` (read back) and ``drives jog`` (limited by the config and by
  the drive's 0x6072, confirmed, disabled again) work against the emulator; ``jog`` refuses,
  sending nothing to the drive, while a daemon's SYNC is on the bus.
* ``drives node-id`` / ``drives bitrate`` then ``drives nmt reset``: the emulated drive
  answers on its new id (the old one silent) at its new bit rate, and renumbers back.

Only what host timing cannot change is asserted. A daemon may exit 1 only because a starved
host delayed the drives' answers: its summary then says so (only "not confirmed" problems,
after stale ticks), and only the drives it confirmed are held to the after-stop state.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from hil_env import driver_steps, run_driver, step_value
from stickslip_fw.wire import ds402

DRIVER = Path(__file__).parent / "hil" / "cia402_tools_driver.py"
NODES = range(1, 7)
DISABLED = ("READY TO SWITCH ON", "SWITCH ON DISABLED")
LIMIT = 30  # the driver's 0x6072 for drive 2 during the jog [per mille]
SCALE = ds402.TorqueScale(0.177, 80.0, 0.9)  # the EDS's 0x6076, [drives] defaults

pytestmark = pytest.mark.hil


@pytest.fixture(scope="module")
def res(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_driver(DRIVER, tmp_path_factory.mktemp("cia402-processes"), timeout=600)


_steps = driver_steps


_value = step_value


def _state(statusword: int) -> str:
    return ds402.state_of(statusword).name.replace("_", " ")


def _clean_or_starved(rc: int, summary: dict[str, Any]) -> list[int]:
    """The drives the daemon confirmed disabled and released from heartbeat consumption.

    Exit 0: all six, as the summary must say. Exit 1 is accepted only as a starved host's:
    every problem an unconfirmed step, after stale feedback.
    """
    sd = summary["shutdown"]
    if rc != 0:
        stale = sum(summary["stale_ticks"].values())
        assert rc == 1 and summary["problems"] and stale > 0, (rc, summary["problems"])
        # (a loop that skipped deadlines may also have starved past the drives' consumer
        # time: they then lost its heartbeat, honestly reported)
        starved = ("lost: no heartbeat", "loop stalled", "EMCY 0x8130") if summary[
            "skipped"] else ()
        assert all("not confirmed" in p or any(s in p for s in starved)
                   for p in summary["problems"]), summary["problems"]
    else:
        assert summary["problems"] == []
        assert sd["disabled_confirmed"] == list(NODES)
        assert sd["consumer_stopped_confirmed"] == list(NODES)
    return sorted(set(sd["disabled_confirmed"]) & set(sd["consumer_stopped_confirmed"]))


def test_after_a_clean_run_stop_no_drive_has_a_latched_error(res: dict[str, Any]) -> None:
    (run,) = _steps(res, "run")
    summary = res["run_a"]
    assert summary["profile"] == "cia402" and summary["stop_reason"] == "duration"
    assert summary["boot"]["nodes"] == list(NODES)
    confirmed = _clean_or_starved(run["rc"], summary)
    for n in NODES:
        # the first reads of each: before the jog
        err = _steps(res, "drives", "get", str(n), "0x1001")[0]
        sw = _steps(res, "drives", "get", str(n), "0x6041")[0]
        error_register, state = _value(err), _state(_value(sw))
        if n in confirmed:
            assert error_register == 0, (n, err["out"])
            assert state in DISABLED, (n, state)


def test_drives_set_writes_and_get_reads_back(res: dict[str, Any]) -> None:
    before, after_set = (_value(s) for s in _steps(res, "drives", "get", "2", "0x6072"))
    assert before == 785  # what the daemon's boot wrote (the config's max_torque)
    assert after_set == LIMIT
    # set prints what it read back: the limit, then the value restored after the jog
    sets = _steps(res, "drives", "set", "2", "0x6072")
    assert [_value(s) for s in sets] == [LIMIT, before]


def test_drives_jog_is_limited_confirmed_and_ends_disabled(res: dict[str, Any]) -> None:
    jog, beyond, _ = _steps(res, "drives", "jog", "2")
    assert jog["rc"] == 0, jog
    j = json.loads(jog["out"])
    assert j["ok"] and j["enabled"] and j["disabled"] and j["error"] is None
    assert not j["stopped_early"] and j["final_state"] in DISABLED
    assert j["per_mille"] == SCALE.to_per_mille(0.5) > LIMIT
    # the drive applies at most its 0x6072 (written to 30 per mille before the jog) ...
    pms = [s["torque_per_mille"] for s in j["samples"]]
    assert len(pms) >= 2 and all(abs(p) <= LIMIT for p in pms), pms
    assert any(p > 0 for p in pms), pms  # ... and it did apply the torque
    # afterwards: disabled, no latched error
    sw = _steps(res, "drives", "get", "2", "0x6041")[1]
    assert _state(_value(sw)) in DISABLED
    assert _value(_steps(res, "drives", "get", "2", "0x1001")[1]) == 0
    # a torque beyond [drives] max_torque: one line, exit 1 (nothing written)
    assert beyond["rc"] == 1 and beyond["out"] == ""
    assert beyond["err"].strip().splitlines() == [
        "Error: --torque 50 Nm: beyond the [drives] max_torque 10 Nm"]


def test_jog_refuses_while_a_daemon_runs_and_sends_nothing(res: dict[str, Any]) -> None:
    refused = _steps(res, "drives", "jog", "2")[2]
    assert refused["rc"] == 1 and refused["out"] == ""
    (line,) = refused["err"].strip().splitlines()
    assert line.startswith("Error: another master is on the bus ("), line
    b = res["run_b"]
    assert b["stop_reason"] == "SIGTERM"
    # the daemon heard no frame from anyone but itself and the drives: the jog sent nothing
    # to drive 2 (no RPDO, no SDO, no NMT, no SYNC)
    assert all(v == 0 for k, v in b["rejected"].items() if k.startswith("foreign")), \
        b["rejected"]
    assert all(d["foreign"] == {} for d in b["drive_supervision"]["drives"].values())
    confirmed = _clean_or_starved(res["run_b_rc"], b)
    (status,) = _steps(res, "drives", "status")
    assert status["rc"] == 0, status
    for s in json.loads(status["out"]):
        if s["node"] in confirmed:
            assert s["error_register"] == 0 and s["state"] in DISABLED, s
    assert res["emulate_rc"] == 0


def test_node_id_and_bit_rate_change_take_effect_after_reset_node(res: dict[str, Any]) -> None:
    node_id = _steps(res, "drives", "node-id")
    assert [s["rc"] for s in node_id] == [0, 0], node_id
    (rate,) = _steps(res, "drives", "bitrate")
    assert rate["rc"] == 0 and json.loads(rate["out"])["code"] == 2, rate
    resets = _steps(res, "drives", "nmt", "reset")
    assert [json.loads(s["out"])["node_id"] for s in resets] == [9, 2], resets
    info9 = _steps(res, "drives", "info", "9")[0]
    assert info9["rc"] == 0 and json.loads(info9["out"])["identity"]["serial"] == 2, info9
    assert _value(_steps(res, "drives", "get", "9", "0x2001")[0]) == 2  # 500 kbit/s stored
    (old,) = _steps(res, "drives", "get", "2", "0x1000")
    assert old["rc"] == 1 and "node 2: does not answer" in old["err"], old
    (info2,) = _steps(res, "drives", "info", "2")
    assert info2["rc"] == 0, info2
    d2 = res["emulate"]["drives"]["2"]  # the emulator's own report of the drive on wheel 2
    assert (d2["node_id"], d2["bitrate"]) == (2, "500"), d2
