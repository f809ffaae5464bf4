"""The daemon loop on an in-process python-can ``virtual`` bus, on a fake clock.

The daemon's bus is a virtual bus (a unique channel per test) wrapped so that a ``recv`` that
would wait advances the fake clock instead, and so that the peer (six scripted drives plus a
logger, on a second virtual bus of the same channel) reacts synchronously after every frame
the daemon sends. Everything is deterministic: times are exact multiples of the fake clock.
"""

from __future__ import annotations

import errno
import gc
import itertools
import math
import os
import signal
import threading
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest
from stickslip_fw.config import RobotConfig, config_from_dict, default_config, wheel_setups
from stickslip_fw.node import ControllerNode
from stickslip_fw.runtime.daemon import Daemon
from stickslip_fw.runtime.rt import RtError
from stickslip_fw.runtime.trace import CONTROLLER_COLUMNS, read_trace
from stickslip_fw.wire.frames import (
    MODE_HOLD,
    MODE_TORQUE,
    CanAdapter,
    Command,
    CtrlStatus,
    Feedback,
    Telemetry,
    TuneRequest,
    TuneResponse,
)

ADAPTER = CanAdapter()
SYNC_ID = ADAPTER.sync.frame_id
PERIOD_NS = 10_000_000
NO_RT = {"priority": 0, "cpus": [], "mlockall": False, "gc_freeze": False}


class FakeClock:
    def __init__(self, start_ns: int = 5_000_000_000) -> None:
        self.ns = start_ns

    def __call__(self) -> int:
        return self.ns

    def sleep(self, s: float) -> None:
        self.ns += max(1, math.ceil(s * 1e9))


class Peer:
    """Six scripted drives and a bus logger on a virtual bus."""

    def __init__(self, channel: str, clock: FakeClock) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.clock = clock
        self.log: list[tuple[int, can.Message]] = []  # (fake ns when seen, frame)
        self.silent: set[int] = set()
        self.syncs = 0
        self.sent: dict[int, list[can.Message]] = {}  # feedback sent, by SYNC number
        self.hooks: list[Callable[[Peer, can.Message], None]] = []

    def position(self, node: int, k: int) -> int:
        """Encoder count of drive ``node`` at SYNC ``k``: accelerating, node-dependent."""
        return round(40.0 * node * k + 3.0 * node * k * k)

    def react(self) -> None:
        while (m := self.bus.recv(0)) is not None:
            self.log.append((self.clock(), m))
            if m.arbitration_id == SYNC_ID:
                self.answer(ADAPTER.from_message(m).counter)  # type: ignore[attr-defined]
            for h in self.hooks:
                h(self, m)

    def answer(self, counter: int) -> None:
        k = self.syncs
        self.syncs += 1
        out = []
        for n in range(1, 7):
            if n in self.silent:
                continue
            fb = Feedback(n, self.position(n, k), (k * 10_000) & 0xFFFFF, 1, counter)
            msg = ADAPTER.to_message(fb)
            self.bus.send(msg)
            out.append(msg)
        self.sent[k] = out

    def send(self, msg: can.Message) -> None:
        self.bus.send(msg)

    # -- views of the log ------------------------------------------------
    def frames(self) -> list[tuple[int, Any]]:
        return [(t, ADAPTER.from_message(m)) for t, m in self.log]

    def ticks(self) -> list[list[tuple[int, Any]]]:
        """The log split at every SYNC: [[(t, Sync), (t, frame), ...], ...]."""
        out: list[list[tuple[int, Any]]] = []
        for t, f in self.frames():
            if f.__class__.__name__ == "Sync":
                out.append([])
            if out:
                out[-1].append((t, f))
        return out


class DaemonBus(can.BusABC):
    """The daemon's side of the channel; waiting is simulated on the fake clock."""

    def __init__(self, channel: str, clock: FakeClock, peer: Peer) -> None:
        super().__init__(channel=channel)
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.clock = clock
        self.peer = peer
        self.channel_info = f"test virtual {channel}"
        self.fail: Callable[[can.Message], Exception | None] | None = None
        self.recv_fail: Callable[[], Exception | None] | None = None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail is not None and (exc := self.fail(msg)) is not None:
            raise exc
        self.inner.send(msg)
        self.peer.react()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self.recv_fail is not None and (exc := self.recv_fail()) is not None:
            raise exc
        m = self.inner.recv(0)
        if m is None and timeout:
            self.clock.ns += round(timeout * 1e9)
        return m

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


