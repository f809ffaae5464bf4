"""Regression tests for issue 8 (reliability and security): one test (or more) per defect,
feeding the original input, plus the guarantees built around them.

Numbering follows the issue's list:
 1 hostile TUNE_REQUEST wheel byte      8 udp_multicast junk datagrams, float ids
 2 unbounded tau_max / tau_v            9 second SYNC source, drives answering every SYNC
 3 feedback for a future SYNC           10 tune --save: symlink, owner, concurrency
 4 foreign commands, drive status bits  11 corrupt/truncated BLF, overwrite, symlinks, drops
 5 tuning rate limit                    12 PID torque jump after a stall
 6 ENOSPC under the trace               13 soak watchdog HOLD episodes (see test_soak.py)
 7 config plausibility and odd files
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import socket
import stat
import struct
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import can
import msgpack
import pytest
from click.testing import CliRunner
from repro import same_machine
from stickslip_cli.main import cli
from stickslip_fw.buslog import monitor, record, tuneclient
from stickslip_fw.config import (
    ConfigError,
    config_from_dict,
    load_config,
    save_tuning,
)
from stickslip_fw.core.limits import TORQUE_ENCODABLE
from stickslip_fw.core.params import ParameterError, PIDParams, TractionParams
from stickslip_fw.node import ControllerNode, IntegrityPolicy, TuningPolicy, WheelSetup
from stickslip_fw.runtime.bus import EchoFilteringUdpMulticastBus
from stickslip_fw.wire.frames import (
    MODE_HOLD,
    CanAdapter,
    Command,
    CtrlRejects,
    Feedback,
    Sync,
    TuneResponse,
)
from stickslip_sim.harness.faults import matrix as faults
from stickslip_sim.harness.faults.world import Foreign
from stickslip_sim.harness.realtime import RealtimeEmulator

A = CanAdapter()
RES = A.choices("TUNE_RESPONSE", "tune_result")
PID_OF = A.choices("TUNE_REQUEST", "tune_param")
ROOT = Path(__file__).resolve().parents[1]


def tune_msg(op: int, wheel: int, name: str, value: float, seq: int = 9) -> can.Message:
    # raw bytes: a hostile sender is not bound by the DBC's [0|6] range of tune_wheel
    return can.Message(arbitration_id=A.tune_req.frame_id, is_extended_id=False,
                       data=struct.pack("<BBBBf", op, wheel, PID_OF[name], seq, value))


def node(**kw: Any) -> ControllerNode:
    return ControllerNode([WheelSetup(n) for n in range(1, 7)], A, **kw)


def fb(n: int, count: int, t_us: int, sync: int, status: int = 1, ts: float = 0.0) -> can.Message:
    m = A.to_message(Feedback(n, count, t_us, status, sync))
    m.timestamp = ts
    return m


# ----------------------------------------------------------------------------------- 1


def test_1_tune_request_with_wheel_byte_above_6_is_answered_not_fatal() -> None:
    nd = node(tuning=TuningPolicy(enabled=True))
    nd.start_tick()
    for op in (0, 1):
        replies = nd.handle(tune_msg(op, 200, "k_i", 5.0))
        assert len(replies) == 1
        r = A.from_message(replies[0])  # encodable: the wheel is answered as 0
        assert isinstance(r, TuneResponse) and r.result == RES["BAD_WHEEL"] and r.wheel == 0
    assert nd.finish_tick()  # the tick goes on
    assert nd.rejected["internal"] == 0


def test_1_daemon_survives_hostile_tune_requests() -> None:
    r = faults._sim(0.5, cfg={"tuning": {"enabled": True}},
               setup=lambda w: w.foreign.append(Foreign("tune_get_bad_wheel", 500, 0.1, 0.4)))
    assert r.summary["ticks"] == 50 and r.summary["rejected"]["internal"] == 0
    assert r.summary["tune_requests"] > 0


# ----------------------------------------------------------------------------------- 2


@pytest.mark.parametrize("field", ["tau_max", "tau_v"])
def test_2_torque_parameters_are_bounded_by_what_drive_command_encodes(field: str) -> None:
    with pytest.raises(ParameterError, match=r"32\.767"):
        TractionParams(**{field: 100.0})
    with pytest.raises(ParameterError, match=r"32\.767"):
        PIDParams(tau_max=33.0)
    TractionParams(tau_max=TORQUE_ENCODABLE)  # the bound itself is fine
    # ...and the DBC can encode it
    A.command_message(1, TORQUE_ENCODABLE, True, 0, 0)


def test_2_tuning_config_cli_and_save_all_refuse_tau_max_100(tmp_path: Path) -> None:
    nd = node(tuning=TuningPolicy(enabled=True))
    nd.start_tick()
    r = A.from_message(nd.handle(tune_msg(1, 0, "tau_max", 100.0))[0])
    assert r.result == RES["INVALID_VALUE"]
    assert all(s.traction.tau_max == 10.0 for s in nd.setups())
    with pytest.raises(ConfigError, match=r"\[traction\] tau_max: .*32.767"):
        config_from_dict({"traction": {"tau_max": 100.0}})
    with pytest.raises(ConfigError, match=r"tau_v"):
        config_from_dict({"traction": {"tau_v": 1e6}})
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[traction]\nk_i = 4.0\n")
    with pytest.raises(ConfigError, match="tau_max"):
        save_tuning(cfg, "traction", {"tau_max": 100.0})
    assert cfg.read_text() == "[traction]\nk_i = 4.0\n"
    res = CliRunner().invoke(cli, ["tune", "set", "tau_max", "100", "-i", "virtual", "-c",
                                   "rel-nobody", "--timeout", "0.1"])
    assert res.exit_code != 0 and "32.767" in res.output  # refused before anything is sent


# ----------------------------------------------------------------------------------- 3


def test_3_feedback_for_a_future_sync_is_rejected() -> None:
    nd = node()
    nd.start_tick()  # SYNC 0
    for n in range(1, 7):
        nd.handle(fb(n, 10**6, 1000, sync=1))  # answers for SYNC 1, sent ahead of it
    assert nd.rejected["early_feedback"] == 6
    assert nd.missing_feedback() == 6  # they fill nothing
    nd.finish_tick()
    nd.start_tick()  # SYNC 1: the slots are empty, the real answers are taken
    for n in range(1, 7):
        nd.handle(fb(n, 0, 10_000, sync=1))
    assert nd.missing_feedback() == 0


def test_3_feedback_received_before_the_sync_was_sent_is_early() -> None:
    nd = node()
    nd.start_tick(not_before=100.0)
    nd.handle(fb(1, 0, 0, sync=0, ts=99.99))  # right counter, but older than the SYNC
    assert nd.rejected["early_feedback"] == 1 and nd.missing_feedback() == 6
    nd.handle(fb(1, 0, 0, sync=0, ts=100.001))
    assert nd.missing_feedback() == 5


def test_3_daemon_cannot_be_taken_over_by_pre_sent_feedback() -> None:
    """Another node sends feedback for the *next* SYNC counter between two SYNCs."""
    def setup(w: Any) -> None:
        orig = w._medium

        def medium(m: can.Message, sender: str) -> None:
            orig(m, sender)
            if sender == "daemon" and m.arbitration_id == A.sync.frame_id:
                nxt = (m.data[0] + 1) & 0xFF
                for n in range(1, 7):  # 3 ms later: wildly wrong counts for the next SYNC
                    w._to_daemon(A.to_message(Feedback(n, 123_456_789, 0, 1, nxt)), "foreign",
                                 3_000_000)
        w._medium = medium

    r = faults._sim(1.0, setup=setup)
    s = r.summary
    assert s["rejected"]["early_feedback"] >= 6 * 90
    assert sum(s["stale_ticks"].values()) == 0  # the real answers were used every tick
    assert faults._figures(r, 0.0, 1.0)["max_abs_torque"] <= 10.0


def test_3_two_different_answers_in_one_tick_are_both_distrusted() -> None:
    nd = node()
    nd.start_tick()
    nd.handle(fb(2, 100, 10, sync=0))
    nd.handle(fb(2, 999, 10, sync=0))  # a second, different answer
    assert nd.rejected["duplicate_feedback"] == 1
    nd.handle(fb(2, 999, 10, sync=0))
    out = nd.finish_tick()
    assert nd.records()[1].stale  # wheel 2 held its last command this tick
    assert len(out) >= 13


# ----------------------------------------------------------------------------------- 4


def test_4_foreign_drive_command_and_sync_are_detected_and_can_safe_stop() -> None:
    nd = node(integrity=IntegrityPolicy(foreign_controller="safe_stop"))
    nd.start_tick()
    nd.handle(A.to_message(Command(3, 20.0, True, 0, 0)))
    nd.handle(A.to_message(Sync(7)))
    assert nd.rejected["foreign_command"] == 1 and nd.rejected["foreign_sync"] == 1
    out = nd.finish_tick()
    cmds = [A.from_message(m) for m in out if 0x201 <= m.arbitration_id <= 0x206]
    assert all(c.mode == MODE_HOLD and c.torque == 0.0 for c in cmds)
    rej = next(A.from_message(m) for m in out if m.arbitration_id == A.rejects.frame_id)
    assert isinstance(rej, CtrlRejects) and rej.foreign == 2 and rej.foreign_seen \
        and rej.safe_stop


def test_4_drive_status_bits_are_read_every_tick() -> None:
    def setup(w: Any) -> None:
        w.foreign.append(Foreign("sync", 0.001, 99, 100))  # nothing; use a hook below
        orig = w._medium

        def medium(m: can.Message, sender: str) -> None:
            if w.t >= 0.5 and not w.drives[4].fault:
                w.drives[4].inject_fault()  # drive 4 faults (zero torque, status bit 1)
            orig(m, sender)
        w._medium = medium

    r = faults._sim(1.0, setup=setup)
    mism = r.summary["drive_mismatch_ticks"]
    assert mism["4"] >= 45 and all(mism[str(n)] == 0 for n in (1, 2, 3, 5, 6))
    r2 = faults._sim(1.0, setup=setup, cfg={"integrity": {"drive_state": "safe_stop"}})
    assert r2.summary["safe_stop"] and "drive 4" in r2.summary["safe_stop"]


# ----------------------------------------------------------------------------------- 5


def test_5_a_10_khz_tuning_flood_is_rate_limited_and_the_wheels_stay_controlled() -> None:
    r = faults._sim(1.0, cfg={"tuning": {"enabled": True}},
               setup=lambda w: w.foreign.append(Foreign("tune_set", 10_000.0, 0.1, 0.9)))
    s = r.summary
    assert s["rejected"]["tune_rate_limited"] > 7000
    assert s["tune_requests"] <= 10 + 10 * 1  # burst + rate * duration
    assert sum(s["safe_ticks"].values()) == 0 and sum(s["stale_ticks"].values()) == 0


def test_5_tuning_is_off_unless_enabled_and_the_cli_says_so() -> None:
    nd = node()  # default policy: disabled
    nd.start_tick()
    r = A.from_message(nd.handle(tune_msg(1, 0, "k_i", 5.0))[0])
    assert r.result == RES["DISABLED"] and nd.setups()[0].traction.k_i == 4.0
    assert config_from_dict({}).tuning.enabled is False
    from stickslip_cli.cmd_tune import _refused

    msg = str(_refused(A, "k_i", r).message)
    assert "tuning is disabled" in msg and "enabled = true" in msg


def test_5_accepted_change_is_logged_old_to_new(caplog: pytest.LogCaptureFixture) -> None:
    nd = node(tuning=TuningPolicy(enabled=True))
    nd.start_tick()
    nd.handle(tune_msg(1, 0, "k_i", 5.0))
    assert any("k_i 4.0 -> 5.0" in r.getMessage() for r in caplog.records)


# ----------------------------------------------------------------------------------- 6


def test_6_enospc_under_the_trace_does_not_stop_the_loop(tmp_path: Path) -> None:
    row = next(r for r in faults.rows(tmp_path) if "full disk" in r.name)
    res = row.run(0.6)
    assert res["pass"], res["observed"]


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("unshare"),
                    reason="needs root to mount a tiny tmpfs in a private mount namespace")
def test_6_real_enospc_on_a_full_tmpfs(tmp_path: Path) -> None:
    mnt = tmp_path / "small"
    mnt.mkdir()
    code = textwrap.dedent(f"""
        import json
        from stickslip_sim.harness.faults import matrix as faults
        r = faults._sim(3.0, trace={str(mnt / 'trace.csv')!r})
        s = r.summary
        print(json.dumps({{k: s[k] for k in ("ticks", "trace_errors", "trace_complete",
                                             "trace_rows")}}))
    """)
    script = tmp_path / "enospc.py"
    script.write_text(code)
    r = subprocess.run(["unshare", "-m", "sh", "-c",
                        f"mount -t tmpfs -o size=16k tmpfs {mnt} && exec {sys.executable} "
                        f"{script}"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["ticks"] == 300 and s["trace_errors"] >= 1 and s["trace_complete"] is False


# ----------------------------------------------------------------------------------- 7


@pytest.mark.parametrize(("section", "key", "value"), [
    ("loop", "stale_limit", 1e300), ("loop", "period", 1e-5),
    ("emulator", "command_timeout", 1e300), ("emulator", "torque_limit", 50.0),
    ("tuning", "rate", 1e9),
])
def test_7_implausible_config_values_are_refused(section: str, key: str, value: float) -> None:
    with pytest.raises(ConfigError, match=rf"\[{section}\] {key}: must be in"):
        cfg = config_from_dict({section: {key: value}})
        if section == "emulator":  # the simulator validates its own table (docs/daemon.md)
            from stickslip_sim.config import emulator_config_of

            emulator_config_of(cfg)


def test_7_fifo_dev_zero_deep_nesting_and_bom(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    t = time.monotonic()
    with pytest.raises(ConfigError, match="FIFO"):
        load_config(fifo)
    assert time.monotonic() - t < 1.0  # no hang
    with pytest.raises(ConfigError, match="device"):
        load_config("/dev/zero")
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ConfigError) as ei:
        load_config(deep)
    assert "\n" not in str(ei.value)
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf[loop]\nperiod = 0.02\ncollect_deadline = 0.01\n")
    assert load_config(bom).loop.period == 0.02
    big = tmp_path / "big.toml"
    big.write_text("# x\n" * 400_000)
    with pytest.raises(ConfigError, match="bytes"):
        load_config(big)


def test_7_cli_reports_a_fifo_config_in_one_line(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    r = CliRunner().invoke(cli, ["run", "--config", str(fifo), "--interface", "virtual",
                                 "--duration", "0.1"])
    assert r.exit_code == 1 and "FIFO" in r.output and "Traceback" not in r.output


# ----------------------------------------------------------------------------------- 8


class _FakeMulticast:
    def __init__(self, datagrams: list[bytes]) -> None:
        self.d = list(datagrams)
        self.sent = []

    sent: list[bytes]

    def send(self, data: bytes, timeout: float | None = None) -> None:
        self.sent.append(data)

    def recv(self, timeout: float | None) -> tuple[bytes, Any, float] | None:
        if self.d:
            return self.d.pop(0), None, time.time()
        time.sleep(min(timeout or 0.0, 0.001))
        return None


def _udp_bus(datagrams: list[bytes]) -> EchoFilteringUdpMulticastBus:
    b = EchoFilteringUdpMulticastBus.__new__(EchoFilteringUdpMulticastBus)
    can.BusABC.__init__(b, channel="fake")
    b._multicast = _FakeMulticast(datagrams)  # type: ignore[attr-defined]
    b._fd_enabled, b._own, b._group = True, False, "239.74.163.2"
    b.sender_tag, b.own_echoes, b.bad_datagrams = "me", 0, 0
    b.channel_info = "fake udp"
    return b


def _dgram(**fields: Any) -> bytes:
    base = {"timestamp": 0.0, "arbitration_id": 0x181, "is_extended_id": False,
            "is_remote_frame": False, "is_error_frame": False, "channel": "x", "dlc": 8,
            "data": bytes(8), "is_fd": False, "is_rx": True, "bitrate_switch": False,
            "error_state_indicator": False}
    base.update(fields)
    return msgpack.packb(base, use_bin_type=True)


def test_8_undecodable_and_float_id_datagrams_are_dropped_and_do_not_end_the_wait() -> None:
    junk = [b"\xff\x00garbage", b"", msgpack.packb([1, 2, 3]), msgpack.packb({"bogus": 1}),
            _dgram(arbitration_id=128.0), _dgram(arbitration_id=-5), _dgram(data="text"),
            _dgram(is_error_frame=3)]
    bus = _udp_bus([*junk, _dgram(arbitration_id=0x080, data=b"\x05", dlc=1)])
    m = bus.recv(1.0)  # the junk does not raise and does not end the wait
    assert m is not None and m.arbitration_id == 0x080 and bus.bad_datagrams == len(junk)
    can.BusABC.shutdown(bus)


def test_8_a_float_arbitration_id_does_not_crash_the_node() -> None:
    nd = node()
    nd.start_tick()
    for fid in (128.0, 0x181 * 1.0, float("nan")):
        m = can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False, check=False)
        m.arbitration_id = fid  # type: ignore[assignment]
        assert nd.handle(m) == []
    assert nd.rejected["malformed"] == 3 and nd.finish_tick()


class _FlakyBus(can.BusABC):
    """Raises CanOperationError on the first ``n`` receives, then delivers ``then``."""

    def __init__(self, n: int, then: list[can.Message]) -> None:
        super().__init__(channel="flaky")
        self.n, self.then, self.calls = n, list(then), 0
        self.channel_info = "flaky"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self.calls += 1
        if self.calls <= self.n:
            raise can.CanOperationError("could not unpack received message")
        if self.then:
            return self.then.pop(0), False
        time.sleep(min(timeout or 0.0, 0.01))
        return None, False


def test_8_emulator_does_not_sleep_per_bad_datagram(monkeypatch: pytest.MonkeyPatch) -> None:
    junk = [b"\xc1junk"] * 1000  # 1000 undecodable datagrams, then one SYNC
    bus = _udp_bus([*junk, _dgram(arbitration_id=0x080, data=b"\x00", dlc=1)])
    emu = RealtimeEmulator(config_from_dict({}), bus)
    sleeps: list[float] = []
    real_sleep = time.sleep

    def counted(dt: float) -> None:
        if bus._multicast.d:  # type: ignore[attr-defined]  # (not the fake's idle waits)
            sleeps.append(dt)
        real_sleep(dt)

    monkeypatch.setattr(time, "sleep", counted)  # counted, not timed: the host's load
    s = emu.run(0.3)
    assert bus.bad_datagrams == 1000 and s["recv_errors"] == 0
    assert s["syncs_answered"] == 1 and len(bus._multicast.sent) >= 6  # type: ignore[attr-defined]
    assert sleeps == []  # while bad datagrams wait: not one sleep per datagram (1000)
    can.BusABC.shutdown(bus)


def test_8_log_monitor_and_tune_survive_receive_errors(tmp_path: Path) -> None:
    msgs = [can.Message(arbitration_id=0x100 + k, data=b"\x01", is_extended_id=False)
            for k in range(5)]
    st: dict[str, Any] = {}
    n = record.record(_FlakyBus(3, msgs), tmp_path / "a.log", threading.Event(), duration=0.3,
                        stats=st)
    assert n == 5 and st["recv_errors"] == 3
    model = monitor.MonitorModel(A)
    monitor.run_monitor(_FlakyBus(3, msgs), model, lambda s: None, duration=0.2, once=True)
    assert model.recv_errors == 3 and model.frames == 5
    with pytest.raises(tuneclient.TuneTimeoutError):
        tuneclient.tune_request(_FlakyBus(3, []), A, "get", "k_i", timeout=0.2)


# ----------------------------------------------------------------------------------- 9


def test_9_second_sync_source_is_detected_and_drives_do_not_amplify() -> None:
    r = faults._sim(1.0, setup=lambda w: w.foreign.append(Foreign("sync", 1000.0, 0.2, 0.8)))
    s = r.summary
    assert s["rejected"]["foreign_sync"] >= 500 and s["foreign_controller_frames"] >= 500
    assert r.world.syncs_ignored > 300


def test_9_rt_emulator_ignores_syncs_sooner_than_a_quarter_period() -> None:
    msgs = [A.to_message(Sync(k & 0xFF)) for k in range(40)]

    now = [0]  # [ns] the emulator's clock, moved by the bus: no host timing in the test

    class Paced(_FlakyBus):
        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            if self.then:
                now[0] += 1_000_000  # a 1 kHz SYNC flood
                return self.then.pop(0), False
            now[0] += round(min(timeout or 0.0, 0.01) * 1e9) + 1
            return None, False

    bus = Paced(0, msgs)
    sent: list[can.Message] = []
    bus.send = lambda m, timeout=None: sent.append(m)  # type: ignore[method-assign]
    emu = RealtimeEmulator(config_from_dict({}), bus, clock=lambda: now[0])
    s = emu.run(0.3)
    fbk = [m for m in sent if 0x181 <= m.arbitration_id <= 0x186]
    # a SYNC 1 ms after the one answered is ignored (sooner than 2.5 ms), then answered:
    # one in three (SYNCs 0, 3, 6, ...)
    assert s["syncs_answered"] + s["syncs_ignored"] == 40
    assert s["syncs_ignored"] >= 25 and len(fbk) == 6 * s["syncs_answered"]  # not 6 x 40


# ----------------------------------------------------------------------------------- 10


def test_10_save_keeps_the_symlink_owner_and_mode(tmp_path: Path) -> None:
    real = tmp_path / "real.toml"
    real.write_text("# my comment\n[traction]\nk_i = 4.0\n")
    os.chmod(real, 0o640)
    if os.geteuid() == 0:
        os.chown(real, 1234, 2345)
    link = tmp_path / "robot.toml"
    link.symlink_to(real.name)
    save_tuning(link, "traction", {"k_i": 5.0})
    assert link.is_symlink() and os.readlink(link) == real.name
    st = os.stat(real)
    assert "k_i = 5.0" in real.read_text() and "# my comment" in real.read_text()
    assert stat.S_IMODE(st.st_mode) == 0o640
    if os.geteuid() == 0:
        assert (st.st_uid, st.st_gid) == (1234, 2345)


def test_10_concurrent_saves_lose_no_update(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[traction]\nk_i = 4.0\nk_d = 4.0\n[velocity]\nkp = 3.0\n")
    code = textwrap.dedent("""
        import sys
        from stickslip_fw.config import save_tuning
        path, sec, key = sys.argv[1:4]
        for k in range(15):
            save_tuning(path, sec, {key: 1.0 + k})
    """)
    procs = [subprocess.Popen([sys.executable, "-c", code, str(cfg), sec, key])
             for sec, key in (("traction", "k_i"), ("traction", "k_d"), ("velocity", "kp"))]
    assert all(p.wait(60) == 0 for p in procs)
    c = load_config(cfg)
    assert (c.traction.k_i, c.traction.k_d, c.velocity.kp) == (15.0, 15.0, 15.0)


# ----------------------------------------------------------------------------------- 11


def _blf(path: Path, n: int = 50) -> None:
    with can.BLFWriter(str(path)) as w:
        for k in range(n):
            w.on_message_received(A.to_message(Sync(k & 0xFF), timestamp=1.0 + k * 0.01))


def test_11_corrupt_blf_is_one_line_not_a_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.blf"
    bad.write_bytes(b"LOGG" + os.urandom(300))
    r = CliRunner().invoke(cli, ["decode", str(bad)])
    assert r.exit_code == 1 and "Traceback" not in r.output and "bad.blf" in r.output
    bad.write_bytes(b"garbage" * 10)
    r = CliRunner().invoke(cli, ["decode", str(bad)])
    assert r.exit_code == 1 and "Traceback" not in r.output


def test_11_truncated_blf_warns_and_exits_non_zero(tmp_path: Path) -> None:
    full = tmp_path / "full.blf"
    _blf(full, 2000)
    cut = tmp_path / "cut.blf"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size * 2 // 3])
    r = CliRunner().invoke(cli, ["decode", str(cut), "--out", str(tmp_path / "o.csv")])
    assert r.exit_code == 1 and "truncated" in r.output
    assert (tmp_path / "o.csv").exists()  # what could be read is kept
    r = CliRunner().invoke(cli, ["decode", str(full), "--out", str(tmp_path / "p.csv")])
    assert r.exit_code == 0, r.output


def test_11_outputs_refuse_to_overwrite_and_symlinks(tmp_path: Path) -> None:
    exists = tmp_path / "stats.json"
    exists.write_text("keep me")
    target = tmp_path / "elsewhere.csv"
    target.write_text("keep me too")
    link = tmp_path / "trace.csv"
    link.symlink_to(target)
    base = ["run", "--interface", "virtual", "--duration", "0.05", "--no-rt"]
    r = CliRunner().invoke(cli, [*base, "--stats-json", str(exists)])
    assert r.exit_code == 1 and "exists" in r.output and exists.read_text() == "keep me"
    r = CliRunner().invoke(cli, [*base, "--trace", str(link)])
    assert r.exit_code == 1 and "symlink" in r.output and target.read_text() == "keep me too"
    r = CliRunner().invoke(cli, [*base, "--stats-json", str(exists), "--force"])
    assert r.exit_code == 0, r.output
    assert json.loads(exists.read_text())["ticks"] >= 1
    r = CliRunner().invoke(cli, ["log", str(exists.with_suffix(".log")), "-i", "virtual",
                                 "-c", "rel-x", "--duration", "0.05"])
    assert r.exit_code == 0
    r = CliRunner().invoke(cli, ["log", str(exists.with_suffix(".log")), "-i", "virtual",
                                 "-c", "rel-x", "--duration", "0.05"])
    assert r.exit_code == 1 and "exists" in r.output


def test_11_kernel_receive_drops_are_counted() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        inode = os.readlink(f"/proc/self/fd/{rx.fileno()}")[8:-1]
        assert record.udp_drops(inode) == 0
        for _ in range(500):
            tx.sendto(b"x" * 200, rx.getsockname())
        assert (record.udp_drops(inode) or 0) > 0
    finally:
        rx.close()
        tx.close()


# ----------------------------------------------------------------------------------- 12


@pytest.mark.parametrize("stall", [0.2, 2.0])
def test_12_no_pid_torque_jump_after_a_stall(stall: float) -> None:
    r = faults._sim(2.0 + stall, setup=lambda w: w.stalls.append((0.5, stall)))
    s = r.summary
    assert s["gaps"] == 1 and s["skipped"] >= round(stall / 0.01) - 1
    f = faults._figures(r, 0.5, 0.5 + stall)
    # the issue: 4.3 -> 7.8 Nm on resume; now the PID resumes bumplessly from its command
    assert f["max_torque_step_recovery"] <= 0.35, f
    assert f["watchdog_trips"] == 6  # the drives held during the stall, as they must


# ----------------------------------------------------------------------------------- matrix


def test_fault_matrix_all_rows_pass_short(tmp_path: Path) -> None:
    res = faults.run_matrix(tmp_path, 0.6, process_rows=False)
    bad = [(r["fault"], r["observed"]) for r in res if not r["pass"]]
    assert not bad, bad
    assert len(res) >= 36


def test_fault_matrix_covers_every_fault_on_every_path(tmp_path: Path) -> None:
    """Each fault on the feedback, command and SYNC paths."""
    names = [r.name for r in faults.rows(tmp_path)]
    for path in ("feedback:", "commands:", "SYNC:"):
        for kind in ("dropped", "delayed", "duplicated", "reordered", "bit flips", "truncated"):
            assert any(n.startswith(path) and kind in n for n in names), (path, kind)


def test_faults_cli_table_and_json(tmp_path: Path) -> None:
    r = CliRunner().invoke(cli, ["faults", "--only", "baseline", "--no-processes", "--json",
                                 "--scale", "0.6"])
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output)
    assert rows[0]["pass"] and rows[0]["figures"]["watchdog_trips"] == 0
    r = CliRunner().invoke(cli, ["faults", "--only", "SYNC: 20 % dropped", "--no-processes"])
    assert r.exit_code == 0 and "| PASS |" in r.output


def test_fault_bus_is_reproducible() -> None:
    from stickslip_sim.harness.faults.bus import FaultSpec

    spec = FaultSpec(seed=7, direction="both", drop=0.1, duplicate=0.1, reorder=0.1,
                     bitflip=0.02)
    a = faults._sim(0.5, spec=spec).summary
    b = faults._sim(0.5, spec=spec).summary
    keys = ("rejected", "stale_ticks", "frames_sent")
    same_machine({k: a[k] for k in keys}, {k: b[k] for k in keys}, "the fault bus repeated")
    assert struct is not None and errno is not None


# ----------------------------------------------------------------------------------- processes

_NETNS = pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("unshare"),
                            reason="needs root for a private network namespace")


@pytest.mark.hil
@_NETNS
def test_fault_matrix_process_rows(tmp_path: Path) -> None:
    from stickslip_sim.harness.faults.processes import process_rows

    for row in process_rows(tmp_path):
        res = row.run(0.6)
        assert res["pass"] or res.get("skipped"), (row.name, res["observed"])


# ----------------------------------------------------------------------------------- 13


@pytest.mark.hil
@_NETNS
def test_13_soak_short_no_loss_no_controller_watchdog_trip(tmp_path: Path) -> None:
    """The soak, short: no frame lost, no kernel drop, no drive watchdog trip that the bare
    reference loop does not explain (the issue's HOLD episodes came from the emulator running
    its plants ahead over queued commands after a stall; it now takes them at arrival time)."""
    from hil_env import HostLoad, timing_claim

    out = tmp_path / "soak.json"
    load = HostLoad()
    r = subprocess.run([sys.executable, "-m", "stickslip_cli", "soak", "--duration", "12",
                        "--warmup", "4", "--out", str(out)], capture_output=True, text=True,
                       timeout=180, cwd=ROOT)
    load.stop()
    rep = json.loads(out.read_text()) if out.exists() else None
    assert rep is not None, r.stderr[-2000:]
    assert rep["frames"]["lost"] == 0 and rep["kernel_receive_drops"] == 0
    assert rep["watchdog_trips"]["caused_by_controller"] == 0, rep["watchdog_trips"]
    # the scheduler's contract: every deadline of the 12 s grid is a tick or a counted skip
    # (a loaded shared machine skips a few; that is the machine, the lateness figures say so)
    d = rep["daemon"]
    assert rep["reference_loop"]["ticks"] > 1000
    assert d["ticks"] + d["skipped"] >= 1190, d
    timing_claim(load, "the daemon ran >= 1150 of the 1200 deadlines", d["ticks"] >= 1150, d)
    assert set(rep["rss"]) == {"daemon", "emulator", "logger", "reference"}
    # the rig keeps the emulator and the logger off the daemon's CPU (default --isolate)
    loop_cpus = set(rep["soak"]["daemon_cpus"])
    if loop_cpus and len(os.sched_getaffinity(0) - loop_cpus) > 0:
        for name, cpus in rep["soak"]["cpus_allowed"].items():
            assert cpus and not loop_cpus & set(cpus), (name, cpus, loop_cpus)
    assert r.returncode == 0, r.stderr[-2000:]


def test_13_emulator_takes_queued_commands_at_their_arrival_time() -> None:
    """A stalled emulator must not trip its own watchdog over commands that arrived in time:
    frames queued while it did not run are taken at their receive timestamps."""
    cfg = config_from_dict({})

    class Stalling(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="stall")
            self.q: list[can.Message] = []
            self.t_start = time.time()
            self.k = 0
            self.channel_info = "stall"

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            pass

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            now = time.time()
            # a SYNC + 6 commands every 10 ms, stamped when they "arrived"
            while self.t_start + self.k * 0.01 <= now:
                ts = self.t_start + self.k * 0.01
                for m in [A.to_message(Sync(self.k & 0xFF)),
                          *[A.to_message(Command(n, 1.0, True, 0, self.k & 0xFF))
                            for n in range(1, 7)]]:
                    m.timestamp = ts
                    self.q.append(m)
                self.k += 1
                if self.k == 20:
                    time.sleep(0.12)  # the emulator process is stalled for 120 ms
            if self.q:
                return self.q.pop(0), False
            time.sleep(min(timeout or 0.0, 0.002))
            return None, False

    emu = RealtimeEmulator(cfg, Stalling())
    trips: list[int] = []
    for n, d in emu.drives.items():
        orig = d._check_watchdog

        def check(now: float, d: Any = d, orig: Any = orig, n: int = n) -> None:
            was = d.timed_out
            orig(now)
            if d.timed_out and not was and now > 0.06:  # not the start-up watchdog
                trips.append(n)
        d._check_watchdog = check  # type: ignore[method-assign]
    s = emu.run(0.6)
    assert s["syncs_answered"] >= 30
    assert trips == []


def test_fault_bus_across_processes_via_emulate_faults(tmp_path: Path) -> None:
    """`stickslip emulate --faults SPEC` wraps the emulator's bus (as in the process rig)."""
    from stickslip_sim.harness.faults.bus import FaultSpec

    spec = FaultSpec(seed=3, direction="rx", drop=1.0).to_json()
    out = tmp_path / "emu.json"
    ch = f"rel-emu-{os.getpid()}"
    tx = can.Bus(interface="virtual", channel=ch)

    done = threading.Event()

    def syncs() -> None:  # a SYNC every 10 ms for as long as the emulator runs
        k = 0
        while not done.is_set():
            tx.send(A.to_message(Sync(k & 0xFF)))
            k += 1
            time.sleep(0.01)

    th = threading.Thread(target=syncs)
    th.start()
    try:
        r = CliRunner().invoke(cli, ["emulate", "--interface", "virtual", "--channel", ch,
                                     "--duration", "0.8", "--faults", spec, "--stats-json",
                                     str(out)])
    finally:
        done.set()
        th.join()
        tx.shutdown()
    assert r.exit_code == 0, r.output
    s = json.loads(out.read_text())
    # every SYNC the emulator received was dropped by its fault bus (how many it received
    # while it ran is the host's): none answered
    assert s["faults"]["dropped"] >= 5 and s["syncs_answered"] == 0


