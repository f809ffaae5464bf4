"""Python-can's own bus options on every command that opens a bus.

``--filter ID:MASK|ID~MASK`` (hex, repeatable), ``--bus-kwargs KEY=VALUE`` (repeatable),
``--fd``, ``--data-bitrate``, and the config's ``[bus] fd / data_bitrate`` and ``[bus.kwargs]``
passed through to ``can.Bus``; bad values are one ``Error`` line and a non-zero exit."""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import can
import click
import pytest
from click.testing import CliRunner
from stickslip_cli.busopts import BusExtras, resolve_bus
from stickslip_cli.main import cli
from stickslip_fw.config import ConfigError, load_config
from stickslip_fw.runtime.bus import open_bus, parse_bus_kwargs, parse_filters, software_filters
from virtual_sender import sending

NO_PYCAN_ENV = {"CAN_INTERFACE": None, "CAN_CHANNEL": None, "CAN_BITRATE": None,
                "CAN_CONFIG": None}
BUS_COMMANDS = [["run"], ["emulate"], ["log", "x.log"], ["monitor"], ["tune", "get", "k_i"],
                ["tune", "set", "k_i", "5"], ["drives", "scan"], ["drives", "status"],
                ["drives", "reset", "1"]]
#: the quickest way through each command once the bus is open
QUICK = {"run": ["--duration", "0.02", "--controller", "velocity"],
         "emulate": ["--duration", "0.02", "--plant", "wheel"],
         "monitor": ["--once", "--duration", "0.02"]}


def _run(*args: object) -> Any:
    return CliRunner().invoke(cli, [str(a) for a in args], env=NO_PYCAN_ENV)


def _channel() -> str:
    return f"test-pycan-opts-{uuid.uuid4().hex[:8]}"


def _errors(output: str) -> list[str]:
    return [ln for ln in output.splitlines() if ln.startswith("Error")]


