"""`stickslip log` against python-can's logger (issue 25, item 6): -a/--append, -s/--file-size
rotation (python-can's SizedRotatingLogger), -v after the subcommand, demo's -i/-c, a serial
interface without pyserial named in one line."""

from __future__ import annotations

import importlib.util
import logging
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.buslog import record
from stickslip_fw.runtime.bus import BusUnavailable, open_bus
from stickslip_fw.wire.frames import CanAdapter, Sync
from virtual_sender import sending, sync_frames

ADAPTER = CanAdapter()


def _queued(n: int, first: int = 0) -> tuple[can.BusABC, list[int]]:
    """A virtual bus with ``n`` SYNC frames already queued on it (counters first..)."""
    ch = f"parity-{uuid.uuid4().hex[:8]}"
    rx = can.Bus(interface="virtual", channel=ch)
    tx = can.Bus(interface="virtual", channel=ch)
    sent = []
    for k in range(first, first + n):
        tx.send(ADAPTER.to_message(Sync(k & 0xFF)))
        sent.append(k & 0xFF)
    tx.shutdown()
    return rx, sent


def _record(path: Path, n: int, first: int = 0, **kw: object) -> tuple[int, dict, list[int]]:
    bus, sent = _queued(n, first)
    stats: dict = {}
    try:
        got = record.record(bus, path, threading.Event(), max_frames=n, stats=stats, **kw)
    finally:
        bus.shutdown()
    return got, stats, sent


def _counters(path: Path) -> list[int]:
    return [bytes(m.data)[0] for m in can.LogReader(path)]


@pytest.mark.parametrize("suffix", [".log", ".csv", ".blf"])
def test_append_adds_to_the_log(tmp_path: Path, suffix: str) -> None:
    f = tmp_path / f"bus{suffix}"
    _, _, a = _record(f, 10)
    got, _, b = _record(f, 7, first=10, append=True)
    assert got == 7
    assert _counters(f) == a + b  # the first 10, then the 7, in order


def test_append_refused_where_python_can_would_rewrite(tmp_path: Path) -> None:
    f = tmp_path / "bus.asc"
    f.write_text("keep\n")
    with pytest.raises(ValueError, match=r"cannot append to \.asc"):
        _record(f, 3, append=True)
    assert f.read_text() == "keep\n"  # untouched


def test_file_size_rotation_keeps_every_frame(tmp_path: Path) -> None:
    f = tmp_path / "bus.log"
    got, stats, sent = _record(f, 300, max_bytes=2000)
    rotated = sorted(p for p in tmp_path.iterdir() if p != f)
    assert got == 300 and stats["rotations"] == len(rotated) > 0
    for p in rotated:  # python-can's names: STEM_<time>_#NNN.SUFFIX, each full
        assert p.name.startswith("bus_") and "_#" in p.name and p.suffix == ".log"
        assert p.stat().st_size >= 2000
    order = sorted(rotated, key=lambda p: p.name.rsplit("#", 1)[1])
    frames = [c for p in [*order, f] for c in _counters(p)]
    assert frames == sent  # nothing lost, nothing twice, in order across the files


def test_file_size_refused_for_a_format_python_can_does_not_rotate(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="rotates only"):
        record.check_log_mode(tmp_path / "bus.trc", max_bytes=100)
    with pytest.raises(ValueError, match="rotates only"):
        record.check_log_mode(tmp_path / "bus.log.gz", max_bytes=100)


def _cli(*args: object) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_log_cli_append_and_rotate(tmp_path: Path) -> None:
    ch = f"parity-cli-{uuid.uuid4().hex[:8]}"
    with sending(ch, sync_frames, 0.001):
        f = tmp_path / "run.log"
        r1 = _cli("log", f, "-i", "virtual", "-c", ch, "--max-frames", "20")
        r2 = _cli("log", f, "-a", "-i", "virtual", "-c", ch, "--max-frames", "15")
        g = tmp_path / "rot" / "big.csv"
        g.parent.mkdir()
        r3 = _cli("log", g, "-s", "1500", "-i", "virtual", "-c", ch, "--max-frames", "200")
    assert r1.exit_code == 0 and r2.exit_code == 0, (r1.output, r2.output)
    assert "15 frames recorded to" in r2.stdout and "(appended)" in r2.stdout
    assert len(_counters(f)) == 35
    assert r3.exit_code == 0, r3.output
    files = list(g.parent.iterdir())
    assert len(files) > 1 and f"{len(files) - 1} full file(s) rotated" in r3.stdout
    assert sum(len(list(can.LogReader(p))) for p in files) == 200


