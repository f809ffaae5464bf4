"""One set of bus options on every command that touches a bus.

``-i/--interface`` (any python-can interface), ``-c/--channel``, ``-b/--bitrate``,
``--config`` ([bus] of the robot config) and python-can's own configuration when none is
given."""

from __future__ import annotations

import json
import uuid
from pathlib import Path
from typing import Any

import can
import click
import pytest
from click.testing import CliRunner
from stickslip_cli.busopts import resolve_bus
from stickslip_cli.main import cli
from stickslip_fw.config import load_config
from stickslip_fw.wire.frames import CanAdapter
from virtual_sender import sending, sync_frames

ADAPTER = CanAdapter()
BUS_COMMANDS = [["run"], ["emulate"], ["log", "x.log"], ["monitor"], ["tune", "get", "k_i"],
                ["tune", "set", "k_i", "5"]]
#: python-can's environment configuration, cleared so the host's cannot leak into a test
NO_PYCAN_ENV = {"CAN_INTERFACE": None, "CAN_CHANNEL": None, "CAN_BITRATE": None,
                "CAN_CONFIG": None}


def _run(*args: object, env: dict[str, str | None] | None = None) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args], env={**NO_PYCAN_ENV, **(env or {})})


def _channel() -> str:
    return f"test-busopts-{uuid.uuid4().hex[:8]}"


def _sending(channel: str) -> Any:
    """SYNC frames on a virtual channel every 2 ms while inside."""
    return sending(channel, sync_frames, 0.002)


@pytest.mark.parametrize("cmd", BUS_COMMANDS, ids=lambda c: " ".join(c))
def test_every_bus_command_has_the_same_options(cmd: list[str]) -> None:
    r = _run(*cmd, "--help")
    assert r.exit_code == 0, r.output
    text = r.stdout
    for opt in ("-i, --interface", "-c, --channel", "-b, --bitrate", "--config"):
        assert opt in text, (cmd, opt)
    assert "pcan" in text and "kvaser" in text  # any python-can interface


@pytest.mark.parametrize("cmd", BUS_COMMANDS, ids=lambda c: " ".join(c))
def test_any_python_can_interface_is_accepted(cmd: list[str], tmp_path: Path) -> None:
    """-i pcan is not refused by the option parser; opening it fails in one line (no PCAN
    driver here), with the interface's own reason."""
    args = [a if a != "x.log" else str(tmp_path / "x.log") for a in cmd]
    r = _run(*args, "-i", "pcan", "-c", "PCAN_USBBUS1", "-b", "500000",
             *(["--duration", "0.1"] if cmd[0] in ("run", "emulate") else []))
    assert r.exit_code == 1, r.output
    errs = [ln for ln in r.output.splitlines() if ln.startswith("Error")]
    assert len(errs) == 1 and "cannot open the bus" in errs[0], r.output
    assert "Invalid value" not in r.output


def test_log_takes_the_bus_from_the_robot_config(tmp_path: Path) -> None:
    ch = _channel()
    cfg = tmp_path / "robot.toml"
    cfg.write_text(f'[bus]\ninterface = "virtual"\nchannel = "{ch}"\n')
    out = tmp_path / "bus.log"
    with _sending(ch):
        r = _run("log", out, "--config", cfg, "--max-frames", "5")
    assert r.exit_code == 0, r.output
    assert "5 frames recorded" in r.stdout
    assert len(list(can.LogReader(out))) == 5


def test_log_and_monitor_use_python_cans_configuration(tmp_path: Path) -> None:
    ch = _channel()
    out = tmp_path / "bus.log"
    env = {"CAN_INTERFACE": "virtual", "CAN_CHANNEL": ch}
    with _sending(ch):
        r = _run("log", out, "--max-frames", "4", env=env)  # no -i at all
        assert r.exit_code == 0, r.output
        # -i given, no -c: python-can's channel for that interface
        r2 = _run("log", tmp_path / "b2.log", "-i", "virtual", "--max-frames", "4", env=env)
        assert r2.exit_code == 0, r2.output
    assert len(list(can.LogReader(out))) == 4
    assert len(list(can.LogReader(tmp_path / "b2.log"))) == 4


def test_no_bus_configured_is_one_line() -> None:
    r = _run("monitor", "--once", "--duration", "0.1")
    if "cannot open the bus" in r.output:  # a ~/.canrc on this machine names a bus
        pytest.skip("python-can is configured on this machine (~/.canrc)")
    assert r.exit_code == 1
    assert r.output.strip().splitlines() == [
        "Error: no CAN interface configured: pass -i/--interface (and -c/--channel), "
        "--config with a [bus] table, or configure python-can (CAN_INTERFACE, ~/.canrc)"]


def test_run_and_emulate_short_options(tmp_path: Path) -> None:
    ch = _channel()
    cfgp = tmp_path / "robot.toml"
    cfgp.write_text("[rt]\npriority = 0\ncpus = []\nmlockall = false\ngc_freeze = false\n")
    r = _run("run", "--config", cfgp, "-i", "virtual", "-c", ch, "-b", "1000000",
             "--duration", "0.05", "--controller", "velocity")
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["ticks"] + s["skipped"] == 5  # every deadline a tick or a counted skip
    r = _run("emulate", "-i", "virtual", "-c", ch, "--duration", "0.05", "--plant", "wheel")
    assert r.exit_code == 0, r.output


def test_resolution_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for k in NO_PYCAN_ENV:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setattr("stickslip_cli.busopts.python_can_config", lambda: {})
    cfgp = tmp_path / "robot.toml"
    cfgp.write_text('[bus]\ninterface = "pcan"\nchannel = "PCAN_USBBUS1"\nbitrate = 500000\n')
    cfg = load_config(cfgp)
    assert cfg.bus.bitrate == 500000 and cfg.bus.explicit
    s = resolve_bus(None, None, None, cfg)
    assert (s.interface, s.channel, s.bitrate) == ("pcan", "PCAN_USBBUS1", 500000)
    s = resolve_bus(None, "PCAN_USBBUS2", 250000, cfg)  # -c, -b override [bus]
    assert (s.interface, s.channel, s.bitrate) == ("pcan", "PCAN_USBBUS2", 250000)
    s = resolve_bus("virtual", None, None, cfg)  # another interface: not [bus]'s channel
    assert (s.interface, s.channel, s.bitrate) == ("virtual", "stickslip", None)
    monkeypatch.setattr("stickslip_cli.busopts.python_can_config",
                        lambda: {"interface": "kvaser", "channel": 0, "bitrate": 1000000})
    s = resolve_bus(None, None, None, None)
    assert (s.interface, s.channel, s.bitrate, s.source) == (
        "kvaser", "0", 1000000, "python-can configuration")
    s = resolve_bus("kvaser", "1", None, None)  # same interface: python-can fills the rest
    assert (s.interface, s.channel, s.bitrate) == ("kvaser", "1", 1000000)
    s = resolve_bus("virtual", None, None, None)  # another interface: nothing of it
    assert (s.interface, s.bitrate) == ("virtual", None)
    s = resolve_bus(None, None, None, cfg)  # an explicit [bus] wins over python-can's
    assert s.interface == "pcan"
    monkeypatch.setattr("stickslip_cli.busopts.python_can_config", lambda: {})
    with pytest.raises(click.ClickException):
        resolve_bus(None, None, None, None)
