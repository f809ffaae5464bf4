"""The libraries behind log, decode, monitor and plot (record, decode, monitor, plotlog).

No terminal needed."""

from __future__ import annotations

import json
import math
import threading
import time
import uuid
from pathlib import Path

import can
import pytest
from stickslip_fw.buslog import decode, logio, monitor, record
from stickslip_fw.node import ControllerNode, WheelSetup
from stickslip_fw.runtime.trace import read_trace
from stickslip_fw.wire.frames import CanAdapter, CtrlStatus, Feedback, Heartbeat, Telemetry
from stickslip_sim.figures import log as plotlog

ADAPTER = CanAdapter()
SUFFIXES = (".log", ".asc", ".blf", ".csv")


def _channel() -> str:
    return f"test-logtools-{uuid.uuid4().hex[:8]}"


def _sample_messages(n: int, t0: float = 1000.0) -> list[can.Message]:
    """A mix of DBC frames (via the adapter), an extended id and an empty frame."""
    out: list[can.Message] = []
    for k in range(n):
        t = t0 + k * 0.001
        kind = k % 5
        if kind == 0:
            m = ADAPTER.to_message(Feedback(1 + k % 6, -123456 + 1000 * k, (k * 997) & 0xFFFFF,
                                            1, k & 0xFF), t)
        elif kind == 1:
            m = ADAPTER.command_message(1 + k % 6, 0.5 + 0.001 * k, True, 0, k & 0xFF, t)
        elif kind == 2:
            m = ADAPTER.telemetry_message(1 + k % 6, 1.25, -0.5, 2.0, 3, 0,
                                          (False, False, k % 2 == 0, False, False), k & 0xFF, t)
        elif kind == 3:
            m = can.Message(timestamp=t, arbitration_id=0x1ABCDE0 + k, is_extended_id=True,
                            data=bytes([k & 0xFF, 1, 2]))
        else:
            m = can.Message(timestamp=t, arbitration_id=0x7F0, is_extended_id=False, data=b"")
        out.append(m)
    return out


def _key(m: can.Message) -> tuple[int, bool, bytes, int]:
    return (m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc)


# ------------------------------------------------------------------------------ recorder


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_record_round_trip_loses_no_frame(tmp_path: Path, suffix: str) -> None:
    ch = _channel()
    path = tmp_path / f"bus{suffix}"
    rx = can.Bus(interface="virtual", channel=ch)
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    sent = _sample_messages(400)
    stop = threading.Event()
    result: dict[str, int] = {}
    th = threading.Thread(target=lambda: result.update(n=record.record(rx, path, stop)))
    try:
        th.start()
        for m in sent:
            tx.send(m)
        stop.set()  # senders done: the recorder drains what is queued
        th.join(10)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert not th.is_alive()
    assert result["n"] == len(sent)
    back = list(can.LogReader(path))
    assert [_key(m) for m in back] == [_key(m) for m in sent]
    rel_back = [m.timestamp - back[0].timestamp for m in back]
    rel_sent = [m.timestamp - sent[0].timestamp for m in sent]
    assert max(abs(a - b) for a, b in zip(rel_back, rel_sent, strict=True)) < 2e-5


def test_recorder_as_notifier_listener_and_idempotent_stop(tmp_path: Path) -> None:
    ch = _channel()
    path = tmp_path / "n.blf"
    rx = can.Bus(interface="virtual", channel=ch)
    tx = can.Bus(interface="virtual", channel=ch)
    rec = record.Recorder(path)
    notifier = can.Notifier(rx, [rec], timeout=0.01)
    try:
        sent = _sample_messages(50)
        for m in sent:
            tx.send(m)
        deadline = time.monotonic() + 5
        while rec.count < len(sent) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        notifier.stop()
        rec.stop()
        rec.stop()  # python-can's BLFWriter.stop() alone is not idempotent
        tx.shutdown()
        rx.shutdown()
    assert rec.count == 50 and rec.stopped
    assert [_key(m) for m in can.LogReader(path)] == [_key(m) for m in sent]


def test_blf_with_a_channel_name_that_does_not_fit(tmp_path: Path) -> None:
    # BLF keeps a uint16 channel parsed from the name's digits; "run-20250101" would overflow
    msgs = _sample_messages(10)
    for m in msgs:
        m.channel = "run-20250101"
    path = tmp_path / "c.blf"
    with record.Recorder(path) as rec:
        for m in msgs:
            rec.on_message_received(m)
    assert rec.count == 10
    assert [_key(m) for m in can.LogReader(path)] == [_key(m) for m in msgs]
    assert all(m.channel == "run-20250101" for m in msgs)  # the caller's messages untouched