def test_drive_enforces_its_own_torque_limit_whatever_the_controller_commands() -> None:
    """The drive's torque_limit (config) and watchdog hold independently."""
    from stickslip_sim.config import build_drives, build_plant, emulator_config_of
    from stickslip_sim.drives.native import DriveEmulatorNode

    # the drives set to 5 Nm (and the controllers' limits with them: refused otherwise)
    e = emulator_config_of(config_from_dict({
        "drives": {"max_torque": 5.0}, "traction": {"tau_max": 5.0},
        "velocity": {"tau_max": 5.0}}))

    def rig() -> tuple[Any, Any, Any]:
        plant = build_plant(e, [1])
        drives = build_drives(e, [1])
        return plant, drives, DriveEmulatorNode(plant, drives, A)

    plant, drives, emu = rig()
    d = drives[1]
    emu.handle(A.to_message(Command(1, 30.0, True, 0, 0)), 0.0)  # a controller bug: 30 Nm
    emu.on_sync(0, 0.0)
    emu.advance(0.01)
    assert d.status() & 8  # torque limited since the last SYNC
    assert d.params.torque_limit == 5.0
    # the wheel accelerates as under 5 Nm, not 30: compare with a drive commanded exactly 5
    ref_plant, _ref_drives, ref_emu = rig()
    ref_emu.handle(A.to_message(Command(1, 5.0, True, 0, 0)), 0.0)
    ref_emu.on_sync(0, 0.0)
    ref_emu.advance(0.01)
    assert abs(plant.omega(1) - ref_plant.omega(1)) < 1e-12
    assert plant.omega(1) > 0.0
    with pytest.raises(ConfigError, match="torque_limit"):
        emulator_config_of(config_from_dict({"emulator": {"torque_limit": 40.0}}))


def test_fault_bus_on_the_daemon_side_via_run_faults(tmp_path: Path) -> None:
    from stickslip_sim.harness.faults.bus import FaultSpec

    out = tmp_path / "run.json"
    spec = FaultSpec(seed=4, direction="tx", drop=0.5).to_json()
    r = CliRunner().invoke(cli, ["run", "--interface", "virtual", "--channel", "rel-run-faults",
                                 "--duration", "0.2", "--no-rt", "--faults", spec,
                                 "--stats-json", str(out)])
    assert r.exit_code == 0, r.output
    s = json.loads(out.read_text())
    # every deadline of the 0.2 s grid is a tick or a counted skip (a loaded host skips)
    assert s["ticks"] + s["skipped"] == 20 and s["faults"]["dropped"] > 50
