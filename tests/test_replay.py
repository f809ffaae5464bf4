"""``stickslip replay LOG`` on a committed bus log of an emulated run.

``tests/data/replay_wheel_traction.blf``: the traction phase of ``stickslip demo --plant wheel
--duration 3`` (daemon, six-drive emulator on the single-wheel plant and the bus logger as
three processes on udp_multicast in a private network namespace; the built-in config:
wheels 1 and 4 PID, 2, 3, 5, 6 traction), 300 ticks, 6320 frames, written by python-can's
BLF writer (``stickslip log``)."""

from __future__ import annotations

import json
from pathlib import Path

import can
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.buslog.replay import load_replay_config, replay_log
from stickslip_fw.wire.frames import CanAdapter, Command, Sync

LOG = Path(__file__).resolve().parent / "data" / "replay_wheel_traction.blf"
ADAPTER = CanAdapter()
TRACTION_WHEELS = (2, 3, 5, 6)


def _run(*args: object) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args])


def _recorded_commands() -> list[tuple[int, int, float]]:
    """(tick index, wheel, torque) of every recorded enabled DRIVE_COMMAND, in log order."""
    out = []
    tick = -1
    cmd_ids = {fc.frame_id for fc in ADAPTER.command.values()}
    for m in can.LogReader(LOG):
        if m.arbitration_id == ADAPTER.sync.frame_id:
            tick += 1
        elif m.arbitration_id in cmd_ids:
            f = ADAPTER.from_message(m)
            assert isinstance(f, Command)
            if not f.enable:
                break
            out.append((tick, f.node, f.torque))
    return out


def test_committed_log_replays_with_zero_divergence() -> None:
    r = _run("replay", LOG, "--json", "--check")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["diverged"] is False and d["first_divergence"] is None
    assert d["ticks"] == 300 and d["compared"] == 6 * 300 and d["missing_recorded"] == 0
    assert d["largest_difference"]["diff"] == 0.0
    r = _run("replay", LOG)
    lines = r.stdout.splitlines()
    assert r.exit_code == 0 and len(lines) == 2
    assert lines[0] == "no divergence: 1800 commands over 300 ticks match within 1e-09 Nm"
    assert lines[1].startswith("largest difference: 0.000 Nm")


def test_changed_parameter_is_found_at_the_right_tick(tmp_path: Path) -> None:
    """tau_max clamps the traction torque: the first divergence is the first recorded tick
    where a traction wheel commanded more than the new tau_max (found from the log itself)."""
    tau_max = 2.0
    params = tmp_path / "params.toml"
    params.write_text(f"[traction]\ntau_max = {tau_max}\n")
    expected = next((k, w, tq) for k, w, tq in _recorded_commands()
                    if w in TRACTION_WHEELS and tq > tau_max + 1e-9)
    r = _run("replay", LOG, "--params", params, "--json", "--plot", tmp_path / "r.svg")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    first = d["first_divergence"]
    assert (first["tick"], first["wheel"]) == expected[:2]
    assert first["replayed"] == tau_max and first["recorded"] == expected[2]
    assert d["largest_difference"]["diff"] > first["diff"] > 0
    assert (tmp_path / "r.svg").read_text().lstrip().startswith("<?xml")
    r = _run("replay", LOG, "--params", params, "--check")
    assert r.exit_code == 1
    assert r.stdout.startswith(f"first divergence: tick {expected[0]} ")


def test_injected_divergence_in_the_log(tmp_path: Path) -> None:
    """One recorded command changed by 0.5 Nm at tick 123, wheel 3: found there, exactly."""
    bad = tmp_path / "bad.blf"
    tick = -1
    with can.Logger(str(bad)) as w:
        for m in can.LogReader(LOG):
            if m.arbitration_id == ADAPTER.sync.frame_id:
                tick += 1
            if tick == 123 and m.arbitration_id == ADAPTER.command[3].frame_id:
                f = ADAPTER.from_message(m)
                assert isinstance(f, Command)
                m2 = ADAPTER.command_message(3, f.torque + 0.5, f.enable, f.mode, f.counter,
                                             m.timestamp)
                m = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id,
                                is_extended_id=False, data=m2.data, channel=m.channel)
            w.on_message_received(m)
    res = replay_log(bad, load_replay_config(None, None))
    assert res.first is not None
    assert (res.first.tick, res.first.wheel) == (123, 3)
    assert abs(res.first.diff - 0.5) < 1e-9
    assert res.largest is not None and res.largest.tick == 123


def test_replay_errors_are_one_line(tmp_path: Path) -> None:
    r = _run("replay", LOG, "--plot", tmp_path / "x.txt")
    assert r.exit_code == 2 and "name it .png, .svg, .pdf" in r.output
    only_sync = tmp_path / "s.log"
    with can.Logger(str(only_sync)) as w:
        for k in range(3):
            w.on_message_received(ADAPTER.to_message(Sync(k), 1.0 + 0.01 * k))
    r = _run("replay", only_sync)
    assert r.exit_code == 1 and r.output.strip() == (
        "Error: s.log: no DRIVE_COMMAND frames to compare with")
    bad = tmp_path / "p.toml"
    bad.write_text("[traction]\ntau_max = -1\n")
    r = _run("replay", LOG, "--params", bad)
    assert r.exit_code == 1 and len(r.output.strip().splitlines()) == 1
    assert "tau_max" in r.output