class Rig:
    def __init__(self, cfg: dict[str, Any] | None = None, **daemon_kw: Any) -> None:
        # spin_us = 0: a busy-wait would never end on a fake clock
        data = {"bus": {"interface": "virtual"}, "rt": dict(NO_RT), "loop": {"spin_us": 0}}
        for k, v in (cfg or {}).items():
            data.setdefault(k, {}).update(v)
        self.cfg: RobotConfig = config_from_dict(data, "test.toml")
        channel = f"test-{uuid.uuid4().hex}"
        self.clock = FakeClock()
        self.peer = Peer(channel, self.clock)
        self.bus = DaemonBus(channel, self.clock, self.peer)
        daemon_kw.setdefault("rt", False)
        self.daemon = Daemon(self.cfg, self.bus, self.clock, self.clock.sleep, adapter=ADAPTER,
                             **daemon_kw)

    def run(self, ticks: int, **kw: Any) -> dict[str, Any]:
        try:
            return self.daemon.run(duration=ticks * self.cfg.loop.period, **kw)
        finally:
            self.bus.shutdown()
            self.peer.bus.shutdown()

    def on_tick(self, k: int, fn: Callable[[Peer, can.Message], None]) -> None:
        """Call ``fn`` when the peer sees the SYNC of tick ``k``."""
        def hook(p: Peer, m: can.Message) -> None:
            if m.arbitration_id == SYNC_ID and p.syncs == k + 1:
                fn(p, m)
        self.peer.hooks.append(hook)


def families(tick: list[tuple[int, Any]]) -> list[str]:
    return [type(f).__name__ for _, f in tick]


# --------------------------------------------------------------------------- the tick


def test_a_tick_is_sync_then_six_commands_six_telemetry_one_status() -> None:
    rig = Rig()
    s = rig.run(5)
    ticks = rig.peer.ticks()
    assert s["ticks"] == 5 and s["overruns"] == 0 and s["stop_reason"] == "duration"
    for k, tick in enumerate(ticks[:5]):
        body = tick[1:14]
        assert families(tick)[0] == "Sync" and tick[0][1].counter == k
        assert sorted(families(body)) == ["Command"] * 6 + ["CtrlStatus"] + ["Telemetry"] * 6
        assert sorted(f.node for _, f in body if isinstance(f, Command)) == [1, 2, 3, 4, 5, 6]
        assert sorted(f.node for _, f in body if isinstance(f, Telemetry)) == [1, 2, 3, 4, 5, 6]
        assert isinstance(body[-1][1], CtrlStatus) and body[-1][1].counter == k
        assert all(f.counter == k for _, f in body if isinstance(f, Command))
        assert all(f.enable and f.mode == MODE_TORQUE for _, f in body if isinstance(f, Command))
        # nothing else in the tick (CTRL_REJECTS every 10th; the last has the shutdown)
        assert len(tick) == 14 + (k % 10 == 0) or k == 4
    # SYNCs exactly one period apart on the fake clock
    t_sync = [tick[0][0] for tick in ticks[:5]]
    assert [b - a for a, b in itertools.pairwise(t_sync)] == [PERIOD_NS] * 4
    assert s["frames_sent"] == 5 * 14 + 1 + 2 * 7 and s["send_errors"] == 0


def test_commands_are_computed_from_the_feedback() -> None:
    rig = Rig()
    rig.run(30)
    ref = ControllerNode(wheel_setups(rig.cfg), ADAPTER, rig.cfg.loop.period)
    ticks = rig.peer.ticks()
    torques = set()
    for k in range(30):
        ref.start_tick()
        for m in rig.peer.sent[k]:
            ref.handle(m)
        want = {ADAPTER.from_message(m).node: bytes(m.data)  # type: ignore[attr-defined]
                for m in ref.finish_tick()
                if ADAPTER.kind_of(m.arbitration_id)[0] == "DRIVE_COMMAND"}
        got = {f.node: bytes(ADAPTER.to_message(f).data)
               for f in [f for _, f in ticks[k] if isinstance(f, Command)][:6]}
        assert got == want, f"tick {k}"
        torques |= {round(f.torque, 3) for _, f in ticks[k] if isinstance(f, Command)}
    assert len(torques) > 10  # the feedback really drives the commands
    # the telemetry reports what the controller saw
    tel = [f for _, f in ticks[29] if isinstance(f, Telemetry)]
    assert all(t.omega > 0 and not t.stale for t in tel)
    assert {t.kind for t in tel if t.node in (1, 4)} == {1}
    assert {t.ramp_state for t in tel if t.node not in (1, 4)} <= {2, 3}