def test_record_max_frames_and_duration(tmp_path: Path) -> None:
    ch = _channel()
    rx = can.Bus(interface="virtual", channel=ch)
    tx = can.Bus(interface="virtual", channel=ch)
    try:
        for m in _sample_messages(30):
            tx.send(m)
        n = record.record(rx, tmp_path / "a.log", threading.Event(), max_frames=10)
        assert n == 10 and len(list(can.LogReader(tmp_path / "a.log"))) == 10
        t = time.monotonic()
        n2 = record.record(rx, tmp_path / "b.csv", threading.Event(), duration=0.2)
        assert n2 == 20 and time.monotonic() - t < 30  # ended by its duration, not hung
    finally:
        tx.shutdown()
        rx.shutdown()


def test_unsupported_suffix_creates_nothing(tmp_path: Path) -> None:
    for name in ("x.txt", "x.json", "x", "x.blf.gz"):
        with pytest.raises(logio.LogFormatError, match="cannot record"):
            logio.check_log_suffix(tmp_path / name)
        with pytest.raises(logio.LogFormatError):
            record.Recorder(tmp_path / name)
    assert list(tmp_path.iterdir()) == []
    assert logio.check_log_suffix(tmp_path / "a.LOG") == ".log"
    assert logio.check_log_suffix(tmp_path / "a.asc.gz") == ".asc"
    assert {".log", ".asc", ".blf", ".csv"} <= set(logio.writable_suffixes())
    assert ".txt" not in logio.writable_suffixes()


# ------------------------------------------------------------------------------ decode


def exchange_messages(ticks: int = 40, t0: float = 500.0) -> tuple[list[can.Message], list[tuple]]:
    """A lockstep-style exchange through a real ControllerNode: SYNC, feedback, commands,
    telemetry, status per tick. Returns the messages (timestamped) and the node's records
    (t, wheel, omega, alpha_hat, state, torque, slip) per tick and wheel.

    Wheel 1 is PID, wheels 2 and 3 traction; wheel 2 breaks away at tick 20 (large acceleration).
    """
    setups = [WheelSetup(1, "velocity"), WheelSetup(2, "traction"), WheelSetup(3, "traction")]
    node = ControllerNode(setups, ADAPTER)
    msgs: list[can.Message] = []
    recs: list[tuple] = []
    pos = {1: 0, 2: 0, 3: 0}
    for k in range(ticks):
        t = t0 + k * 0.01
        sync = node.start_tick(t)
        msgs.append(sync)
        for n in (1, 2, 3):
            if n == 1:
                pos[n] += 100
            elif n == 2 and k >= 20:
                pos[n] += 400 * (k - 19)
            else:
                pos[n] += 5
            fb = ADAPTER.to_message(Feedback(n, pos[n], round(k * 10_000) & 0xFFFFF, 1,
                                             node.counter), t + 0.0005)
            msgs.append(fb)
            assert node.handle(fb) == []
        out = node.finish_tick(t + 0.002)
        for i, m in enumerate(out):
            m.timestamp = t + 0.002 + 1e-5 * i
        msgs.extend(out)
        for r in node.records():
            recs.append((k * 0.01, r.node, r.omega, r.alpha_hat, r.state, r.torque, r.slip))
    return msgs, recs


def write_log(path: Path, msgs: list[can.Message]) -> None:
    with record.Recorder(path) as rec:
        for m in msgs:
            rec.on_message_received(m)


@pytest.mark.parametrize("suffix", [".log", ".blf"])
def test_decode_trace_matches_controller(tmp_path: Path, suffix: str) -> None:
    msgs, recs = exchange_messages()
    # a telemetry frame before the first SYNC (log started mid-tick): skipped and counted
    early = ADAPTER.telemetry_message(2, 0.0, 0.0, 0.0, 3, 0, (False,) * 5, 7,
                                      msgs[0].timestamp - 0.005)
    log = tmp_path / f"x{suffix}"
    write_log(log, [early, *msgs])
    out = tmp_path / "trace.csv"
    st = decode.decode_log(log, out, trace=True, adapter=ADAPTER)
    assert st.no_sync == 1 and st.trace_rows == len(recs) and st.malformed == st.unknown == 0
    tr = read_trace(out)
    assert list(tr)[:6] == ["t", "wheel", "omega", "alpha_hat", "state", "torque"]
    assert len(tr["t"]) == len(recs)
    states = set()
    for i, (t, w, om, al, stt, tq, slip) in enumerate(recs):
        assert float(tr["t"][i]) == pytest.approx(t, abs=1e-6)
        assert int(tr["wheel"][i]) == w
        assert float(tr["omega"][i]) == pytest.approx(om, abs=0.0006)
        assert float(tr["torque"][i]) == pytest.approx(tq, abs=0.0006)
        if w == 1:
            assert tr["state"][i] == "" and tr["kind"][i] == "velocity"
        else:
            assert int(tr["state"][i]) == stt and tr["kind"][i] == "traction"
            assert float(tr["alpha_hat"][i]) == pytest.approx(al, abs=0.006)
            states.add(stt)
        assert int(tr["slip"][i]) == int(slip)
    assert states == {2, 3}  # the breakaway of wheel 2 switched its ramp


