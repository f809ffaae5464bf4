"""``stickslip tune`` and tuneclient.tune_request against a ControllerNode on a virtual bus."""

from __future__ import annotations

import threading
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import click
import pytest
from click.testing import CliRunner
from stickslip_cli import cmd_tune
from stickslip_cli.common import Ctx
from stickslip_fw.buslog import tuneclient
from stickslip_fw.config import load_config
from stickslip_fw.node import ControllerNode, TuningPolicy, WheelSetup
from stickslip_fw.wire.frames import CanAdapter, TuneRequest, TuneResponse

ADAPTER = CanAdapter()
RESULT = ADAPTER.choices("TUNE_RESPONSE", "tune_result")


@click.group()
@click.pass_context
def root(ctx: click.Context) -> None:
    ctx.obj = Ctx()


for _c in cmd_tune.COMMANDS:
    root.add_command(_c)


@dataclass
class Daemon:
    """A ControllerNode answering on a virtual channel from a thread."""

    channel: str
    node: ControllerNode
    seen: list[can.Message]


@pytest.fixture
def daemon() -> Iterator[Daemon]:
    ch = f"test-tune-{uuid.uuid4().hex[:8]}"
    node = ControllerNode([WheelSetup(1, "velocity"), WheelSetup(2, "traction"),
                           WheelSetup(3, "traction")], ADAPTER,
                          tuning=TuningPolicy(enabled=True, rate=100.0, burst=100))
    bus = can.Bus(interface="virtual", channel=ch)
    stop = threading.Event()
    seen: list[can.Message] = []

    def loop() -> None:
        while not stop.is_set():
            m = bus.recv(0.01)
            if m is None:
                continue
            seen.append(m)
            for r in node.handle(m):
                bus.send(r)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        yield Daemon(ch, node, seen)
    finally:
        stop.set()
        th.join(2)
        bus.shutdown()


def _bus(ch: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=ch)


def _traction(node: ControllerNode, wheel: int):
    return next(s for s in node.setups() if s.node == wheel).traction


# ------------------------------------------------------------------------------ library


def test_get_and_set(daemon: Daemon) -> None:
    bus = _bus(daemon.channel)
    try:
        r = tuneclient.tune_request(bus, ADAPTER, "get", "k_i", wheel=0, timeout=2.0)
        assert r.result == RESULT["OK"] and r.value == 4.0
        r = tuneclient.tune_request(bus, ADAPTER, "set", "k_i", 5.5, wheel=0, timeout=2.0)
        assert r.result == RESULT["OK"] and r.value == 5.5
        assert _traction(daemon.node, 2).k_i == 5.5 and _traction(daemon.node, 3).k_i == 5.5
        r = tuneclient.tune_request(bus, ADAPTER, "set", "k_d", 2.0, wheel=3, timeout=2.0)
        assert r.result == RESULT["OK"]
        assert _traction(daemon.node, 2).k_d == 4.0 and _traction(daemon.node, 3).k_d == 2.0
        r = tuneclient.tune_request(bus, ADAPTER, "get", "v_ref", wheel=1, timeout=2.0)
        assert r.value == pytest.approx(0.06)
    finally:
        bus.shutdown()


def test_refused_value_changes_nothing(daemon: Daemon) -> None:
    bus = _bus(daemon.channel)
    try:
        before = daemon.node.setups()
        r = tuneclient.tune_request(bus, ADAPTER, "set", "alpha_max", -5.0, timeout=2.0)
        assert tuneclient.result_name(ADAPTER, r.result) == "INVALID_VALUE"
        assert r.value == 1.0  # the value still in effect
        r = tuneclient.tune_request(bus, ADAPTER, "set", "kp", 1.0, wheel=2, timeout=2.0)
        assert tuneclient.result_name(ADAPTER, r.result) == "NOT_APPLICABLE"
        assert daemon.node.setups() == before
    finally:
        bus.shutdown()


