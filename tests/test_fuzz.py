"""Property-based fuzzing (hypothesis) of every receive path and every parameter entry.

* daemon receive path (``ControllerNode.handle`` + ``finish_tick``): any frame (id, DLC,
  payload, flags, even wrongly typed fields) never raises, and every command sent is
  decodable, finite and within the controller's torque limit;
* emulator receive path (``DriveEmulatorNode.handle``): never raises; the drive never applies
  more than its own torque limit;
* tools (``decode_frames``, ``trace_rows``, ``MonitorModel.feed``): never raise;
* udp_multicast datagrams (any bytes, any msgpack map): never raise;
* tuning (any TUNE_REQUEST bytes) and config (any values in any key): either accepted within
  the bounds or refused with a ConfigError / an error code; nothing else escapes.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import can
import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stickslip_fw.buslog import decode, logio, monitor, record
from stickslip_fw.config import NODES, ConfigError, config_from_dict
from stickslip_fw.core import limits
from stickslip_fw.node import ControllerNode, TuningPolicy, WheelSetup
from stickslip_fw.runtime.bus import _decode_datagram
from stickslip_fw.wire.frames import CanAdapter, Command, Feedback
from stickslip_sim.config import EMULATOR_BOUNDS, build_drives, build_plant, emulator_config_of
from stickslip_sim.drives.native import DriveEmulatorNode

A = CanAdapter()
FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

OUR_IDS = [0x080, *range(0x181, 0x187), *range(0x201, 0x207), *range(0x691, 0x697), 0x6A0,
           0x6A1, 0x6C1, 0x6C0, *range(0x701, 0x707)]


@st.composite
def frames(draw: st.DrawFn) -> can.Message:
    fid = draw(st.one_of(st.sampled_from(OUR_IDS), st.integers(0, 0x7FF),
                         st.integers(0, (1 << 29) - 1)))
    data = draw(st.binary(min_size=0, max_size=64))
    m = can.Message(arbitration_id=fid, data=data, check=False,
                    is_extended_id=draw(st.booleans()) if fid > 0x7FF else draw(
                        st.sampled_from([False, False, False, True])),
                    is_remote_frame=draw(st.sampled_from([False] * 5 + [True])),
                    is_error_frame=draw(st.sampled_from([False] * 5 + [True])),
                    dlc=draw(st.integers(0, 64)))
    m.timestamp = draw(st.floats(allow_nan=True, allow_infinity=True))
    if draw(st.integers(0, 20)) == 0:  # wrongly typed fields, as a broken transport delivers
        m.arbitration_id = draw(st.sampled_from([128.0, float("nan"), "0x80", None, -1]))
    return m


def _feedback_for(counter: int) -> st.SearchStrategy[can.Message]:
    """Well-formed feedback for the current SYNC with arbitrary counts, times and status."""
    return st.builds(
        lambda n, c, t, s: A.to_message(Feedback(n, c, t, s, counter)),
        st.integers(1, 6), st.integers(-2**31, 2**31 - 1), st.integers(0, 2**20 - 1),
        st.integers(0, 15))


def _check_out(out: list[can.Message], tau_max: float) -> None:
    for m in out:
        if 0x201 <= m.arbitration_id <= 0x206:
            c = A.from_message(m)
            assert isinstance(c, Command)
            assert math.isfinite(c.torque) and abs(c.torque) <= tau_max + 1e-9
        else:
            A.from_message(m)  # every frame we send decodes


@FAST
@given(st.lists(frames(), max_size=40), st.data())
def test_daemon_receive_path_never_raises_and_never_sends_a_bad_command(
        junk: list[can.Message], data: st.DataObject) -> None:
    node = ControllerNode([WheelSetup(n, "velocity" if n in (1, 4) else "traction")
                           for n in range(1, 7)], A,
                          tuning=TuningPolicy(enabled=True, rate=100.0, burst=100))
    for _ in range(3):
        node.start_tick()
        good = data.draw(st.lists(_feedback_for(node.counter), max_size=8))
        for m in [*junk, *good]:
            for r in node.handle(m):
                A.from_message(r)
        _check_out(node.finish_tick(), 10.0)
    assert node.rejected["internal"] == 0


@FAST
@given(st.lists(frames(), max_size=40), st.lists(
    st.tuples(st.integers(1, 6), st.floats(allow_nan=True, allow_infinity=True,
                                           width=32), st.booleans(), st.integers(0, 7)),
    max_size=12))
def test_emulator_receive_path_never_raises_and_keeps_its_torque_limit(
        junk: list[can.Message], cmds: list[tuple[int, float, bool, int]]) -> None:
    e = emulator_config_of(config_from_dict({}))
    plant = build_plant(e, NODES)
    drives = build_drives(e, NODES)
    emu = DriveEmulatorNode(plant, drives, A)
    t = 0.0
    for m in junk:
        emu.handle(m, t)
    for n, tq, en, mode in cmds:
        raw = int(max(min(tq, 32.767), -32.768) * 1000) if math.isfinite(tq) else 0
        m = can.Message(arbitration_id=0x200 + n, is_extended_id=False, check=False,
                        data=struct.pack("<hBB", raw, int(en) | (mode << 1), 0))
        emu.handle(m, t)
        emu.on_sync(0, t)
        emu.advance(0.01)
        t += 0.01
    for n, d in drives.items():
        assert abs(d.applied.torque) <= 32.768
        assert math.isfinite(plant.omega(n)) and math.isfinite(plant.theta(n))


@FAST
@given(st.lists(frames(), max_size=60))
def test_tools_decode_and_monitor_never_raise(msgs: list[can.Message]) -> None:
    stats = decode.DecodeStats()
    list(decode.decode_frames(msgs, A.codec, stats))
    list(decode.trace_rows(msgs, A, decode.DecodeStats()))
    model = monitor.MonitorModel(A)
    for k, m in enumerate(msgs):
        model.feed(m, float(k))
    model.render(float(len(msgs)))


@FAST
@given(st.one_of(st.binary(max_size=200),
                 st.dictionaries(st.sampled_from(["timestamp", "arbitration_id", "data", "dlc",
                                                  "is_extended_id", "is_error_frame",
                                                  "is_remote_frame", "channel", "is_fd",
                                                  "bogus"]),
                                 st.one_of(st.integers(-2**40, 2**40), st.floats(),
                                           st.text(max_size=5), st.binary(max_size=70),
                                           st.booleans(), st.none(),
                                           st.lists(st.integers(0, 300), max_size=5)))
                 .map(lambda d: msgpack.packb(d, use_bin_type=True))))
def test_udp_datagrams_never_raise(datagram: bytes) -> None:
    m = _decode_datagram(datagram, 1.0)
    if m is not None:
        assert type(m.arbitration_id) is int and isinstance(m.data, bytes | bytearray)


@FAST
@given(st.binary(min_size=0, max_size=12))
def test_tuning_requests_never_raise_and_keep_params_in_bounds(payload: bytes) -> None:
    node = ControllerNode([WheelSetup(1, "velocity"), WheelSetup(2, "traction")], A,
                          tuning=TuningPolicy(enabled=True, rate=100.0, burst=100))
    node.start_tick()
    m = can.Message(arbitration_id=A.tune_req.frame_id, data=payload, is_extended_id=False,
                    check=False)
    for r in node.handle(m):
        A.from_message(r)
    for s in node.setups():
        for name, b in limits.TRACTION.items():
            b.check(name, getattr(s.traction, name))
        for name, b in limits.PID.items():
            b.check(name, getattr(s.pid, name))
    assert node.rejected["internal"] == 0


_VALUES = st.one_of(st.integers(-10**20, 10**20), st.floats(), st.text(max_size=8),
                    st.booleans(), st.lists(st.integers(-3, 200), max_size=3),
                    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))
_KEYS = {
    "loop": ["period", "collect_deadline", "stale_limit", "safe_action", "spin_us", "trace"],
    "traction": ["k_i", "k_d", "alpha_max", "alpha_min", "sigma", "tau_v", "tau_max",
                 "tau_min", "direction", "switch"],
    "velocity": ["kp", "ki", "kd", "v_ref", "radius", "tau_max"],
    "emulator": ["J", "command_timeout", "plant_dt", "torque_limit", "v_k", "N_amplitude"],
    "tuning": ["enabled", "rate", "burst"], "integrity": ["foreign_controller", "drive_state"],
    "rt": ["priority", "cpus", "mlockall"], "wheels": ["1", "7", "x"],
    "bus": ["interface", "channel"], "bogus": ["x"],
}


@FAST
@given(st.dictionaries(st.sampled_from(sorted(_KEYS)), st.data(), max_size=4), st.data())
def test_config_values_are_accepted_within_bounds_or_refused(sections: dict[str, Any],
                                                             data: st.DataObject) -> None:
    doc = {sec: data.draw(st.dictionaries(st.sampled_from(_KEYS[sec]), _VALUES, max_size=4))
           for sec in sections}
    try:
        cfg = config_from_dict(doc)
        emulator_config_of(cfg)  # [emulator] is the simulator's to validate
    except ConfigError as exc:
        assert "\n" not in str(exc)
        return
    for name, b in limits.TRACTION.items():
        b.check(name, getattr(cfg.traction, name))
    for name, b in limits.LOOP.items():
        b.check(name, getattr(cfg.loop, name))
    for name, value in cfg.emulator.items():  # every accepted [emulator] value is in bounds
        b = EMULATOR_BOUNDS.get(name)
        if b is not None:
            b.check(name, value)


@pytest.mark.parametrize("text", ["\ufeff", "[loop\n", "a = [[[[[[", "[traction]\nk_i = nan\n",
                                  "[traction]\nk_i = inf\n", "[loop]\nperiod = 1e400\n"])
def test_config_text_oddities(tmp_path: Any, text: str) -> None:
    from stickslip_fw.config import load_config

    p = tmp_path / "c.toml"
    p.write_text(text, encoding="utf-8")
    try:
        load_config(p)
    except ConfigError as exc:
        assert "\n" not in str(exc)


@FAST
@given(st.text(max_size=300))
def test_config_text_never_raises_anything_but_config_error(text: str) -> None:
    import os
    import tempfile

    from stickslip_fw.config import load_config

    fd, name = tempfile.mkstemp(suffix=".toml")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", errors="surrogatepass") as f:
            f.write(text)
        try:
            load_config(name)
        except ConfigError as exc:
            assert "\n" not in str(exc)
    except UnicodeEncodeError:
        pass
    finally:
        os.unlink(name)


@st.composite
def valid_frames(draw: st.DrawFn) -> can.Message:
    """Frames as a bus delivers them (the udp bus drops anything else)."""
    ext = draw(st.booleans())
    fid = draw(st.integers(0, (1 << 29) - 1 if ext else 0x7FF))
    fd = draw(st.booleans())
    data = draw(st.binary(max_size=64 if fd else 8))
    err = draw(st.sampled_from([False] * 6 + [True]))
    rtr = (not fd and not err) and draw(st.sampled_from([False] * 6 + [True]))
    return can.Message(timestamp=1000.0 + draw(st.floats(0, 100)), arbitration_id=fid,
                       is_extended_id=ext, is_fd=fd, data=b"" if rtr else data,
                       is_remote_frame=rtr, is_error_frame=err, check=False,
                       dlc=len(data) if not rtr else draw(st.integers(0, 8)),
                       channel=draw(st.sampled_from([None, "vcan0", "239.74.163.2"])))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(valid_frames(), max_size=30), st.sampled_from([".log", ".blf", ".asc", ".csv"]))
def test_log_tool_records_any_frame_and_reads_it_back(msgs: list[can.Message], sfx: str) -> None:
    import tempfile
    import threading
    from pathlib import Path

    class Feed(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="feed")
            self.q = list(msgs)

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            pass

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            return (self.q.pop(0) if self.q else None), False

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"f{sfx}"
        bus = Feed()
        n = record.record(bus, p, threading.Event(), max_frames=len(msgs) or None,
                            duration=None if msgs else 0.05)
        bus.shutdown()
        assert n == len(msgs)
        back = list(logio.iter_log(p))
        assert len(back) == n


CIA402_IDS = [0x000, 0x080, *range(0x081, 0x087), *range(0x181, 0x187), *range(0x201, 0x207),
              *range(0x281, 0x287), *range(0x301, 0x307), *range(0x581, 0x587),
              *range(0x601, 0x607), *range(0x701, 0x707), 0x77F]


@st.composite
def cia402_frames(draw: st.DrawFn) -> can.Message:
    """Frames a faulty or hostile third node sends on the ids of a CiA 402 bus (NMT, SYNC,
    EMCY, PDOs, SDO, heartbeats), any payload."""
    fid = draw(st.one_of(st.sampled_from(CIA402_IDS), st.integers(0, 0x7FF)))
    return can.Message(arbitration_id=fid, data=draw(st.binary(min_size=0, max_size=8)),
                       is_extended_id=False, check=False)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.lists(cia402_frames(), max_size=12), min_size=1, max_size=6))
def test_cia402_hostile_third_node_never_raises_and_no_drive_exceeds_its_limit(
        bursts: list[list[can.Message]]) -> None:
    """The hostile-bus check on the cia402 profile: a third node on the lockstep bus sends
    bursts of frames between ticks; the daemon's node never raises (no ``internal``
    rejection), and no drive ever applies more than the configured limit (``[drives]
    max_torque`` at the wheel, the 0x6072 the boot wrote, plus one per-mille step), whatever
    the commands it took and from whom."""
    from stickslip_fw.config import DrivesConfig, default_config, wheel_setups
    from stickslip_fw.profiles.cia402 import default_torque_scale
    from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario

    cfg = default_config()
    dc = DrivesConfig(profile="cia402")
    setups = wheel_setups(cfg)
    runner = LockstepRunner(setups, WheelScenario().wheels([s.node for s in setups]),
                            period=cfg.loop.period, profile="cia402", drives_cfg=dc)
    rogue = runner.channel.bus()
    limit = dc.max_torque + default_torque_scale(dc).to_wheel(1) + 1e-9
    try:
        for burst in [[], *bursts, []]:
            for m in burst:
                rogue.send(m)
            runner.tick()
            rogue.drain()
            for n, d in runner.drives.items():
                assert abs(d.applied.torque) <= limit, (n, d.applied.torque)
        assert runner.node.rejected["internal"] == 0
    finally:
        rogue.shutdown()
        runner.close()