def test_decode_frames_counts_bad_frames_csv_and_json(tmp_path: Path) -> None:
    msgs, _ = exchange_messages(ticks=5)
    fb_id = ADAPTER.feedback[2].frame_id
    bad = [
        can.Message(timestamp=msgs[-1].timestamp + 0.001, arbitration_id=0x123, data=b"\x01",
                    is_extended_id=False),  # unknown id
        can.Message(timestamp=msgs[-1].timestamp + 0.002, arbitration_id=fb_id, data=b"\x01\x02",
                    is_extended_id=False),  # DBC id, 2 bytes instead of 8
        can.Message(timestamp=msgs[-1].timestamp + 0.003, arbitration_id=0, is_error_frame=True,
                    data=b"", is_extended_id=False),
    ]
    log = tmp_path / "x.asc"
    write_log(log, [*msgs, *bad])
    out = tmp_path / "frames.csv"
    st = decode.decode_log(log, out, fmt="csv", adapter=ADAPTER)
    assert (st.frames, st.decoded) == (len(msgs) + 3, len(msgs))
    assert (st.unknown, st.malformed, st.error_frames) == (1, 1, 1)
    assert st.unknown_ids == {0x123: 1}
    assert "1 unknown id (0x123 x1)" in st.summary() and "1 malformed" in st.summary()
    import csv

    rows = list(csv.DictReader(out.open()))
    assert len(rows) == len(msgs)
    assert rows[0]["name"] == "SYNC" and rows[0]["id"] == "0x080" and float(rows[0]["t"]) == 0.0
    fb = [r for r in rows if r["name"] == "DRIVE_FEEDBACK_2"]
    assert [int(r["encoder_count"]) for r in fb] == [5, 10, 15, 20, 25]
    assert all(r["torque"] == "" for r in fb)  # signals of other messages stay empty
    js = tmp_path / "frames.json"
    st2 = decode.decode_log(log, js, fmt="json", adapter=ADAPTER)
    doc = json.loads(js.read_text())
    assert len(doc["frames"]) == len(msgs) and doc["stats"]["malformed"] == 1
    assert doc["stats"]["unknown_ids"] == {"0x123": 1} and st2.decoded == len(msgs)
    tel = next(f for f in doc["frames"] if f["name"] == "CTRL_TELEMETRY_1")
    assert tel["id"] == "0x691" and set(tel["signals"]) >= {"omega", "torque_cmd", "flag_slip"}


def test_decode_unreadable_log_leaves_nothing(tmp_path: Path) -> None:
    log = tmp_path / "broken.blf"
    log.write_bytes(b"LOGG" + b"\x00" * 10)
    out = tmp_path / "out.csv"
    with pytest.raises(logio.LogReadError):
        decode.decode_log(log, out, adapter=ADAPTER)
    with pytest.raises(logio.LogReadError):
        decode.decode_log(log, out, trace=True, adapter=ADAPTER)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.blf"]


# ------------------------------------------------------------------------------ monitor


