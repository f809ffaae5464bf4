"""Issue 24, the daemon side, in a simulated world (the real Daemon, six emulated CiA 402
drives, the simulated clock: exact and reproducible): what the boot disables, what the loop
reads back and watches, the re-boot budget, foreign control under both policies."""

from __future__ import annotations

import logging
import struct

import pytest
from stickslip_fw.profiles.cia402 import guard, pdo_expected
from stickslip_fw.wire.ds402 import State
from stickslip_sim.harness.faults.cia402_world import RawFrame, SyncReply, once
from stickslip_sim.harness.faults.matrix_cia402 import T0, run_daemon

DRIVE = 2


@pytest.fixture(autouse=True)
def _quiet(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.CRITICAL, "stickslip_fw")


def test_boot_disables_every_pdo_we_do_not_use_and_reads_all_back() -> None:
    r = run_daemon(0.3)
    assert r.summary is not None and r.summary["problems"] == [], r.summary["problems"]
    cia = r.world.cia
    for n in r.world.drives:
        for comm in (0x1801, 0x1802, 0x1803, 0x1401, 0x1402, 0x1403):
            assert cia.value(n, comm, 1) & 0x80000000, (n, hex(comm))  # disabled
            assert cia.value(n, comm + 0x200, 0) == 0  # its map empty
        assert cia.value(n, 0x1005) == 0x80 and cia.value(n, 0x1014) == 0x80 + n
        read = r.daemon.boot_report.info[n]["read_back"]  # type: ignore[union-attr]
        for idx, sub, *_ in pdo_expected(n):
            assert f"0x{idx:04X}:{sub}" in read
    exp = {(i, s) for i, s, *_ in r.prof._expected[DRIVE]}
    for obj in ((0x1005, 0), (0x1006, 0), (0x1014, 0), (0x1016, 1), (0x1017, 0), (0x6007, 0),
                (0x605A, 0), (0x605C, 0), (0x6060, 0), (0x6072, 0), (0x6076, 0)):
        assert obj in exp, obj
    for comm in (0x1400, 0x1401, 0x1402, 0x1403, 0x1800, 0x1801, 0x1802, 0x1803):
        assert {(comm, 1), (comm, 2), (comm + 0x200, 0)} <= exp, hex(comm)


def _rogue(world: object, cob: int, warn: bool = False) -> None:
    w = world
    writes = [(0x1401, 1, 0x80000302, 4), (0x1601, 0, 0, 1), (0x1601, 1, 0x60710010, 4),
              (0x1601, 0, 1, 1), (0x1401, 2, 1, 1), (0x1401, 1, cob, 4)]
    from stickslip_fw.profiles.cia402.guard import sdo_download
    for k, (i, s, v, size) in enumerate(writes):
        w.foreign.append(once(T0 + 0.0005 * k, 0x600 + DRIVE,  # type: ignore[attr-defined]
                              bytes(sdo_download(DRIVE, i, s, v, size).data)))
    w.foreign.append(SyncReply("raw", 1.0, T0 + 0.01, 99.0,  # type: ignore[attr-defined]
                               can_id=cob, data=struct.pack("<h", 700)))


def test_rpdo2_rogue_under_warn_is_still_stopped_by_the_drift_and_fails_the_run() -> None:
    """With the opt-in ``warn`` the rogue's frames are not acted on, but the drift is: drive 2
    at 0 Nm while the rogue sends; the run fails naming both; the summary flags ``warn``."""
    r = run_daemon(T0 + 2.0, lambda w: _rogue(w, 0x240),
                   {"integrity": {"foreign_controller": "warn"}})
    assert r.summary is not None and r.summary["safe_stop"] is None
    held = r.torque(T0 + 0.1, T0 + 2.0)
    assert held and max(map(abs, held)) == 0.0
    probs = r.problems()
    assert any("drift" in p and ("0x1401" in p or "0x1601" in p) for p in probs), probs
    assert any("another controller" in p and "NOT acted on" in p for p in probs), probs
    assert any("foreign_controller = \"warn\"" in w for w in r.warnings()), r.warnings()
    assert r.rep()["obeys"]["0x1401"] == "0x240"


