"""decode / plot / replay / monitor on real logs of both drive profiles (issue 17 item 6).

Each log is made here: a short lockstep run of the built-in config (six wheels on the
single-wheel plant) with every frame on the channel written through python-can's BLF / ASC
writers, then the controller's shutdown (disable to every drive)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import can
import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.buslog.profile import detect_log_profile
from stickslip_fw.config import default_config, wheel_setups
from stickslip_sim.drives.model import DriveParams
from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario

TICKS = 60


def _record(path: Path, profile: str) -> int:
    """A TICKS-tick lockstep run of ``profile`` recorded to ``path``; returns the frames."""
    cfg = default_config()
    scn = WheelScenario()
    setups = wheel_setups(cfg)
    r = LockstepRunner(setups, scn.wheels(tuple(s.node for s in setups)), DriveParams(),
                       cfg.loop.period, profile=profile,  # type: ignore[arg-type]
                       drives_cfg=dataclasses.replace(cfg.drives, profile=profile))
    tap = r.channel.bus()
    writer = can.Logger(str(path))
    n = 0

    def drain() -> None:
        nonlocal n
        while (m := tap.recv(0)) is not None:
            writer.on_message_received(m)
            n += 1

    for _ in range(TICKS):
        r.tick()
        drain()
    for m in r.node.shutdown_messages(r.clock()):
        r.ctrl_bus.send(m)
    drain()
    writer.stop()
    return n


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("logs")
    out = {"native": d / "native.blf", "cia402": d / "cia402.blf",
           "cia402_asc": d / "cia402.asc"}
    for key, p in out.items():
        assert _record(p, key.split("_")[0]) > TICKS * 6
    return out


def _run(*args: object) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_the_profile_is_told_from_the_log(logs: dict[str, Path]) -> None:
    assert detect_log_profile(logs["native"]) == "native"
    assert detect_log_profile(logs["cia402"]) == "cia402"
    assert detect_log_profile(logs["cia402_asc"]) == "cia402"


@pytest.mark.parametrize("key", ["native", "cia402", "cia402_asc"])
def test_replay_of_a_log_of_the_same_config_does_not_diverge(logs: dict[str, Path],
                                                             key: str) -> None:
    r = _run("replay", logs[key], "--json", "--check")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["diverged"] is False and d["ticks"] == TICKS
    assert d["compared"] == 6 * TICKS and d["missing_recorded"] == 0
    assert d["largest_difference"]["diff"] == 0.0


def test_replay_of_a_cia402_log_finds_its_syncs(logs: dict[str, Path]) -> None:
    """Regression: was 'no SYNC frames' (the native SYNC decode of the CiA counter)."""
    r = _run("replay", logs["cia402"])
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith(f"no divergence: {6 * TICKS} commands over {TICKS} ticks")
    r = _run("replay", logs["cia402"], "--profile", "cia402", "--params",
             _params(logs["cia402"].parent), "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["diverged"] is True


def _params(d: Path) -> Path:
    p = d / "params.toml"
    p.write_text("[traction]\ntau_max = 0.5\n")
    return p


def test_monitor_with_the_cia402_dbc_shows_the_wheels(logs: dict[str, Path]) -> None:
    """Regression: ``--dbc cia402.dbc monitor`` raised StopIteration (no DRIVE_HEARTBEAT)."""
    from stickslip_fw.buslog.monitor import MonitorModel
    from stickslip_fw.buslog.profile import log_profile

    for key in ("native", "cia402"):
        model = MonitorModel(log_profile(key).adapter)
        for k, m in enumerate(can.LogReader(logs[key])):
            model.feed(m, 0.001 * k)
        rows = model.rows(0.001 * k)
        assert [r["wheel"] for r in rows] == [1, 2, 3, 4, 5, 6]
        assert all(r["torque"] is not None and r["omega"] is not None for r in rows)
        if key == "cia402":
            assert {r["drive"] for r in rows} == {"OPERATIONAL"}
        assert model.malformed == 0
        model.render(0.001 * k)
    r = _run("--dbc", Path(__import__("stickslip_dbc").cia402_dbc_path()), "monitor",
             "-i", "virtual", "-c", "profile_tools_test", "--once", "--duration", "0.05")
    assert r.exit_code == 0, r.output


def test_decode_of_a_cia402_log_without_dbc_reads_rpdos(logs: dict[str, Path]) -> None:
    """Regression: RPDO1s were decoded as DRIVE_COMMAND (0.002 Nm)."""
    r = _run("decode", logs["cia402"], "--format", "json")
    assert r.exit_code == 0, r.output
    names = {f["name"] for f in json.loads(r.stdout)["frames"]}
    assert "RPDO1_1" in names and "TPDO1_1" in names and "DRIVE_COMMAND_1" not in names
    r = _run("decode", logs["native"], "--format", "json")
    assert r.exit_code == 0, r.output
    assert "DRIVE_COMMAND_1" in {f["name"] for f in json.loads(r.stdout)["frames"]}


@pytest.mark.parametrize("key", ["native", "cia402"])
def test_plot_of_either_profile_writes_a_png(logs: dict[str, Path], key: str,
                                             tmp_path: Path) -> None:
    out = tmp_path / f"{key}.png"
    r = _run("plot", logs[key], "--out", out)
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = _run("plot", logs[key], "--out", tmp_path / "p.png", "--profile", key)
    assert r.exit_code == 0, r.output


def test_decode_cia402_shows_the_torque_in_nm(logs: dict[str, Path]) -> None:
    from stickslip_fw.profiles.cia402 import default_torque_scale

    per = default_torque_scale(default_config().drives).wheel_per_mille
    r = _run("decode", logs["cia402"], "--profile", "cia402", "--format", "json")
    assert r.exit_code == 0, r.output
    frames = json.loads(r.stdout)["frames"]
    rpdo = [f["signals"] for f in frames if f["name"].startswith("RPDO1_")]
    tpdo = [f["signals"] for f in frames if f["name"].startswith("TPDO2_")
            or "torque_actual" in f["signals"]]
    moving = [s for s in rpdo if s["target_torque"] != 0]
    assert moving, "no non-zero torque command in the log"
    s = moving[0]
    assert s["target_torque_nm"] == pytest.approx(s["target_torque"] * per, rel=1e-6)
    assert all("torque_actual_nm" in s for s in tpdo)
    r = _run("decode", logs["cia402"])  # CSV: the Nm columns beside the per mille ones
    assert r.exit_code == 0, r.output
    header = r.stdout.splitlines()[0].split(",")
    assert header.index("target_torque_nm") == header.index("target_torque") + 1


def test_native_profile_of_a_cia402_log_is_one_error_line(logs: dict[str, Path]) -> None:
    for cmd in ("decode", "plot"):
        r = _run(cmd, logs["cia402"], "--profile", "native")
        assert r.exit_code == 1, r.output
        (line,) = r.output.strip().splitlines()
        assert line == ("Error: cia402.blf: a cia402 log (CANopen frames); --profile native "
                        "would misread it (use --profile cia402 or leave it out)")


def test_a_wrong_profile_of_a_log_is_one_error_line_in_either_direction(
        logs: dict[str, Path]) -> None:
    r = _run("replay", logs["cia402"], "--profile", "native")
    assert r.exit_code == 1, r.output
    (line,) = r.output.strip().splitlines()
    assert line == ("Error: cia402.blf: a cia402 log (CANopen frames); --profile native "
                    "would misread it (use --profile cia402 or leave it out)")
    for cmd in ("replay", "decode", "plot"):
        r = _run(cmd, logs["native"], "--profile", "cia402")
        assert r.exit_code == 1, (cmd, r.output)
        (line,) = r.output.strip().splitlines()
        assert line == ("Error: native.blf: a native log (8-byte DRIVE_FEEDBACK frames); "
                        "--profile cia402 would misread it (use --profile native or leave it "
                        "out)"), cmd


def test_monitor_profile_cia402_once_on_a_virtual_bus() -> None:
    r = _run("monitor", "--profile", "cia402", "-i", "virtual", "-c", "profile_tools_mon",
             "--once", "--duration", "0.05")
    assert r.exit_code == 0, r.output
    r = _run("monitor", "--profile", "native", "-i", "virtual", "-c", "profile_tools_mon",
             "--once", "--duration", "0.05")
    assert r.exit_code == 0, r.output
