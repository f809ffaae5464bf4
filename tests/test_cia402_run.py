"""``stickslip run --profile cia402`` in-process against CiA 402 slaves on a virtual bus: the
boot on canopen's threaded notifier (the daemon's real path), a drive that does not answer,
and a confirmed shutdown."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from hil_env import HostLoad, timing_claim
from stickslip_cli.main import cli
from stickslip_fw.wire.ds402 import State
from test_drives_cli import Slaves


def _config(tmp_path: Path) -> Path:
    p = tmp_path / "robot.toml"
    p.write_text('[drives]\nprofile = "cia402"\nboot_timeout = 0.5\n')
    return p


def _run(s: Slaves, cfg: Path, *args: str) -> tuple[int, str]:
    r = CliRunner().invoke(cli, ["run", "--config", str(cfg), "-i", "virtual", "-c", s.channel,
                                 "--no-rt", *args])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.output


def test_boot_with_a_drive_missing_is_one_error_naming_it_and_nothing_enabled(
        tmp_path: Path) -> None:
    s = Slaves((1, 2, 3, 4, 5))  # node 6 does not answer
    try:
        code, out = _run(s, _config(tmp_path), "--duration", "1")
        assert code == 1, out
        err = [ln for ln in out.splitlines() if ln.startswith("Error:")]
        assert err == ["Error: drive node 6: no boot-up within 0.5 s after NMT reset "
                       "communication; no drive was enabled"], out
        assert all(s.state(n) is State.SWITCH_ON_DISABLED for n in (1, 2, 3, 4, 5))
        assert all(w == [] for w in s.cw_writes.values())  # not one controlword
    finally:
        s.close()


def test_the_daemon_boots_six_drives_runs_and_disables_them(tmp_path: Path) -> None:
    s = Slaves((1, 2, 3, 4, 5, 6))
    try:
        code, out = _run(s, _config(tmp_path), "--duration", "1", "--controller", "velocity")
        summary = json.loads(out[out.index("{"): out.rindex("}") + 1])
        stale = sum(summary["stale_ticks"].values())
        if code != 0:
            # the drives here are threads of this process: a starved host can keep them from
            # answering, and a safe action (or a disable) the drives did not confirm is then
            # a fault of the run, exit 1, as it must be; so is a drive whose heartbeat did not
            # come within the consumer time while the loop skipped deadlines (its thread
            # starved too); only that, and only after staleness
            assert summary["problems"] and stale > 0, out
            starved = summary["skipped"] > 0
            # (0x8130: the drive's own heartbeat consumer timed out on the daemon's heartbeat,
            # seen as its EMCY or as the fault in its statusword when the drive is lost)
            said = (("lost: no heartbeat", "loop stalled", "EMCY 0x8130", "fault 0x8130")
                    if starved else ())
            assert all("not confirmed" in p or any(s in p for s in said)
                       for p in summary["problems"]), out
        assert summary["profile"] == "cia402"
        assert summary["boot"]["nodes"] == [1, 2, 3, 4, 5, 6]
        assert 0.0 < summary["boot"]["seconds"] < 10.0
        # every deadline of the 1 s grid is a tick or a counted skip (a loaded host skips)
        assert summary["ticks"] + summary["skipped"] == pytest.approx(100, abs=1)
        assert summary["ticks"] >= 10
        # a wheel goes safe only after stale feedback (the drives' thread can be starved)
        assert sum(summary["safe_ticks"].values()) <= stale
        # the boot walked each drive by controlword: shutdown, switch on, enable operation
        assert all(w[:3] == [0x06, 0x07, 0x0F] for w in s.cw_writes.values())
        if code == 0:
            assert summary["shutdown"]["disabled_confirmed"] == [1, 2, 3, 4, 5, 6]
            assert all(s.state(n) in (State.READY_TO_SWITCH_ON, State.SWITCH_ON_DISABLED)
                       for n in range(1, 7))
    finally:
        s.close()


def test_the_native_profile_against_cia402_drives_fails_naming_the_profile(
        tmp_path: Path) -> None:
    s = Slaves((1, 2, 3, 4, 5, 6), heartbeat_ms=100)
    try:
        cfg = tmp_path / "robot.toml"
        cfg.write_text('[drives]\nprofile = "native"\n')
        code, out = _run(s, cfg, "--duration", "1", "--controller", "velocity")
        assert code == 1, out
        err = [ln for ln in out.splitlines() if ln.startswith("Error:")]
        assert err == ["Error: drive profile native: drive(s) 1, 2, 3, 4, 5, 6 answered no "
                       "SYNC with DRIVE_FEEDBACK and beat NMT PRE-OPERATIONAL (CANopen "
                       "drives waiting for their boot): wrong drive profile for these drives "
                       "(CiA 402 drives: --profile cia402)"], out
        summary = json.loads(out[out.index("{"): out.rindex("}") + 1])
        assert summary["profile"] == "native"
        assert all(v > 0 for v in summary["safe_ticks"].values())  # held, not commanded
        assert all(w == [] for w in s.cw_writes.values())  # nothing enabled them
    finally:
        s.close()


def _slow_rt_setup(monkeypatch: pytest.MonkeyPatch, seconds: float) -> None:
    """The daemon's real-time set-up (between the boot and the loop's first tick) takes
    ``seconds``: as mlockall and the start-up collection did on a loaded host (0.47 s)."""
    import contextlib
    import time

    from stickslip_fw.runtime import daemon

    real = daemon.rt_process

    @contextlib.contextmanager
    def slow(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        time.sleep(seconds)
        with real(*args, **kwargs) as report:  # type: ignore[arg-type]
            yield report

    monkeypatch.setattr(daemon, "rt_process", slow)


def test_a_slow_start_of_the_loop_keeps_the_drives_heartbeat(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # 0.6 s between the boot's first heartbeat and the loop's first tick, twice the drives'
    # consumer time (300 ms): the boot's handover heartbeat (every 100 ms) covers it
    _slow_rt_setup(monkeypatch, 0.6)
    s = Slaves((1, 2, 3, 4, 5, 6), heartbeat_ms=100)
    load = HostLoad()
    try:
        code, out = _run(s, _config(tmp_path), "--duration", "0.5", "--controller", "velocity")
        load.stop()
        lost = [ln for ln in out.splitlines() if "0x8130" in ln]
        timing_claim(load, "a heartbeat every 100 ms from a thread, consumer 300 ms",
                     not lost, lost[:1])
        # (the drives are threads of this process: a starved host can still fail the run)
        timing_claim(load, "a clean 0.5 s run of six threaded drives", code == 0, out[-600:])
    finally:
        s.close()


def test_without_the_handover_a_slow_start_loses_every_drive(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the same start with the boot's single heartbeat (before the handover): every drive's
    # consumer times out before the loop's first heartbeat, EMCY 0x8130, the run fails
    from stickslip_fw.profiles.cia402.boot import Cia402Boot

    def once(self: Cia402Boot, net: object, threaded: bool) -> None:
        net.send_message(0x700 + self.cfg.controller_id, bytes([0x05]))  # type: ignore[attr-defined]

    monkeypatch.setattr(Cia402Boot, "_start_handover", once)
    _slow_rt_setup(monkeypatch, 0.6)
    s = Slaves((1, 2, 3, 4, 5, 6), heartbeat_ms=100)
    try:
        code, out = _run(s, _config(tmp_path), "--duration", "0.5", "--controller", "velocity")
        assert code == 1, out
        summary = json.loads(out[out.index("{"): out.rindex("}") + 1])
        assert all(any(f"drive {n}: EMCY 0x8130" in p for p in summary["problems"])
                   for n in range(1, 7)), summary["problems"]
    finally:
        s.close()