def test_collect_deadline_is_honoured_when_a_drive_is_silent() -> None:
    rig = Rig()
    rig.peer.silent = {3}
    s = rig.run(10)
    deadline = round(rig.cfg.loop.collect_deadline * 1e9)
    for tick in rig.peer.ticks()[:10]:
        t_sync = tick[0][0]
        t_cmd = [t for t, f in tick if isinstance(f, Command) and f.enable]
        assert len(t_cmd) == 6  # all six drives get a command, the silent one too
        assert min(t_cmd) - t_sync == deadline
        tel = {f.node: f for _, f in tick if isinstance(f, Telemetry)}
        assert tel[3].stale and not any(tel[n].stale for n in (1, 2, 4, 5, 6))
    t_sync = [tick[0][0] for tick in rig.peer.ticks()[:10]]
    assert {b - a for a, b in itertools.pairwise(t_sync)} == {PERIOD_NS}
    assert s["overruns"] == 0 and s["stale_ticks"]["3"] == 10 and s["stale_ticks"]["1"] == 0
    assert s["collect_us"]["median"] == deadline / 1e3


def test_no_waiting_when_every_drive_answers() -> None:
    rig = Rig()
    rig.run(3)
    for tick in rig.peer.ticks()[:3]:
        assert all(t == tick[0][0] for t, _ in tick)  # nothing waited on the fake clock


def test_stale_drive_goes_to_its_safe_action_and_recovers() -> None:
    rig = Rig()
    stale_from, stale_to = 10, 25  # drive 5 silent for SYNCs 10..24
    rig.on_tick(stale_from, lambda p, m: p.silent.add(5))
    rig.on_tick(stale_to, lambda p, m: p.silent.discard(5))
    # the hook runs after the peer answered that SYNC, so the silence starts one tick later
    s = rig.run(40)
    ticks = rig.peer.ticks()
    cmd = {k: next(f for _, f in ticks[k] if isinstance(f, Command) and f.node == 5)
           for k in range(40)}
    tel = {k: next(f for _, f in ticks[k] if isinstance(f, Telemetry) and f.node == 5)
           for k in range(40)}
    stale_ticks = [k for k in range(40) if tel[k].stale]
    assert stale_ticks == list(range(stale_from + 1, stale_to + 1))
    limit = rig.cfg.loop.stale_limit
    for k in stale_ticks:
        n_stale = k - stale_from
        if n_stale * rig.cfg.loop.period > limit:  # beyond stale_limit: safe action (hold)
            assert tel[k].safe and cmd[k].mode == MODE_HOLD and cmd[k].torque == 0.0, k
        else:  # briefly stale: the last command is held
            assert not tel[k].safe and cmd[k].mode == MODE_TORQUE, k
            assert cmd[k].torque == cmd[stale_from].torque
    assert any(tel[k].safe for k in stale_ticks)
    for k in range(stale_to + 1, 40):  # feedback back: recovered
        assert not tel[k].stale and not tel[k].safe and cmd[k].mode == MODE_TORQUE
    assert s["safe_ticks"]["5"] == sum(tel[k].safe for k in range(40)) > 0
    assert all(s["stale_ticks"][str(n)] == 0 for n in (1, 2, 3, 4, 6))


def test_zero_safe_action_commands_zero_torque() -> None:
    rig = Rig({"loop": {"safe_action": "zero"}})
    rig.peer.silent = {2}
    rig.run(10)
    last = rig.peer.ticks()[9]
    c = next(f for _, f in last if isinstance(f, Command) and f.node == 2)
    t = next(f for _, f in last if isinstance(f, Telemetry) and f.node == 2)
    assert t.safe and c.mode == MODE_TORQUE and c.torque == 0.0 and c.enable


# --------------------------------------------------------------------------- overruns