@pytest.fixture
def bus_calls(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """Every ``can.Bus(...)`` call's keyword arguments (the real bus is still opened)."""
    calls: list[dict[str, Any]] = []
    real = can.Bus

    def spy(*args: Any, **kwargs: Any) -> Any:
        calls.append(dict(kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(can, "Bus", spy)
    return calls


def _sending(channel: str, ids: tuple[int, ...]) -> Any:
    """Frames with each of ``ids`` on a virtual channel, a round every 2 ms, while inside."""
    return sending(channel, lambda _k: [can.Message(arbitration_id=i, data=b"\0" * 8,
                                                    is_extended_id=False) for i in ids], 0.002)


# ------------------------------------------------------------------------- parsing


def test_filter_syntax_is_python_cans() -> None:
    assert parse_filters("181:7FF") == [{"can_id": 0x181, "can_mask": 0x7FF}]
    assert parse_filters("100:7FC 200:7F0") == [{"can_id": 0x100, "can_mask": 0x7FC},
                                                {"can_id": 0x200, "can_mask": 0x7F0}]
    assert parse_filters("0x80:7ff,701:7F8") == [{"can_id": 0x80, "can_mask": 0x7FF},
                                                 {"can_id": 0x701, "can_mask": 0x7F8}]
    inv = parse_filters("200~7F0")
    assert inv == [{"can_id": 0x200 | 0x20000000, "can_mask": 0x7F0}]  # CAN_INV_FILTER
    for bad in ("181", "181-7FF", "zz:7FF", "181:7FF:1", "", "20000000:1", "200~0", ":7FF"):
        with pytest.raises(ValueError):
            parse_filters(bad)


def test_bus_kwargs_syntax_is_python_cans() -> None:
    assert parse_bus_kwargs(["rx_queue_size=5", "app-name=MyApp", "x=1.5 flag=True"]) == {
        "rx_queue_size": 5, "app_name": "MyApp", "x": 1.5, "flag": True}
    for bad in (["=5"], ["5x=1"], ["novalue"], ["channel=vcan0"], ["fd=True"],
                ["can_filters=1"], ["bitrate=500000"]):
        with pytest.raises(ValueError):
            parse_bus_kwargs(bad)


def test_inverse_filter_passes_exactly_the_other_frames() -> None:
    """On software-filtering interfaces ID~MASK becomes positive filters; every 11-bit id
    passes them iff it does not match ID:MASK."""
    for text in ("200~7F0", "181~7FF", "0~1"):
        (f,) = parse_filters(text)
        cid, mask = f["can_id"] & 0x1FFFFFFF, f["can_mask"]
        soft = software_filters([f])
        for i in range(0x800):
            passes = any((s["can_id"] ^ i) & s["can_mask"] == 0 for s in soft)
            assert passes == ((i & mask) != (cid & mask)), (text, hex(i))


def test_filters_reach_a_virtual_bus_and_filter() -> None:
    ch = _channel()
    rx = open_bus("virtual", ch, can_filters=parse_filters("200~7F0") + parse_filters("205:7FF"))
    tx = can.Bus(interface="virtual", channel=ch)
    try:
        for i in (0x1FF, 0x200, 0x205, 0x20F, 0x210):
            tx.send(can.Message(arbitration_id=i, is_extended_id=False))
        got = []
        while (m := rx.recv(0.05)) is not None:
            got.append(m.arbitration_id)
    finally:
        rx.shutdown()
        tx.shutdown()
    assert got == [0x1FF, 0x205, 0x210]


def test_data_bitrate_needs_fd_in_open_bus() -> None:
    with pytest.raises(can.CanInitializationError, match="needs CAN FD"):
        open_bus("virtual", _channel(), data_bitrate=2_000_000)


# ------------------------------------------------------------------------- the commands


@pytest.mark.parametrize("cmd", BUS_COMMANDS, ids=lambda c: " ".join(c))
def test_every_bus_command_has_python_cans_options(cmd: list[str]) -> None:
    r = _run(*cmd, "--help")
    assert r.exit_code == 0, r.output
    for opt in ("--fd", "--data-bitrate", "--filter", "--bus-kwargs", "-i, --interface"):
        assert opt in r.stdout, (cmd, opt)


@pytest.mark.parametrize("cmd", BUS_COMMANDS, ids=lambda c: " ".join(c))
@pytest.mark.parametrize("bad,says", [
    (["--filter", "181/7FF"], "--filter"),
    (["--filter", "181:7FF", "--filter", "1G1:7FF"], "--filter"),
    (["--bus-kwargs", "rx queue=5"], "--bus-kwargs"),
    (["--bus-kwargs", "channel=vcan1"], "--bus-kwargs"),
    (["--data-bitrate", "2000000"], "needs CAN FD"),
], ids=["filter", "second-filter", "kwargs", "reserved-kwarg", "data-bitrate-without-fd"])
def test_bad_bus_options_are_one_line(cmd: list[str], bad: list[str], says: str,
                                      tmp_path: Path, bus_calls: list[dict[str, Any]]) -> None:
    args = [a if a != "x.log" else str(tmp_path / "x.log") for a in cmd]
    r = _run(*args, "-i", "virtual", "-c", _channel(), *bad, *QUICK.get(cmd[0], []))
    assert r.exit_code != 0, r.output
    errs = _errors(r.output)
    assert len(errs) == 1 and says in errs[0], r.output
    assert bus_calls == []  # refused before any bus was opened
    assert not (tmp_path / "x.log").exists()


@pytest.mark.parametrize("cmd", [["monitor"], ["run"], ["emulate"]], ids=lambda c: c[0])
def test_options_reach_can_bus(cmd: list[str], bus_calls: list[dict[str, Any]],
                               tmp_path: Path) -> None:
    cfgp = tmp_path / "robot.toml"
    cfgp.write_text("[rt]\npriority = 0\ncpus = []\nmlockall = false\ngc_freeze = false\n")
    conf = ["--config", cfgp] if cmd[0] == "run" else []
    r = _run(*cmd, *conf, "-i", "virtual", "-c", _channel(), "--fd", "--data-bitrate",
             "2000000", "--filter", "80:7FF", "--filter", "180:7F8 600~700",
             "--bus-kwargs", "rx_queue_size=64", "--bus-kwargs", "preserve_timestamps=True",
             *QUICK[cmd[0]])
    assert r.exit_code == 0, r.output
    assert len(bus_calls) == 1
    kw = bus_calls[0]
    assert kw["interface"] == "virtual" and kw["fd"] is True and kw["data_bitrate"] == 2_000_000
    assert kw["rx_queue_size"] == 64 and kw["preserve_timestamps"] is True
    flt = kw["can_filters"]
    assert flt[:2] == [{"can_id": 0x80, "can_mask": 0x7FF}, {"can_id": 0x180, "can_mask": 0x7F8}]
    assert flt[2:] == software_filters(parse_filters("600~700"))  # virtual: no kernel inverse


def test_log_records_only_the_filtered_frames(tmp_path: Path) -> None:
    ch = _channel()
    out = tmp_path / "bus.log"
    with _sending(ch, (0x080, 0x181, 0x182, 0x201, 0x691)):
        r = _run("log", out, "-i", "virtual", "-c", ch, "--filter", "180:7F8",
                 "--max-frames", "20")
    assert r.exit_code == 0, r.output
    ids = {m.arbitration_id for m in can.LogReader(out)}
    assert ids == {0x181, 0x182}


def test_config_bus_table_passes_kwargs_through(tmp_path: Path,
                                                bus_calls: list[dict[str, Any]]) -> None:
    ch = _channel()
    cfgp = tmp_path / "robot.toml"
    cfgp.write_text(f'[bus]\ninterface = "virtual"\nchannel = "{ch}"\nfd = true\n'
                    "data_bitrate = 5000000\n[bus.kwargs]\nrx_queue_size = 7\n"
                    "preserve_timestamps = true\n")
    cfg = load_config(cfgp)
    assert cfg.bus.fd and cfg.bus.data_bitrate == 5_000_000
    assert dict(cfg.bus.kwargs) == {"rx_queue_size": 7, "preserve_timestamps": True}
    r = _run("monitor", "--config", cfgp, "--once", "--duration", "0.02")
    assert r.exit_code == 0, r.output
    kw = bus_calls[-1]
    assert (kw["channel"], kw["fd"], kw["data_bitrate"], kw["rx_queue_size"],
            kw["preserve_timestamps"]) == (ch, True, 5_000_000, 7, True)
    # the command line adds to and overrides [bus.kwargs]
    r = _run("monitor", "--config", cfgp, "--bus-kwargs", "rx_queue_size=3", "--once",
             "--duration", "0.02")
    assert r.exit_code == 0, r.output
    assert bus_calls[-1]["rx_queue_size"] == 3 and bus_calls[-1]["preserve_timestamps"] is True
    # another interface on the command line: nothing of [bus]
    s = resolve_bus("pcan", None, None, cfg)
    assert s.extra == {} and s.channel is None
    # --no-fd against [bus] fd = true: then [bus] data_bitrate has no FD to go with
    with pytest.raises(click.ClickException, match="needs CAN FD"):
        resolve_bus(None, None, None, cfg, extras=BusExtras(fd=False))
    s = resolve_bus(None, None, None, cfg, extras=BusExtras(fd=True, data_bitrate=8_000_000))
    assert (s.extra["fd"], s.extra["data_bitrate"]) == (True, 8_000_000)


@pytest.mark.parametrize("text,says", [
    ('[bus]\ninterface = "virtual"\nbitrat = 500000\n', "[bus] bitrat: unknown key"),
    ('[bus]\ninterface = "virtual"\n[bus.kwargs]\nchannel = "x"\n', "[bus.kwargs]"),
    ('[bus]\ninterface = "virtual"\n[bus.kwargs]\nsub = {a = 1}\n', "[bus.kwargs] sub"),
    ('[bus]\ninterface = "virtual"\ndata_bitrate = 2000000\n', "needs fd = true"),
    ('[bus]\ninterface = "virtual"\nfd = "yes"\n', "[bus] fd"),
    ('[bus]\nkwargs = 3\n', "[bus] kwargs"),
])
def test_config_bus_errors_are_one_line(tmp_path: Path, text: str, says: str) -> None:
    p = tmp_path / "robot.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert says in msg and "\n" not in msg, msg
    if "bitrat" in says:
        assert "[bus.kwargs]" in msg  # where an interface option goes instead