def test_monitor_model_from_synthetic_telemetry() -> None:
    m = monitor.MonitorModel(ADAPTER, stale_after=0.1)
    m.feed(ADAPTER.telemetry_message(2, 1.5, 2.25, 3.125, 2, 0,
                                     (False, False, True, False, False), 10), now=10.0)
    m.feed(ADAPTER.telemetry_message(2, 1.6, 0.5, 3.0, 3, 0, (False,) * 5, 11), now=10.01)
    m.feed(ADAPTER.telemetry_message(1, 0.9, 0.0, 0.7, 0, 1,
                                     (True, True, False, False, False), 11), now=9.5)
    m.feed(ADAPTER.to_message(Heartbeat(1, 128)), now=9.9)
    m.feed(ADAPTER.to_message(CtrlStatus(35, 120, 2, 1, 11)), now=10.0)
    m.feed(can.Message(arbitration_id=ADAPTER.telemetry[3].frame_id, data=b"\x00",
                       is_extended_id=False), now=10.0)  # malformed
    m.feed(can.Message(arbitration_id=0x123, data=b"", is_extended_id=False), now=10.0)
    m.feed(ADAPTER.command_message(2, 1.0, True, 0, 1), now=10.0)  # ignored, not an error
    rows = {r["wheel"]: r for r in m.rows(now=10.05)}
    assert set(rows) == set(ADAPTER.nodes)
    w2 = rows[2]
    assert w2["kind"] == "traction" and w2["state"] == "INCREASING"
    assert w2["omega"] == pytest.approx(1.6) and w2["torque"] == pytest.approx(3.0)
    assert w2["age"] == pytest.approx(0.04) and not w2["old"] and w2["slip"] is False
    assert w2["rate"] == pytest.approx(100.0)
    w1 = rows[1]
    assert w1["kind"] == "velocity" and w1["state"] is None and w1["stale"] and w1["safe"]
    assert w1["old"] and w1["drive"] == "TIMEOUT_HOLD"
    assert rows[4]["kind"] is None and rows[4]["age"] is None and rows[4]["old"]
    assert (m.frames, m.malformed, m.unknown) == (8, 1, 1)
    text = m.render(now=10.05)
    lines = text.splitlines()
    assert len(lines) == 1 + len(ADAPTER.nodes) + 1 and "\x1b" not in text
    assert "INCREASING" in lines[2] and "0.04s" in lines[2]
    assert "STALE" in lines[1] and "SAFE" in lines[1] and "OLD" in lines[1]
    assert "never" in lines[4]
    assert "lateness 35 us" in lines[-1] and "overruns 2" in lines[-1]
    assert "malformed 1" in lines[-1]
    # the slip flag shows while set
    m.feed(ADAPTER.telemetry_message(2, 1.6, 5.0, 3.0, 2, 0,
                                     (False, False, True, False, False), 12), now=10.06)
    assert "SLIP" in m.render(now=10.07).splitlines()[2]


def test_run_monitor_reads_the_bus() -> None:
    ch = _channel()
    rx = can.Bus(interface="virtual", channel=ch)
    tx = can.Bus(interface="virtual", channel=ch)
    drawn: list[str] = []
    try:
        tx.send(ADAPTER.telemetry_message(3, -2.0, 1.0, 4.5, 3, 0, (False,) * 5, 1))
        tx.send(ADAPTER.to_message(CtrlStatus(10, 20, 0, 0, 1)))
        model = monitor.MonitorModel(ADAPTER)
        monitor.run_monitor(rx, model, drawn.append, duration=0.25, refresh=0.05)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert len(drawn) >= 3  # refreshed several times, and a final draw
    assert model.wheels[3].telemetry is not None and model.wheels[3].telemetry.torque == 4.5
    assert "-2.000" in drawn[-1].splitlines()[3]


# ------------------------------------------------------------------------------ plot


def _png_ok(p: Path) -> None:
    assert p.exists() and p.stat().st_size > 5000
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_from_log_and_from_trace(tmp_path: Path) -> None:
    msgs, _ = exchange_messages()
    log = tmp_path / "x.log"
    write_log(log, msgs)
    data = plotlog.load_plot_data(log, ADAPTER)
    assert set(data["wheel"]) == {1.0, 2.0, 3.0} and math.isnan(data["state"][0])
    out = tmp_path / "a.png"
    assert plotlog.plot_trace(data, out) == [1, 2, 3]
    _png_ok(out)
    tr = tmp_path / "trace.csv"
    decode.decode_log(log, tr, trace=True, adapter=ADAPTER)
    data2 = plotlog.load_plot_data(tr)
    assert data2["t"] == pytest.approx(data["t"]) and "slip" in data2
    out2 = tmp_path / "b.png"
    assert plotlog.plot_trace(data2, out2, wheels=[2], t0=0.1, t1=0.3) == [2]
    _png_ok(out2)


def test_plot_errors_write_nothing(tmp_path: Path) -> None:
    msgs, _ = exchange_messages(ticks=5)
    log = tmp_path / "x.log"
    write_log(log, msgs)
    data = plotlog.load_plot_data(log, ADAPTER)
    out = tmp_path / "p.png"
    with pytest.raises(plotlog.PlotError, match="no data for wheel"):
        plotlog.plot_trace(data, out, wheels=[5])
    with pytest.raises(plotlog.PlotError, match="time window"):
        plotlog.plot_trace(data, out, t0=100.0)
    with pytest.raises(plotlog.PlotError, match="must be >"):
        plotlog.plot_trace(data, out, t0=2.0, t1=1.0)
    empty = tmp_path / "e.log"
    write_log(empty, [m for m in msgs if m.arbitration_id == ADAPTER.sync.frame_id])
    with pytest.raises(plotlog.PlotError, match="no controller telemetry"):
        plotlog.plot_trace(plotlog.load_plot_data(empty, ADAPTER), out)
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_telemetry_dataclass_fields_used_by_decode() -> None:
    # the trace reconstruction relies on these typed fields of the adapter
    names = set(Telemetry.__dataclass_fields__)
    assert {"node", "omega", "alpha_hat", "torque", "ramp_state", "kind", "slip", "tick"} <= names