@pytest.mark.parametrize(("args", "needle"), [
    (["-a", "--force"], "--append adds to FILE, --force replaces it"),
    (["-s", "100", "x.trc"], "rotates only"),
    (["-a", "x.asc"], "cannot append to .asc"),
])
def test_log_cli_refusals_are_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    files = [a for a in args if "." in a]
    opts = [a for a in args if "." not in a]
    target = tmp_path / (files[0] if files else "x.log")
    r = _cli("log", target, *opts, "-i", "virtual", "-c", "parity-x")
    assert r.exit_code == 2, r.output
    assert needle in r.output and "Traceback" not in r.output
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def _restore_logging() -> Iterator[None]:
    root = logging.getLogger()
    level = root.level
    yield
    root.setLevel(level)


@pytest.mark.usefixtures("_restore_logging")
@pytest.mark.parametrize(("args", "level"), [
    (["faults", "--list", "-v"], logging.INFO),
    (["faults", "--list", "-vv"], logging.DEBUG),
    (["-v", "faults", "--list", "-v"], logging.DEBUG),  # the two add up
    (["drives", "scan", "-v", "--help"], None),  # accepted on a group's subcommand
])
def test_verbose_after_the_subcommand(args: list[str], level: int | None) -> None:
    logging.getLogger().setLevel(logging.WARNING)
    r = _cli(*args)
    assert r.exit_code == 0, r.output
    if level is not None:
        assert logging.getLogger().level == level


def test_every_command_takes_v() -> None:
    import click

    def walk(cmd: click.Command, path: str) -> list[str]:
        missing = [] if any("-v" in p.opts for p in cmd.params) else [path]
        if isinstance(cmd, click.Group):
            for name, sub in cmd.commands.items():
                missing += walk(sub, f"{path} {name}")
        return missing

    assert [m for name, c in cli.commands.items() for m in walk(c, name)] == []


@pytest.mark.parametrize(("args", "needle"), [
    (["-i", "pcan"], "only a bus of its own"),
    (["-i", "virtual"], "only a bus of its own"),
    (["-i", "socketcan", "-c", "can0"], "not a virtual CAN"),
    (["-i", "lockstep", "-c", "x"], "needs -i socketcan or -i udp_multicast"),
])
def test_demo_takes_i_and_c_and_never_a_real_bus(tmp_path: Path, args: list[str],
                                                 needle: str) -> None:
    r = _cli("demo", "--plant", "wheel", "--out", tmp_path / "d", *args)
    assert r.exit_code == 2 and needle in r.output, r.output
    assert not (tmp_path / "d").exists()


def test_demo_lockstep_by_i(tmp_path: Path) -> None:
    r = _cli("demo", "--plant", "wheel", "-i", "lockstep", "--duration", "1",
             "--out", tmp_path / "d")
    assert r.exit_code == 0, r.output
    assert "bus: lockstep" in r.stdout


@pytest.mark.skipif(importlib.util.find_spec("serial") is not None,
                    reason="pyserial is installed here: the hint is for installs without it")
@pytest.mark.parametrize("iface", ["slcan", "seeedstudio"])
def test_serial_interface_without_pyserial_is_one_line(iface: str) -> None:
    with pytest.raises(BusUnavailable, match=f"{iface} needs the pyserial package, not "
                                             "installed: pip install pyserial"):
        open_bus(iface, "/dev/ttyUSB0")
    r = _cli("log", "x.log", "-i", iface, "-c", "/dev/ttyUSB0", "--duration", "1")
    assert r.exit_code == 1 and "pip install pyserial" in r.output
    assert len(r.output.strip().splitlines()) == 1
