"""The real-time drive emulator: plant locked to the clock, SYNC answers, watchdog, heartbeats.

Most tests drive :class:`RealtimeEmulator` on a fake clock with a scripted bus (frames due at
given times; a ``recv`` that would wait advances the clock), so timing is exact. One test
closes the loop in real time with the daemon on an in-process virtual bus.
"""

from __future__ import annotations

import json
import threading
import uuid
from pathlib import Path
from typing import Any

import can
import pytest
from click.testing import CliRunner
from stickslip_cli.cmd_emulate import COMMANDS as EMULATE_COMMANDS
from stickslip_cli.cmd_run import COMMANDS as RUN_COMMANDS
from stickslip_fw.config import config_from_dict, default_config
from stickslip_fw.runtime.daemon import Daemon
from stickslip_fw.wire.drive_status import STATUS_ENABLED, STATUS_TIMEOUT
from stickslip_fw.wire.frames import (
    MODE_TORQUE,
    CanAdapter,
    Command,
    Feedback,
    Heartbeat,
    Sync,
)
from stickslip_sim.config import build_drives, build_plant, emulator_config_of, wheel_plant
from stickslip_sim.drives.model import DriveMode
from stickslip_sim.drives.native import HB_OPERATIONAL, HB_TIMEOUT_HOLD
from stickslip_sim.harness.realtime import HB_PRE_OPERATIONAL, RealtimeEmulator
from stickslip_sim.plants.base import PLANT_DT, IndependentWheels
from stickslip_sim.plants.wheel import BlockedWheel, QuarterVehicle

A = CanAdapter()
MS = 1_000_000


class FakeClock:
    def __init__(self) -> None:
        self.ns = 7_000_000_000

    def __call__(self) -> int:
        return self.ns


class ScriptBus(can.BusABC):
    """Delivers scripted frames at their times (ns after the first clock reading)."""

    def __init__(self, clock: FakeClock, script: list[tuple[int, can.Message]]) -> None:
        super().__init__(channel="script")
        self.clock = clock
        self.t0 = clock.ns
        self.script = sorted(script, key=lambda e: e[0])
        self.sent: list[tuple[int, Any]] = []  # (ns after t0, typed frame)
        self.channel_info = "script"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((self.clock.ns - self.t0, A.from_message(msg)))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        limit = self.clock.ns + round((timeout or 0.0) * 1e9)
        if self.script and self.t0 + self.script[0][0] <= limit:
            t, msg = self.script.pop(0)
            self.clock.ns = max(self.clock.ns, self.t0 + t)
            return msg
        self.clock.ns = limit
        return None


def sync(counter: int) -> can.Message:
    return A.to_message(Sync(counter))


def command(node: int, torque: float, counter: int = 0, enable: bool = True,
            mode: int = MODE_TORQUE) -> can.Message:
    return A.to_message(Command(node, torque, enable, mode, counter))


def emulate(script: list[tuple[int, can.Message]], duration: float, cfg: dict | None = None,
            **kw: Any) -> tuple[RealtimeEmulator, ScriptBus, dict[str, Any]]:
    clock = FakeClock()
    bus = ScriptBus(clock, script)
    emu = RealtimeEmulator(config_from_dict(cfg or {}), bus, clock, **kw)
    return emu, bus, emu.run(duration)


def feedback(bus: ScriptBus, node: int | None = None) -> list[tuple[int, Feedback]]:
    return [(t, f) for t, f in bus.sent
            if isinstance(f, Feedback) and (node is None or f.node == node)]


# --------------------------------------------------------------------------- building


