"""``stickslip run --profile cia402`` in-process against CiA 402 slaves on a virtual bus: the
boot on canopen's threaded notifier (the daemon's real path), a drive that does not answer,
and a confirmed shutdown."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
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