def test_a_clean_run_has_no_problem_and_no_warning_under_the_default_policy() -> None:
    r = run_daemon(1.0)
    assert r.summary is not None
    assert r.summary["problems"] == [] and r.summary["warnings"] == [], r.summary


def _nmt_stops(w: object, times: list[float]) -> None:
    for t in times:
        w.foreign.append(once(t, 0x000, bytes([0x02, DRIVE])))  # type: ignore[attr-defined]


def test_reboot_budget_is_spent_and_said(monkeypatch: pytest.MonkeyPatch) -> None:
    """Four foreign NMT stops of a healthy drive: three re-boots, then the budget is spent: a
    problem, and the drive stays down (at 0 Nm)."""
    monkeypatch.setattr(guard, "REBOOT_REFILL_TICKS", 10**9)
    stops = [T0 + 2.5 * k for k in range(4)]
    r = run_daemon(stops[-1] + 2.5, lambda w: _nmt_stops(w, stops))
    rep = r.rep()
    assert rep["reboots"] == 3 and rep["reboot_budget"] == 0, rep
    assert any("re-boot budget spent" in p for p in r.problems()), r.problems()
    assert r.final()[1] == 4 and max(map(abs, r.torque(stops[-1] + 0.2, 1e9))) == 0.0


def test_reboot_budget_refills_after_a_healthy_period(monkeypatch: pytest.MonkeyPatch) -> None:
    """The same stops with one re-boot given back per 50 ticks up (the drive is up about 60
    ticks between two stops): every stop re-booted."""
    monkeypatch.setattr(guard, "REBOOT_REFILL_TICKS", 50)
    stops = [T0 + 2.5 * k for k in range(4)]
    r = run_daemon(stops[-1] + 2.5, lambda w: _nmt_stops(w, stops))
    rep = r.rep()
    assert rep["reboots"] == 4, rep
    assert not any("budget" in p for p in r.problems()), r.problems()
    assert r.final()[0] is State.OPERATION_ENABLED


def test_forged_heartbeat_alone_is_contradicted_not_rebooted() -> None:
    """One forged STOPPED heartbeat: the next TPDOs contradict it (a problem), no re-boot."""
    r = run_daemon(T0 + 1.0, lambda w: w.foreign.append(
        RawFrame("raw", 100.0, T0, T0 + 1.0, can_id=0x700 + DRIVE, data=bytes([0x04]))))
    rep = r.rep()
    assert rep["reboots"] == 0 and rep["forged_heartbeats"] >= 1
    assert any("forged heartbeat" in p for p in r.problems())
    assert rep["down_ticks"] <= 3  # the cross-check takes two SYNCs, once


def test_a_rogue_cob_id_is_forgotten_once_a_reboot_disabled_it() -> None:
    """Under ``warn`` (no latch) the drift re-boots drive 2, which disables RPDO2 again: 0x240
    is no longer an id the drive obeys (its frames after that are not foreign control)."""
    r = run_daemon(T0 + 4.0, lambda w: _rogue_once(w, 0x240),
                   {"integrity": {"foreign_controller": "warn"}})
    rep = r.rep()
    assert rep["reboots"] >= 1 and "0x1401" not in rep["obeys"], rep
    assert 0x240 not in r.prof.foreign_ids
    assert r.final()[0] is State.OPERATION_ENABLED


def _rogue_once(w: object, cob: int) -> None:
    """The rogue's SDO writes and 0.2 s of answers to every SYNC, then silence."""
    from stickslip_fw.profiles.cia402.guard import sdo_download
    writes = [(0x1401, 1, 0x80000302, 4), (0x1601, 0, 0, 1), (0x1601, 1, 0x60710010, 4),
              (0x1601, 0, 1, 1), (0x1401, 2, 1, 1), (0x1401, 1, cob, 4)]
    for k, (i, s, v, size) in enumerate(writes):
        w.foreign.append(once(T0 + 0.0005 * k, 0x600 + DRIVE,  # type: ignore[attr-defined]
                              bytes(sdo_download(DRIVE, i, s, v, size).data)))
    w.foreign.append(SyncReply("raw", 1.0, T0 + 0.01, T0 + 0.2,  # type: ignore[attr-defined]
                               can_id=cob, data=struct.pack("<h", 700)))