def test_plant_and_drives_come_from_the_emulator_table() -> None:
    cfg = config_from_dict({"emulator": {"J": 0.02, "mu_s": 0.8, "mu_k": 0.4, "N0": 80.0,
                                         "N_amplitude": 10.0, "N_freq": 0.5, "body": "vehicle",
                                         "mass": 4.0, "f_load": 15.0, "c_load": 10.0,
                                         "command_timeout": 0.08,
                                         "timeout_action": "freewheel", "plant_dt": 0.0005}})
    e = emulator_config_of(cfg)
    p = wheel_plant(e)
    assert p.params.J == 0.02 and p.friction.mu_s == 0.8 and p.friction.mu_k == 0.4
    assert p.normal_force.N0 == 80.0 and p.normal_force.amplitude == 10.0
    assert p.normal_force.f == 0.5
    assert isinstance(p.body, QuarterVehicle) and p.body.mass == 4.0 and p.body.f_load == 15.0
    drives = build_drives(e)
    assert sorted(drives) == [1, 2, 3, 4, 5, 6]
    d = drives[1]
    assert d.params.command_timeout == 0.08 and d.params.timeout_action is DriveMode.FREEWHEEL
    plant = build_plant(e)  # one plant behind all six drives
    assert isinstance(plant, IndependentWheels) and plant.nodes == (1, 2, 3, 4, 5, 6)
    assert plant.dt == 0.0005 and plant.plant.params.J == 0.02
    d0 = emulator_config_of(default_config())
    assert isinstance(wheel_plant(d0).body, BlockedWheel)
    assert build_drives(d0)[2].params.timeout_action is DriveMode.HOLD


# --------------------------------------------------------------------------- timing


def test_sync_is_answered_at_once_with_the_sample_at_sync_time() -> None:
    # plant time 0 is the first SYNC (half a plant step before it, against jitter)
    script = [(10 * MS, sync(1)), (25_300_000, sync(2)), (29_800_000, sync(3)),
              (40_400_000, sync(4))]
    emu, bus, s = emulate(script, 0.05)
    fb = feedback(bus)
    assert len(fb) == 24
    by_sync = {}
    for t, f in fb:
        by_sync.setdefault(f.sync, set()).add((t, f.sample_time_us))
    # answered at the very instant the SYNC arrived, sampled at the plant step of that moment
    assert by_sync == {1: {(10 * MS, 0)}, 2: {(25_300_000, 15_000)},
                       3: {(29_800_000, 20_000)}, 4: {(40_400_000, 30_000)}}
    assert s["syncs_answered"] == 4 and s["plant_steps"] == 40
    assert s["plant_time_s"] == pytest.approx(0.04)
    assert abs(emu.plant.t - 0.04) < 1e-9


def test_the_step_grid_is_centred_on_the_typical_sync_arrival() -> None:
    # the first SYNC comes 0.4 ms early compared with the others; after 11 SYNCs the grid
    # is re-centred, so that later SYNCs 0.45 ms late still sample at the nominal step
    script = [(10 * MS, sync(0))]
    script += [((10 * k + 10) * MS + 400_000, sync(k)) for k in range(1, 20)]
    script += [((10 * k + 10) * MS + 850_000, sync(k)) for k in range(20, 25)]
    _emu, bus, s = emulate(script, 0.27)
    samples = {f.sync: f.sample_time_us for _, f in feedback(bus, 1)}
    assert samples == {k: 10_000 * k for k in range(25)}
    assert s["anchor_shift_us"] == 400.0
    assert s["answer_us"]["max"] == 0.0  # fake clock: no time passes while answering
    # recorded after the re-centring: SYNCs mid-step, and the late ones 0.45 ms later
    assert s["sample_lag_us"]["median"] == 500.0 and s["sample_lag_us"]["max"] == 950.0


def test_the_plant_steps_in_1ms_locked_to_the_clock_after_the_first_sync() -> None:
    emu, _bus, s = emulate([(5 * MS, sync(0))], 0.0555)
    assert s["plant_steps"] == 51 and s["catch_ups"] == 0  # floor(55.5 - 5 + 0.5)
    assert abs(emu.plant.t - 0.051) < 1e-9