def test_overrun_is_counted_and_skipped_without_a_burst() -> None:
    rig = Rig()

    def slow(p: Peer, m: can.Message) -> None:
        if ADAPTER.kind_of(m.arbitration_id)[0] == "CTRL_STATUS" and p.syncs == 6:
            rig.clock.ns += 25_000_000  # tick 5 takes 25 ms

    rig.peer.hooks.append(slow)
    s = rig.run(12)
    ticks = rig.peer.ticks()
    t_sync = [tick[0][0] for tick in ticks]
    t0 = t_sync[0]
    rel = [(t - t0) / 1e6 for t in t_sync[:10]]
    # ticks 0..5 on time; deadline 6 is skipped; 7 runs at once (5 ms late), then 8, 9 on time
    assert rel == [0, 10, 20, 30, 40, 50, 75, 80, 90, 100]
    assert s["overruns"] == 2 and s["skipped"] == 1
    assert s["ticks"] == 11  # the duration's 12 deadlines less the skipped one
    status = next(f for _, f in ticks[6] if isinstance(f, CtrlStatus))
    assert status.overruns == 2 and status.lateness_us == 5000
    assert status.compute_us >= 25_000  # the slow tick's compute time, reported one tick later
    assert s["lateness_us"]["max"] == 5000.0


# --------------------------------------------------------------------------- bus errors