def test_local_refusals_send_nothing(daemon: Daemon) -> None:
    bus = _bus(daemon.channel)
    try:
        with pytest.raises(tuneclient.TuneError,
                           match=r"unknown parameter 'bogus'; valid: k_i, k_d"):
            tuneclient.tune_request(bus, ADAPTER, "get", "bogus")
        with pytest.raises(tuneclient.TuneError, match="wheel 7"):
            tuneclient.tune_request(bus, ADAPTER, "get", "k_i", wheel=7)
        with pytest.raises(tuneclient.TuneError, match="finite"):
            tuneclient.tune_request(bus, ADAPTER, "set", "k_i", float("nan"))
        with pytest.raises(tuneclient.TuneError, match="float32"):
            tuneclient.tune_request(bus, ADAPTER, "set", "k_i", 1e300)
        with pytest.raises(tuneclient.TuneError, match="op"):
            tuneclient.tune_request(bus, ADAPTER, "reset", "k_i")
    finally:
        bus.shutdown()
    assert daemon.seen == [] and daemon.node.tune_requests == 0


def test_timeout() -> None:
    bus = _bus(f"test-tune-nobody-{uuid.uuid4().hex[:8]}")
    try:
        with pytest.raises(tuneclient.TuneTimeoutError, match=r"no answer to get k_i within 0.2 s"):
            tuneclient.tune_request(bus, ADAPTER, "get", "k_i", timeout=0.2)
    finally:
        bus.shutdown()


def test_sequence_numbers_are_matched() -> None:
    """Answers to other requests (other seq, param or wheel) are ignored."""
    ch = f"test-tune-seq-{uuid.uuid4().hex[:8]}"
    peer = _bus(ch)
    stop = threading.Event()
    param = ADAPTER.choices("TUNE_REQUEST", "tune_param")["sigma"]

    def fake() -> None:
        while not stop.is_set():
            m = peer.recv(0.01)
            if m is None or m.arbitration_id != ADAPTER.tune_req.frame_id:
                continue
            req = ADAPTER.from_message(m)
            assert isinstance(req, TuneRequest)
            ok = RESULT["OK"]
            for r in (TuneResponse(ok, req.wheel, req.param, (req.seq + 1) & 0xFF, 1.0),
                      TuneResponse(ok, req.wheel, req.param + 1, req.seq, 2.0),
                      TuneResponse(ok, 5, req.param, req.seq, 3.0),
                      TuneResponse(ok, req.wheel, req.param, req.seq, 42.0)):
                peer.send(ADAPTER.to_message(r))

    th = threading.Thread(target=fake, daemon=True)
    th.start()
    bus = _bus(ch)
    try:
        r = tuneclient.tune_request(bus, ADAPTER, "get", "sigma", wheel=2, timeout=2.0, seq=200)
        assert (r.seq, r.param, r.wheel, r.value) == (200, param, 2, 42.0)
    finally:
        stop.set()
        th.join(2)
        bus.shutdown()
        peer.shutdown()


def test_float32_short_and_sections() -> None:
    import struct

    f32 = struct.unpack("<f", struct.pack("<f", 0.1))[0]
    assert f32 != 0.1 and tuneclient.float32_short(f32) == 0.1
    assert tuneclient.float32_short(4.0) == 4.0 and tuneclient.float32_short(-0.7) == -0.7
    assert tuneclient.config_section("alpha_max") == "traction"
    assert tuneclient.config_section("v_ref") == "velocity"
    assert tuneclient.tunable_names(ADAPTER)[:2] == ["k_i", "k_d"]
    for name in ("release", "restick_alpha", "hold_time", "k_slow", "slow_band", "gov_v_ref",
                 "gov_kp", "gov_ki"):
        assert tuneclient.config_section(name) == "traction"
    assert tuneclient.tunable_names(ADAPTER)[12:] == [
        "release", "restick_alpha", "hold_time", "k_slow", "slow_band", "gov_v_ref", "gov_kp",
        "gov_ki"]