def test_before_the_first_sync_the_plants_rest_and_the_drives_are_pre_operational() -> None:
    _emu, bus, s = emulate([], 0.35)
    assert s["plant_steps"] == 0 and s["syncs_answered"] == 0
    hb = [(t, f) for t, f in bus.sent if isinstance(f, Heartbeat)]
    assert len(hb) == 6 * 4 and {f.state for _, f in hb} == {HB_PRE_OPERATIONAL}
    assert sorted({t // MS for t, _ in hb}) == [0, 100, 200, 300]


def test_a_command_is_applied_at_the_next_sync() -> None:
    script = [(10 * MS, sync(1)), (11 * MS, command(2, 3.0, 1)), (20 * MS, sync(2))]
    emu, _bus, _s = emulate(script, 0.015)
    d = emu.drives[2]
    assert d.pending is not None and d.pending.torque == 3.0
    assert d.applied.torque == 0.0 and not d.applied.enable  # not before the next SYNC
    emu2, _, s2 = emulate(script, 0.025)
    assert emu2.drives[2].applied.torque == 3.0 and emu2.drives[2].applied.enable
    assert emu2.drives[1].applied.torque == 0.0
    assert s2["commands_taken"] == 1


def _closed_loop_script(stop_ms: int, until_ms: int, junk: bool = False) -> list:
    """SYNC every 10 ms; after each, a valid torque command to every drive until stop_ms."""
    script = []
    for k, t in enumerate(range(10, until_ms, 10)):
        script.append((t * MS, sync(k & 0xFF)))
        if t < stop_ms:
            script += [(t * MS + 500_000, command(n, 1.0, k)) for n in range(1, 7)]
        elif junk:  # not valid torque commands: must not feed the watchdog
            cmd_id = A.command[1].frame_id
            script += [
                (t * MS + 500_000, can.Message(arbitration_id=cmd_id, data=b"\x01\x02",
                                               is_extended_id=False)),
                (t * MS + 600_000, can.Message(arbitration_id=A.telemetry[1].frame_id,
                                               data=bytes(8), is_extended_id=False)),
            ]
    return script


@pytest.mark.parametrize("junk", [False, True], ids=["silence", "only-invalid-commands"])
def test_command_timeout_engages_hold_when_valid_commands_stop(junk: bool) -> None:
    emu, bus, s = emulate(_closed_loop_script(200, 400, junk), 0.4)
    timeout = emulator_config_of(default_config()).drive.command_timeout
    last_cmd = 190.5 * MS
    fb1 = feedback(bus, 1)
    first_to = next(t for t, f in fb1 if f.status & STATUS_TIMEOUT)
    # engaged in plant time command_timeout after the last valid command (which the plant
    # dates to its last whole 1 ms step), visible at the next SYNC: within one tick
    dt = emulator_config_of(default_config()).step(PLANT_DT) * 1e9
    assert last_cmd + timeout * 1e9 - dt <= first_to <= last_cmd + timeout * 1e9 + 10 * MS
    assert all(not f.status & STATUS_TIMEOUT for t, f in fb1 if t < first_to)
    assert all(f.status & STATUS_TIMEOUT and f.status & STATUS_ENABLED  # hold is powered
               for t, f in fb1 if t >= first_to)
    hb = [(t, f) for t, f in bus.sent if isinstance(f, Heartbeat) and f.node == 1]
    # plant time 0 is half a plant step before the first SYNC (10 ms)
    assert [t / MS for t, _ in hb] == [0, 10, 109.5, 209.5, 309.5]
    assert [f.state for _, f in hb] == [HB_PRE_OPERATIONAL] + [HB_OPERATIONAL] * 3 + [
        HB_TIMEOUT_HOLD]
    assert all(emu.drives[n].timed_out for n in range(1, 7))
    if junk:
        assert s["dropped"] == 20  # the malformed commands; other ids are not ours
    # the wheel holds: the encoder stops once the hold has settled
    counts = [f.count for t, f in fb1 if t >= first_to + 100 * MS]
    assert max(counts) - min(counts) <= 2


def test_heartbeats_every_heartbeat_period_of_plant_time() -> None:
    script = [(t * MS, sync(t // 10)) for t in range(30, 400, 10)]
    _emu, bus, _s = emulate(script, 0.4)
    hb = [(t / MS, f.state) for t, f in bus.sent if isinstance(f, Heartbeat) and f.node == 2]
    # pre-operational until the first SYNC (30 ms), then every 100 ms of plant time, which
    # starts half a plant step before that SYNC
    assert [t for t, _ in hb] == [0, 30, 129.5, 229.5, 329.5]
    assert hb[0][1] == HB_PRE_OPERATIONAL
    assert len([f for _, f in bus.sent if isinstance(f, Heartbeat)]) == 6 * 5


def test_silence_window_drops_one_drives_feedback() -> None:
    script = [(t * MS, sync(t // 10)) for t in range(10, 200, 10)]
    _emu, bus, s = emulate(script, 0.2, silence=[(3, 0.05, 0.1)])
    t3 = [t // MS for t, _ in feedback(bus, 3)]
    assert t3 == [t for t in range(10, 200, 10) if not 50 <= t < 100]
    assert len(feedback(bus, 2)) == 19 and s["silenced"] == 5
    with pytest.raises(ValueError, match="silence"):
        RealtimeEmulator(default_config(), ScriptBus(FakeClock(), []), silence=[(3, 0.2, 0.1)])


def test_nodes_subset() -> None:
    emu, bus, _s = emulate([(10 * MS, sync(0))], 0.02, nodes=(1, 2))
    assert sorted(f.node for _, f in feedback(bus)) == [1, 2] and sorted(emu.drives) == [1, 2]


def test_send_errors_are_counted_not_raised() -> None:
    clock = FakeClock()
    bus = ScriptBus(clock, [(10 * MS, sync(0))])

    def boom(msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("ENOBUFS")

    bus.send = boom  # type: ignore[method-assign]
    s = RealtimeEmulator(default_config(), bus, clock).run(0.02)
    # pre-operational heartbeats at 0, feedback, plant truth and the first heartbeats at the
    # SYNC
    assert s["send_errors"] == 4 * 6 and s["frames_sent"] == 0 and s["syncs_answered"] == 1


def test_plant_truth_follows_each_syncs_feedback() -> None:
    """After a SYNC's six feedback frames, one PLANT_TRUTH per drive with the plant's own
    figures (simulation only); --no-truth sends none."""
    from stickslip_fw.wire.frames import PlantTruth

    for truth in (True, False):
        clock = FakeClock()
        bus = ScriptBus(clock, [(10 * MS, sync(0)), (20 * MS, sync(1))])
        emu = RealtimeEmulator(default_config(), bus, clock, truth=truth)
        emu.run(0.03)
        frames = [f for _, f in bus.sent]
        got = [f for f in frames if isinstance(f, PlantTruth)]
        if not truth:
            assert got == []
            continue
        assert [f.node for f in got] == [1, 2, 3, 4, 5, 6] * 2
        kinds = [type(f).__name__ for f in frames if not isinstance(f, Heartbeat)]
        assert kinds == (["Feedback"] * 6 + ["PlantTruth"] * 6) * 2  # truth after feedback
        for f in got[6:]:
            s = emu.plant.truth(f.node)
            assert f.slip_distance == pytest.approx(s.slip_distance, abs=1e-5)
            assert f.contact_work == pytest.approx(s.contact_work, abs=1e-4)


# --------------------------------------------------------------------------- real time


def test_closed_loop_in_real_time_with_the_daemon() -> None:
    """Daemon (main thread) and emulator (thread) on one virtual channel, wall clock."""
    channel = f"emu-{uuid.uuid4().hex}"
    cfg = config_from_dict({"bus": {"interface": "virtual", "channel": channel},
                            "rt": {"priority": 0, "cpus": [], "mlockall": False,
                                   "gc_freeze": False},
                            # the single wheel of Sect. 4.1 with the paper's controllers
                            "traction": {"variant": "literal", "k_i": 4.0, "alpha_max": 1.0},
                            "velocity": {"kp": 3.0, "ki": 30.0}})
    ebus = can.Bus(interface="virtual", channel=channel)
    dbus = can.Bus(interface="virtual", channel=channel)
    emu = RealtimeEmulator(cfg, ebus)
    stop = threading.Event()
    out: dict[str, Any] = {}
    th = threading.Thread(target=lambda: out.update(emu.run(stop_event=stop)))
    th.start()
    try:
        s = Daemon(cfg, dbus, rt=False).run(duration=0.5)
    finally:
        stop.set()
        th.join(5)
        ebus.shutdown()
        dbus.shutdown()
    assert s["ticks"] + s["skipped"] == 50  # every deadline a tick or a counted skip
    # threads share the GIL, so an answer can miss its collect phase: every stale tick must
    # be such a late answer, which the daemon counts (the last tick's may land after the loop)
    stale = sum(s["stale_ticks"].values())
    # (or only during the shutdown, which counts the loop answers it reads)
    late = s["late_feedback"] + s["shutdown"]["late_loop_answers"]
    assert stale <= late + 6 * out["syncs_ignored"] + 6, (
        s["stale_ticks"], s["late_feedback"], s["shutdown"], out["syncs_ignored"])
    # + the two shutdown SYNCs; one read right after a stall of the emulator's thread looks
    # sooner than a quarter period and is ignored (counted)
    assert out["syncs_answered"] + out["syncs_ignored"] == s["ticks"] + 2
    assert out["commands_taken"] == 6 * s["ticks"] + 12
    assert s["shutdown"]["disabled_confirmed"] == [1, 2, 3, 4, 5, 6]
    # the velocity-controlled front wheels turn, at about v_ref / r = 1 rad/s
    assert out["drives"]["1"]["theta"] > 0.1


# --------------------------------------------------------------------------- CLI


def test_emulate_cli_runs_and_prints_a_summary(tmp_path: Path) -> None:
    cfgp = tmp_path / "robot.toml"
    cfgp.write_text(f'[bus]\ninterface = "virtual"\nchannel = "cli-{uuid.uuid4().hex}"\n')
    stats = tmp_path / "emu.json"
    r = CliRunner().invoke(EMULATE_COMMANDS[0], ["--config", str(cfgp), "--plant", "wheel",
                                                "--duration", "0.2", "--stats-json", str(stats)])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["stop_reason"] == "duration" and s["frames_sent"] >= 12  # heartbeats
    assert s["plant_steps"] == 0  # no SYNC: the plants rest
    assert json.loads(stats.read_text())["plant_steps"] == s["plant_steps"]


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--silence", "3@1.5"], "expected NODE@FROM-TO"),
        (["--silence", "9@0-1"], "need a node 1..6"),
        (["--nodes", "1,7"], "node ids must be distinct, in 1..6"),
        (["--plant", "robot"], "Invalid value for '--plant'"),
        (["--duration", "0"], "Invalid value for '--duration'"),
        (["--interface", "udp_multicast"], "udp_multicast refused"),
    ],
)
def test_emulate_cli_bad_input_is_one_clear_error(args: list[str], expected: str) -> None:
    r = CliRunner().invoke(EMULATE_COMMANDS[0], args)
    assert r.exit_code != 0
    errs = [ln for ln in r.output.splitlines() if ln.startswith("Error")]
    assert len(errs) == 1 and expected in errs[0], r.output


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--require-rt", "--no-rt"], "exclude each other"),
        (["--controller", "pid"], "Invalid value for '--controller'"),
        (["--interface", "udp_multicast"], "udp_multicast refused"),
        (["--interface", "socketcan", "--channel", "vcan_missing0"], "socketcan"),
        (["--trace", "/nonexistent/dir/t.csv"], "does not exist"),
    ],
)
def test_run_cli_bad_input_is_one_clear_error(args: list[str], expected: str) -> None:
    r = CliRunner().invoke(RUN_COMMANDS[0], args)
    assert r.exit_code != 0
    errs = [ln for ln in r.output.splitlines() if ln.startswith("Error")]
    assert len(errs) == 1 and expected in errs[0], r.output


def test_run_cli_bad_config_is_one_clear_error(tmp_path: Path) -> None:
    p = tmp_path / "robot.toml"
    p.write_text("[traction]\nalpha_max = -2.0\n")
    r = CliRunner().invoke(RUN_COMMANDS[0], ["--config", str(p)])
    assert r.exit_code == 1
    assert r.output.strip() == (f"Error: {p}: [traction] alpha_max: must be > alpha_min (-0.7), "
                                "got -2.0")


def test_run_cli_on_a_virtual_bus(tmp_path: Path) -> None:
    cfgp = tmp_path / "robot.toml"
    cfgp.write_text('[bus]\ninterface = "virtual"\n[rt]\npriority = 0\ncpus = []\n'
                    'mlockall = false\ngc_freeze = false\n')
    trace = tmp_path / "t.csv"
    r = CliRunner().invoke(RUN_COMMANDS[0], ["--config", str(cfgp), "--channel",
                                            f"cli-{uuid.uuid4().hex}", "--duration", "0.1",
                                            "--controller", "velocity", "--trace", str(trace)])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    # every deadline of the 0.1 s grid a tick or a counted skip (a loaded host skips)
    assert s["ticks"] + s["skipped"] == 10 and set(s["controllers"].values()) == {"velocity"}
    assert s["stale_ticks"]["1"] == s["ticks"]  # nobody answers on this channel
    assert len(trace.read_text().splitlines()) == 1 + 6 * s["ticks"]