@pytest.mark.parametrize(
    "exc",
    [can.CanOperationError("[Errno 105] No buffer space available (ENOBUFS)"),
     OSError(errno.ENOBUFS, "No buffer space available"),
     can.CanOperationError("Transmit buffer full")],
    ids=["CanOperationError-ENOBUFS", "OSError-ENOBUFS", "tx-buffer-full"],
)
def test_send_failures_are_counted_and_the_loop_keeps_its_period(exc: Exception) -> None:
    rig = Rig()
    tel2 = ADAPTER.telemetry[2].frame_id

    def fail(m: can.Message) -> Exception | None:
        k = rig.daemon.node.tick
        if 3 <= k <= 4 and rig.daemon.scheduler.ticks <= 5:  # ticks 3, 4: every frame fails
            return exc
        if m.arbitration_id == tel2:
            return exc
        return None

    rig.bus.fail = fail
    s = rig.run(10)
    # ticks 3 and 4 sent nothing: 14 failures each; the other 8 ticks lost telemetry 2;
    # the shutdown frames all went out
    assert s["send_errors"] == 2 * 14 + 8
    assert s["ticks"] == 10 and s["overruns"] == 0
    ticks = rig.peer.ticks()
    t_sync = [tick[0][0] for tick in ticks[:8]]
    t0 = t_sync[0]
    assert [(t - t0) // PERIOD_NS for t in t_sync] == [0, 1, 2, 5, 6, 7, 8, 9]
    assert all(t % PERIOD_NS == t0 % PERIOD_NS for t in t_sync)
    assert s["shutdown"]["commands_sent"] == 12


def test_receive_errors_are_counted_and_the_loop_goes_on() -> None:
    rig = Rig()
    calls = {"n": 0}

    def recv_fail() -> Exception | None:
        calls["n"] += 1
        return can.CanOperationError("bus-off") if calls["n"] in (5, 6, 7) else None

    rig.bus.recv_fail = recv_fail
    s = rig.run(10)
    assert s["recv_errors"] == 3 and s["ticks"] == 10 and s["overruns"] == 0
    # a receive error does not end the collect phase: the answers are still read in time
    assert s["late_feedback"] == 0 and sum(s["stale_ticks"].values()) == 0


def test_error_frames_malformed_frames_and_unknown_ids_are_counted() -> None:
    rig = Rig()
    fb4 = ADAPTER.feedback[4].frame_id

    def junk(p: Peer, m: can.Message) -> None:
        if m.arbitration_id != SYNC_ID or p.syncs not in (3, 4, 5):
            return
        p.send(can.Message(arbitration_id=0, is_error_frame=True, data=b"\x00" * 8, check=False))
        p.send(can.Message(arbitration_id=fb4, data=b"\x01\x02\x03", is_extended_id=False))
        p.send(can.Message(arbitration_id=0x123, data=b"\x00", is_extended_id=False))
        p.send(can.Message(arbitration_id=0x1ABCDEF, data=b"\x00", is_extended_id=True))
        p.send(can.Message(arbitration_id=ADAPTER.tune_req.frame_id, data=b"\x00" * 3,
                           is_extended_id=False))

    rig.peer.hooks.append(junk)
    s = rig.run(10)
    # malformed: short feedback, short tuning request; unknown: 0x123, an extended id
    assert s["dropped_malformed"] == 3 * 2 and s["dropped_unknown"] == 3 * 2
    assert s["error_frames"] == 3
    assert s["dropped_frames"] == 15 and s["ticks"] == 10 and s["overruns"] == 0
    ticks = rig.peer.ticks()
    t_sync = [tick[0][0] for tick in ticks[:10]]
    assert {b - a for a, b in itertools.pairwise(t_sync)} == {PERIOD_NS}
    tel4 = [next(f for _, f in tick if isinstance(f, Telemetry) and f.node == 4)
            for tick in ticks[:10]]
    assert [t.bad_frame for t in tel4] == [k in (2, 3, 4) for k in range(10)]
    assert not any(t.stale for t in tel4)  # the good feedback of that tick was still used
    status = next(f for _, f in ticks[9] if isinstance(f, CtrlStatus))
    assert status.dropped == 15


# --------------------------------------------------------------------------- tuning


def test_tuning_request_over_the_bus_gets_a_response_in_the_same_tick() -> None:
    rig = Rig({"tuning": {"enabled": True}})
    codes = ADAPTER.choices("TUNE_RESPONSE", "tune_result")
    pid = ADAPTER.choices("TUNE_REQUEST", "tune_param")

    def req(op: int, name: str, seq: int, value: float) -> Callable[[Peer, can.Message], None]:
        return lambda p, m: p.send(ADAPTER.to_message(TuneRequest(op, 0, pid[name], seq, value)))

    rig.on_tick(3, req(1, "k_i", 7, 5.0))
    rig.on_tick(4, req(0, "k_i", 8, 0.0))
    rig.on_tick(5, req(1, "alpha_max", 9, -5.0))
    rig.on_tick(6, req(1, "v_ref", 10, 0.08))
    rig.on_tick(7, req(1, "release", 11, 0.5))  # a governed-variant parameter (id 13)
    s = rig.run(10)
    ticks = rig.peer.ticks()
    resp = {}
    for k in (3, 4, 5, 6, 7):
        fam = families(ticks[k])
        assert "TuneResponse" in fam
        assert fam.index("TuneResponse") < fam.index("CtrlStatus")  # answered within the tick
        r = next(f for _, f in ticks[k] if isinstance(f, TuneResponse))
        resp[r.seq] = r
    assert resp[7].result == codes["OK"] and resp[7].value == 5.0
    assert resp[8].result == codes["OK"] and resp[8].value == 5.0
    a_max = default_config().traction.alpha_max
    assert resp[9].result == codes["INVALID_VALUE"] and resp[9].value == a_max  # unchanged
    assert resp[10].result == codes["OK"] and resp[10].value == pytest.approx(0.08)
    setups = {w.node: w for w in rig.daemon.node.setups()}
    assert all(setups[n].traction.k_i == 5.0 and setups[n].traction.alpha_max == a_max
               for n in (2, 3, 5, 6))
    assert setups[1].pid.v_ref == pytest.approx(0.08)
    assert resp[11].result == codes["OK"] and resp[11].value == 0.5
    assert all(setups[n].traction.release == 0.5 for n in (2, 3, 5, 6))
    assert s["tune_requests"] == 5


# --------------------------------------------------------------------------- stopping


def test_sigterm_stops_the_loop_and_disables_every_drive() -> None:
    rig = Rig()
    before = signal.getsignal(signal.SIGTERM)
    rig.on_tick(4, lambda p, m: os.kill(os.getpid(), signal.SIGTERM))
    s = rig.run(100)
    assert s["stop_reason"] == "SIGTERM" and s["ticks"] == 5
    assert signal.getsignal(signal.SIGTERM) == before  # handler restored
    tail = [f for _, f in rig.peer.frames()][5 * 14 + 1:]  # + CTRL_REJECTS of tick 0
    # zero torque + disable to every drive, SYNC, again, SYNC
    assert families([(0, f) for f in tail]) == (["Command"] * 6 + ["Sync"]) * 2
    for f in tail:
        if isinstance(f, Command):
            assert f.torque == 0.0 and not f.enable and f.mode == MODE_HOLD
    assert s["shutdown"]["commands_sent"] == 12 and s["shutdown"]["syncs_sent"] == 2


def test_stop_event_stops_the_loop() -> None:
    rig = Rig()
    ev = threading.Event()
    rig.on_tick(2, lambda p, m: ev.set())
    s = rig.run(100, stop_event=ev)
    assert s["stop_reason"] == "stop_event" and s["ticks"] == 3


def test_trace_has_one_row_per_wheel_per_tick(tmp_path: Path) -> None:
    path = tmp_path / "trace.csv"
    rig = Rig(trace=path)
    s = rig.run(20)
    cols = read_trace(path)
    assert tuple(cols) == CONTROLLER_COLUMNS
    assert len(cols["t"]) == 6 * 20 == s["trace_rows"]
    assert cols["t"][:7] == ["0"] * 6 + ["0.01"]
    assert cols["wheel"][:6] == ["1", "2", "3", "4", "5", "6"]
    states = {(w, st) for w, st in zip(cols["wheel"], cols["state"], strict=True)}
    assert {st for w, st in states if w in ("1", "4")} == {""}
    assert {st for w, st in states if w not in ("1", "4")} <= {"2", "3"}
    assert any(float(v) != 0.0 for v in cols["torque"])


def test_trace_path_from_the_config(tmp_path: Path) -> None:
    rig = Rig({"loop": {"trace": str(tmp_path / "cfg_trace.csv")}})
    rig.run(2)
    assert len(read_trace(tmp_path / "cfg_trace.csv")["t"]) == 12


# --------------------------------------------------------------------------- real time


def test_gc_is_frozen_after_the_warm_up_and_restored() -> None:
    rig = Rig({"rt": {"gc_freeze": True}}, rt=True, warmup_ticks=20)
    seen = {}
    rig.on_tick(5, lambda p, m: seen.__setitem__(5, gc.isenabled()))
    rig.on_tick(25, lambda p, m: seen.__setitem__(25, gc.isenabled()))
    assert gc.isenabled()
    s = rig.run(30)
    assert seen == {5: True, 25: False}
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert s["rt"]["gc_freeze"]["applied"] is True


def test_require_rt_refuses_to_start_before_sending_anything() -> None:
    rig = Rig({"rt": {"cpus": [4095]}}, rt=True, require_rt=True)
    affinity = os.sched_getaffinity(0)
    with pytest.raises(RtError, match="affinity"):
        rig.run(5)
    assert rig.peer.log == [] and os.sched_getaffinity(0) == affinity


def test_rt_not_permitted_is_a_warning_and_the_loop_runs(caplog: pytest.LogCaptureFixture) -> None:
    rig = Rig({"rt": {"cpus": [4095]}}, rt=True)
    s = rig.run(5)
    assert s["ticks"] == 5 and s["rt"]["affinity"]["applied"] is False
    assert any("affinity" in r.message and r.levelname == "WARNING" for r in caplog.records)


def test_bad_duration_is_refused() -> None:
    rig = Rig()
    with pytest.raises(ValueError, match="duration"):
        rig.run(0)


def test_the_node_refuses_a_period_it_was_not_given() -> None:
    """One loop period: a wheel's controller or the drive profile built for another period
    is refused where the node is assembled, naming both."""
    from stickslip_fw.config import DrivesConfig
    from stickslip_fw.core.params import TractionParams
    from stickslip_fw.node import ControllerNode, WheelSetup
    from stickslip_fw.profiles.registry import profile_of

    with pytest.raises(ValueError, match=r"period 0\.02 s is not the loop period 0\.01 s"):
        ControllerNode([WheelSetup(2, traction=TractionParams(period=0.02))], period=0.01)
    adapter, prof = profile_of("cia402", DrivesConfig(profile="cia402"), 0.02)
    with pytest.raises(ValueError, match=r"built for a 0\.02 s period, not the loop period 0\.01"):
        ControllerNode([WheelSetup(2)], adapter, 0.01, profile=prof)
    setups = [WheelSetup(2, traction=TractionParams(period=0.02))]
    assert ControllerNode(setups, adapter, 0.02, profile=prof).period == 0.02  # agreeing


def test_selfcal_wheels_report_their_friction_estimates() -> None:
    """variant = "selfcal": CTRL_FRICTION every 10th tick for each traction wheel, and the
    estimates per wheel in the summary (none of either for the other variants)."""
    from stickslip_fw.wire.frames import CtrlFriction

    rig = Rig({"traction": {"variant": "selfcal"}})
    s = rig.run(25)
    assert set(s["friction_estimates"]) == {"2", "3", "5", "6"}  # the traction wheels
    assert all(set(v) == {"friction_s", "friction_k", "cycles"}
               for v in s["friction_estimates"].values())
    got = [f for _, f in rig.peer.frames() if isinstance(f, CtrlFriction)]
    assert sorted({f.node for f in got}) == [2, 3, 5, 6]
    assert sorted({f.tick for f in got}) == [0, 10, 20]
    plain = Rig()
    assert "friction_estimates" not in plain.run(12)
    assert not any(isinstance(f, CtrlFriction) for _, f in plain.peer.frames())