def test_governed_parameters_get_and_set(daemon: Daemon) -> None:
    """The governed variant's parameters, with the dataclass's validation."""
    bus = _bus(daemon.channel)
    try:
        r = tuneclient.tune_request(bus, ADAPTER, "get", "release", timeout=2.0)
        assert r.result == RESULT["OK"] and r.value == pytest.approx(0.7)
        r = tuneclient.tune_request(bus, ADAPTER, "set", "release", 0.5, timeout=2.0)
        assert r.result == RESULT["OK"] and r.value == 0.5
        assert _traction(daemon.node, 2).release == 0.5 and _traction(daemon.node, 3).release == 0.5
        for name, value in (("restick_alpha", -1.5), ("hold_time", 0.5), ("k_slow", 0.75),
                            ("slow_band", 0.625), ("gov_kp", 2.5), ("gov_ki", 6.0)):
            r = tuneclient.tune_request(bus, ADAPTER, "set", name, value, wheel=2, timeout=2.0)
            assert r.result == RESULT["OK"] and r.value == value, name
            assert getattr(_traction(daemon.node, 2), name) == value
            assert getattr(_traction(daemon.node, 3), name) != value  # only wheel 2
        # gov_v_ref is TractionParams.v_ref; v_ref stays the PID's
        r = tuneclient.tune_request(bus, ADAPTER, "set", "gov_v_ref", 0.08, timeout=2.0)
        assert r.result == RESULT["OK"] and r.value == pytest.approx(0.08)
        assert _traction(daemon.node, 2).v_ref == pytest.approx(0.08)
        pid = next(s for s in daemon.node.setups() if s.node == 1).pid
        assert pid.v_ref == pytest.approx(0.06)
        r = tuneclient.tune_request(bus, ADAPTER, "get", "gov_v_ref", wheel=1, timeout=2.0)
        assert tuneclient.result_name(ADAPTER, r.result) == "NOT_APPLICABLE"
        # bounds are the dataclass's: release and slow_band in (0, 1], hold_time > 0, gains >= 0
        before = daemon.node.setups()
        for name, bad in (("release", 1.5), ("release", 0.0), ("slow_band", -0.1),
                          ("hold_time", 0.0), ("k_slow", -1.0), ("gov_kp", -0.1),
                          ("gov_ki", -1.0)):
            r = tuneclient.tune_request(bus, ADAPTER, "set", name, bad, timeout=2.0)
            assert tuneclient.result_name(ADAPTER, r.result) == "INVALID_VALUE", (name, bad)
        assert daemon.node.setups() == before
    finally:
        bus.shutdown()


# ------------------------------------------------------------------------------ CLI


def _run(*args: str) -> object:
    return CliRunner().invoke(root, list(args))


def test_cli_get_set_and_refusal(daemon: Daemon) -> None:
    bus = ["-i", "virtual", "-c", daemon.channel, "--timeout", "2"]
    r = _run("tune", "get", "alpha_max", *bus)
    assert r.exit_code == 0, r.output
    assert r.stdout.strip() == "alpha_max = 1 (all wheels)"
    r = _run("tune", "set", "alpha_min", "-0.8", *bus)  # a negative VALUE is not an option
    assert r.exit_code == 0, r.output
    assert "alpha_min = -0.8 (all wheels, accepted)" in r.stdout
    assert _traction(daemon.node, 2).alpha_min == pytest.approx(-0.8)
    r = _run("tune", "set", "alpha_max", "-2", "--wheel", "2", *bus)
    assert r.exit_code == 1
    assert "refused: INVALID_VALUE; alpha_max still 1 (wheel 2)" in r.output
    assert _traction(daemon.node, 2).alpha_max == 1.0
    r = _run("tune", "get", "kp", "--wheel", "3", *bus)
    assert r.exit_code == 1 and "refused: NOT_APPLICABLE" in r.output


def test_cli_timeout_unknown_name_bad_value_bad_wheel() -> None:
    ch = ["-i", "virtual", "-c", f"test-tune-cli-{uuid.uuid4().hex[:8]}"]
    r = _run("tune", "get", "k_i", *ch, "--timeout", "0.2")
    assert r.exit_code == 1 and "no answer to get k_i within 0.2 s" in r.output
    assert len(r.output.strip().splitlines()) == 1
    r = _run("tune", "set", "k_x", "1", *ch)
    assert r.exit_code == 2 and "unknown parameter 'k_x'; valid: k_i, k_d, alpha_max" in r.output
    r = _run("tune", "set", "k_i", "fast", *ch)
    assert r.exit_code == 2 and "'fast' is not a valid float" in r.output
    r = _run("tune", "set", "k_i", "nan", *ch)
    assert r.exit_code == 2 and "finite" in r.output
    r = _run("tune", "get", "k_i", "--wheel", "9", *ch)
    assert r.exit_code == 2 and "must be 0 (all) or one of 1, 2, 3, 4, 5, 6" in r.output


