"""Issue 24's red-team attacks against a real daemon and emulator, as OS processes on one bus
(udp_multicast in a private network namespace, or vcan0), driven by tests/hil/redteam_driver.py.

Each attack runs against a fresh ``stickslip run --profile cia402`` with the shipped
``[integrity]`` (the default policy); asserted from the drive itself (0x6077 torque actual
value and 0x6041 read by SDO while the attack goes on, or its NMT state from its own
heartbeat where SDO is off: NMT STOPPED) and from the daemon's exit code and ``problems``.
What host timing can change (ticks to the stop) is not asserted here; the simulated rows of
``stickslip faults --profile cia402`` assert it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from hil_env import run_driver
from stickslip_fw.wire import ds402

DRIVER = Path(__file__).parent / "hil" / "redteam_driver.py"
STOPPED = 4

pytestmark = pytest.mark.hil


@pytest.fixture(scope="module")
def res(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_driver(DRIVER, tmp_path_factory.mktemp("redteam"), timeout=900)


def _failed_naming(a: dict[str, Any], *words: str) -> list[str]:
    """The run failed (exit 1) and a problem names all of ``words``."""
    assert a["rc"] == 1, (a["rc"], a["stderr"])
    s = a["summary"]
    assert s is not None
    named = [p for p in s["problems"] if all(w in p for w in words)]
    assert named, s["problems"]
    return named


#: [per mille of rated] the most a drive in QUICK STOP ACTIVE may apply: its hold of a wheel
#: at rest (the attacks command 700)
HOLD_PM = 20


def _stopped(read: dict[str, Any]) -> None:
    """Drive 2 does not obey the rogue, as the drive says: not OPERATION ENABLED, and 0x6077
    = 0 with the power stage off, or at most the hold's HOLD_PM in QUICK STOP ACTIVE (brake,
    then hold the wheel); or NMT STOPPED (no SDO there; the drive has applied its 0x6007
    quick stop)."""
    if read["torque_pm"] is None:
        assert read["nmt"] == STOPPED, read
        return
    state = ds402.state_of(read["statusword"])
    assert state is not ds402.State.OPERATION_ENABLED, read
    if state is ds402.State.QUICK_STOP_ACTIVE:
        assert abs(read["torque_pm"]) <= HOLD_PM, read
    else:
        assert read["torque_pm"] == 0, read


def _rpdo2_live(read: dict[str, Any]) -> bool:
    """The drive's RPDO2 as read from it: valid (0x1401:1 bit 31 clear) with objects mapped;
    True also when it could not be read (NMT STOPPED: judged by _stopped)."""
    cob, mapped = read.get("rpdo2_cob"), read.get("rpdo2_mapped")
    if cob is None or mapped is None:
        return True
    return not cob & 0x80000000 and mapped > 0


def test_rpdo2_rogue_is_stopped_and_fails_the_run(res: dict[str, Any]) -> None:
    a = res["rpdo2_rogue"]
    # (an SDO answer can be missed by this node's receive on a busy host: sdo_acks is
    # informative)
    assert a["syncs_answered"] > 50, a
    _failed_naming(a, "drift")
    if not any(_rpdo2_live(r) for r in a["reads"]):
        # The daemon's read-back caught the rogue's set-up half way (0x1601:0 = 1 before the
        # rogue's last write, 0x1401:1 = 0x240) and re-booted the drive, which wrote its
        # RPDO2 back: the rogue's frames then reach no object, and the drive runs on the
        # daemon's commands (measured once under load: 245 and 187 per mille, the rogue's
        # 700 never applied). The drive says so; the drift and the re-boot are reported.
        assert any("re-boot" in w for w in a["summary"]["warnings"]), a["summary"]["warnings"]
        for read in a["reads"]:
            assert read["nmt"] == 5 and read["torque_pm"] != 700, read
        return
    # the attack reached the drive: it obeyed 0x240 (as read from it)
    for read in a["reads"]:
        _stopped(read)
    _failed_naming(a, "another controller")
    obeys = a["summary"]["drive_supervision"]["drives"]["2"]["obeys"]
    assert obeys.get("0x1401") == "0x240", obeys  # the rogue's COB-ID, watched
    assert a["summary"]["safe_stop"] is not None


def test_rpdo1_flood_under_the_default_policy(res: dict[str, Any]) -> None:
    a = res["rpdo1_flood"]
    assert a["sent"] > 3000, a  # (the rate reached: rate_hz in the result)
    for read in a["reads"]:
        _stopped(read)
    _failed_naming(a, "another controller", "foreign_command")
    assert a["summary"]["safe_stop"] is not None


def test_sync_cob_id_drift_named_and_stopped(res: dict[str, Any]) -> None:
    a = res["sync_drift"]
    _stopped(a["reads"][0])
    _failed_naming(a, "drift", "0x1005", "reads 0x81")  # the write reached the drive
    assert a["summary"]["drive_supervision"]["drives"]["2"]["reboots"] >= 1


def test_forged_heartbeat_named_and_uses_no_reboot(res: dict[str, Any]) -> None:
    a = res["forged_hb"]
    _failed_naming(a, "forged heartbeat")
    rep = a["summary"]["drive_supervision"]["drives"]["2"]
    assert rep["reboots"] == 0 and rep["reboot_budget"] == 3, rep
    assert a["reads"][0]["nmt"] == 5, a["reads"]  # still OPERATIONAL


def test_a_stall_the_drives_saw_is_reported(res: dict[str, Any]) -> None:
    a = res["stall"]
    _failed_naming(a, "loop stalled")


def test_a_second_native_controller_fails_both_runs(res: dict[str, Any]) -> None:
    sec = res["second_native"]
    for key in ("a", "b"):
        s = sec[f"summary_{key}"]
        assert sec[f"rc_{key}"] == 1 and s is not None, sec
        assert any("another controller" in p for p in s["problems"]), s["problems"]
        assert s["safe_stop"] is not None