CONFIG = """\
# robot config used by the tune --save test
[traction]
k_i = 4.0  # torque increase slope [Nm/s]
alpha_max = 1.0

[velocity]
kp = 3.0
"""


def test_cli_set_save_writes_config(daemon: Daemon, tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(CONFIG)
    bus = ["-i", "virtual", "-c", daemon.channel, "--timeout", "2"]
    r = _run("tune", "set", "k_i", "0.1", "--save", str(cfg), *bus)
    assert r.exit_code == 0, r.output
    assert "saved k_i = 0.1 to" in r.stdout and "[traction]" in r.stdout
    text = cfg.read_text()
    assert "k_i = 0.1  # torque increase slope [Nm/s]" in text  # comment kept
    assert text.startswith("# robot config")
    assert load_config(cfg).traction.k_i == 0.1
    r = _run("tune", "set", "v_ref", "0.08", "--save", str(cfg), *bus)
    assert r.exit_code == 0, r.output
    assert load_config(cfg).velocity.v_ref == pytest.approx(0.08)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.toml"]


def test_cli_set_save_governed(daemon: Daemon, tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(CONFIG)
    bus = ["-i", "virtual", "-c", daemon.channel, "--timeout", "2"]
    r = _run("tune", "set", "release", "0.5", "--save", str(cfg), *bus)
    assert r.exit_code == 0, r.output
    assert "release = 0.5 (all wheels, accepted)" in r.stdout
    assert "saved release = 0.5 to" in r.stdout and "[traction]" in r.stdout
    assert load_config(cfg).traction.release == 0.5
    r = _run("tune", "get", "release", *bus)
    assert r.exit_code == 0 and "release = 0.5 (all wheels)" in r.stdout
    r = _run("tune", "set", "gov_v_ref", "0.08", "--save", str(cfg), *bus)
    assert r.exit_code == 0, r.output
    assert "saved v_ref = 0.08" in r.stdout and "[traction]" in r.stdout
    c = load_config(cfg)
    assert c.traction.v_ref == pytest.approx(0.08) and c.velocity.v_ref == pytest.approx(0.06)
    text = cfg.read_text()
    assert "k_i = 4.0  # torque increase slope [Nm/s]" in text  # comment kept
    r = _run("tune", "set", "slow_band", "1.5", "--save", str(cfg), *bus)
    # refused before it is sent: the bound (core/limits.py) is checked by the CLI too
    assert r.exit_code == 2 and "must be in (0, 1], got 1.5" in r.output
    assert load_config(cfg).traction.slow_band == c.traction.slow_band


def test_cli_save_refusals_change_nothing(daemon: Daemon, tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(CONFIG)
    bus = ["-i", "virtual", "-c", daemon.channel, "--timeout", "2"]
    r = _run("tune", "set", "k_i", "6", "--wheel", "2", "--save", str(cfg), *bus)
    assert r.exit_code == 2 and "--wheel 0" in r.output
    r = _run("tune", "set", "alpha_max", "-3", "--save", str(cfg), *bus)
    assert r.exit_code == 1 and "INVALID_VALUE" in r.output
    r = _run("tune", "set", "k_i", "6", "--save", str(tmp_path / "missing.toml"), *bus)
    assert r.exit_code == 2 and "does not exist" in r.output
    broken = tmp_path / "broken.toml"
    broken.write_text("[traction\n")
    r = _run("tune", "set", "k_i", "6", "--save", str(broken), *bus)
    assert r.exit_code == 1 and "not valid TOML" in r.output
    assert cfg.read_text() == CONFIG
    assert _traction(daemon.node, 2).k_i == 4.0  # nothing was sent in any of these
    assert daemon.node.tune_requests == 1  # only the refused alpha_max reached the daemon
