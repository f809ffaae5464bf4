"""Drive model: encoder maths, clock, one-tick delay, watchdog/hold, torque limit.

Each test puts one drive in front of one single-wheel plant through the drive/plant seam
(:class:`Rig`: an :class:`IndependentWheels` plant and a :class:`DriveBank` of one drive).
"""

from __future__ import annotations

import itertools
import math

import pytest
from stickslip_fw.wire.drive_status import (
    STATUS_ENABLED,
    STATUS_FAULT,
    STATUS_TIMEOUT,
    STATUS_TORQUE_LIMITED,
)
from stickslip_sim.drives.model import (
    DriveBank,
    DriveFeedback,
    DriveMode,
    DriveModel,
    DriveParams,
    wrap_int32,
)
from stickslip_sim.plants.base import IndependentWheels
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.plants.wheel import (
    NormalForce,
    QuarterVehicle,
    WheelParams,
    WheelPlant,
    WheelState,
)

TICK = 0.01  # [s] controller period
CPR = 160_000
TWO31 = 2**31


def ref_wrap(x: int) -> int:
    """Independent int32 wrap (Python modulo)."""
    return (x + TWO31) % (2 * TWO31) - TWO31


class Rig:
    """One drive (node 1) in front of one wheel: what the emulator node does, without a bus."""

    def __init__(self, plant: WheelPlant, params: DriveParams | None = None,
                 state: WheelState | None = None) -> None:
        self.wheels = IndependentWheels(plant, (1,), states=None if state is None else {1: state})
        self.drive = DriveModel(params, self.wheels.t)
        self.bank = DriveBank(self.wheels, {1: self.drive})

    def __getattr__(self, name: str) -> object:  # the drive's inspection API
        return getattr(self.drive, name)

    @property
    def plant_state(self) -> WheelState:
        return self.wheels.state(1)

    @property
    def t(self) -> float:
        return self.wheels.t

    def count(self) -> int:
        return self.drive.count(self.wheels.theta(1))

    def on_sync(self, t: float | None = None) -> DriveFeedback:
        return self.bank.sync(t)[1]

    def set_command(self, torque: float, enable: bool, mode: int) -> bool:
        return self.bank.command(1, torque, enable, mode)

    def advance(self, duration: float) -> WheelState:
        self.bank.advance(duration)
        return self.plant_state


def blocked_plant(j: float = 0.06) -> WheelPlant:
    return WheelPlant(WheelParams(J=j), FrictionParams(), NormalForce(amplitude=0.0))


def slope_plant() -> WheelPlant:
    """Quarter vehicle with a 30 N load: with zero torque it rolls backwards."""
    return WheelPlant(
        WheelParams(), FrictionParams(), NormalForce(amplitude=0.0),
        QuarterVehicle(f_load=30.0, c_load=0.0),
    )


def tick(
    drive: Rig, torque: float | None, mode: int = 0, enable: bool = True
) -> DriveFeedback:
    """One lockstep controller tick: SYNC (sample + apply), command, then 10 ms of plant."""
    fb = drive.on_sync()
    if torque is not None:
        assert drive.set_command(torque, enable, mode)
    drive.advance(TICK)
    return fb


# ------------------------------------------------------------------ encoder


def test_wrap_int32() -> None:
    for x in (0, 1, -1, TWO31 - 1, TWO31, -TWO31, -TWO31 - 1, 5 * TWO31 + 7, -(7 * TWO31) - 3):
        assert wrap_int32(x) == ref_wrap(x)
    assert wrap_int32(TWO31) == -TWO31
    assert wrap_int32(-TWO31 - 1) == TWO31 - 1


def test_count_quantisation() -> None:
    plant = blocked_plant()
    drive = Rig(plant)
    one = 2 * math.pi / CPR  # [rad] one count
    for theta in (0.0, 1e-6, 0.999 * one, 1.001 * one, 1.0, -1e-6, -1.0, 2 * math.pi):
        d = Rig(plant, state=plant.initial_state(theta=theta))
        expected = math.floor(theta / (2 * math.pi) * CPR)
        assert d.on_sync().count == expected
    assert drive.on_sync().count == 0
    one_rev = Rig(plant, state=plant.initial_state(theta=2 * math.pi))
    assert one_rev.on_sync().count == CPR
    assert Rig(plant, state=plant.initial_state(theta=-1e-9)).count() == -1


def test_counts_follow_the_plant_angle() -> None:
    drive = Rig(blocked_plant())
    for _ in range(50):
        fb = drive.on_sync()  # samples the angle the plant has now
        assert fb.count == math.floor(drive.plant_state.theta / (2 * math.pi) * CPR)
        drive.set_command(8.0, True, 0)  # slipping: the wheel spins up
        drive.advance(TICK)
    assert drive.plant_state.theta > 5.0


@pytest.mark.parametrize(("offset", "torque"), [(TWO31 - 1 - 50_000, 8.0), (-TWO31 + 50_000, -8.0)])
def test_count_wraps_at_both_int32_ends(offset: int, torque: float) -> None:
    drive = Rig(blocked_plant(), DriveParams(count_offset=offset))
    counts, thetas = [], []
    for _ in range(100):
        counts.append(drive.on_sync().count)
        thetas.append(drive.plant_state.theta)
        drive.set_command(torque, True, 0)
        drive.advance(TICK)
    assert counts[0] == offset
    assert all(-TWO31 <= c <= TWO31 - 1 for c in counts)
    jumps = sum(1 for a, b in itertools.pairwise(counts) if abs(b - a) > TWO31)
    assert jumps == 1  # crossed the int32 end exactly once
    # every sample is offset + floor(angle), wrapped; wrapped differences give the motion
    for c, th in zip(counts, thetas, strict=True):
        assert c == ref_wrap(offset + math.floor(th / (2 * math.pi) * CPR))
    total = sum(ref_wrap(b - a) for a, b in itertools.pairwise(counts))
    assert total == math.floor(thetas[-1] / (2 * math.pi) * CPR)
    assert abs(total) > 50_000 and math.copysign(1, total) == math.copysign(1, torque)


def test_count_offset_wraps_on_construction() -> None:
    plant = blocked_plant()
    d = Rig(plant, DriveParams(count_offset=TWO31 + 5))
    assert d.count() == -TWO31 + 5


# ------------------------------------------------------------------ clock


def test_timestamp_is_plant_time_in_us() -> None:
    drive = Rig(blocked_plant())
    stamps = [tick(drive, 0.0).sample_time_us for _ in range(5)]
    assert stamps == [0, 10_000, 20_000, 30_000, 40_000]


def test_timestamp_wraps_at_20_bits() -> None:
    start = (1 << 20) - 25_000
    drive = Rig(blocked_plant(), DriveParams(time_offset_us=start))
    stamps = [tick(drive, 0.0).sample_time_us for _ in range(6)]
    assert stamps[0] == start
    assert all(0 <= s < (1 << 20) for s in stamps)
    assert stamps[3] == (start + 30_000) - (1 << 20)  # wrapped
    deltas = [(b - a) & ((1 << 20) - 1) for a, b in itertools.pairwise(stamps)]
    assert deltas == [10_000] * 5


def test_on_sync_advances_to_t_and_refuses_the_past() -> None:
    drive = Rig(blocked_plant())
    fb = drive.on_sync(0.02)
    assert drive.t == pytest.approx(0.02)
    assert fb.sample_time_us == 20_000
    with pytest.raises(ValueError, match=r"^t:"):
        drive.on_sync(0.01)


# ------------------------------------------------------------------ one-tick delay


def test_command_applies_from_the_next_sync_only() -> None:
    drive = Rig(blocked_plant())
    drive.on_sync()  # sync 0
    assert drive.set_command(3.0, True, DriveMode.TORQUE)
    assert drive.pending is not None and drive.applied.torque == 0.0
    drive.advance(TICK)
    # during the tick after the command was set, the plant still saw the old torque
    assert drive.plant_state.torque == 0.0
    assert drive.plant_state.work_in == 0.0
    fb1 = drive.on_sync()  # sync 1: 3 Nm becomes the applied command
    assert fb1.status & STATUS_ENABLED == 0  # sampled before the switch
    assert drive.applied.torque == 3.0 and drive.pending is None
    assert drive.set_command(5.0, True, DriveMode.TORQUE)
    drive.advance(TICK)
    assert drive.plant_state.torque == 3.0  # not yet 5
    fb2 = drive.on_sync()
    assert fb2.status & STATUS_ENABLED
    drive.advance(TICK)
    assert drive.plant_state.torque == 5.0


def test_latest_command_before_sync_wins() -> None:
    drive = Rig(blocked_plant())
    drive.on_sync()
    drive.set_command(1.0, True, 0)
    drive.set_command(2.0, True, 0)
    drive.on_sync()
    assert drive.applied.torque == 2.0


def test_disable_and_freewheel_give_zero_torque() -> None:
    cases = ((False, DriveMode.TORQUE), (True, DriveMode.FREEWHEEL), (False, DriveMode.HOLD))
    for enable, mode in cases:
        drive = Rig(blocked_plant())
        drive.on_sync()
        drive.set_command(4.0, enable, mode)
        drive.on_sync()
        drive.advance(TICK)
        assert drive.plant_state.torque == 0.0


# ------------------------------------------------------------------ limits


@pytest.mark.parametrize(
    ("cmd", "applied"), [(15.0, 10.0), (-15.0, -10.0), (10.0, 10.0), (-9.5, -9.5)]
)
def test_torque_limit_clamps_and_flags(cmd: float, applied: float) -> None:
    drive = Rig(blocked_plant())
    tick(drive, cmd)
    fb = tick(drive, cmd)  # cmd applied during this tick
    fb2 = drive.on_sync()
    assert drive.plant_state.torque == applied
    assert fb.status & STATUS_TORQUE_LIMITED == 0  # nothing limited before it was applied
    assert bool(fb2.status & STATUS_TORQUE_LIMITED) == (abs(cmd) > 10.0)


def test_limit_flag_clears_after_a_sync_without_limiting() -> None:
    drive = Rig(blocked_plant())
    tick(drive, 20.0)
    tick(drive, 1.0)  # 20 applied in this tick
    fb = tick(drive, 1.0)  # 1 applied in this tick
    fb2 = tick(drive, 1.0)
    assert fb.status & STATUS_TORQUE_LIMITED
    assert fb2.status & STATUS_TORQUE_LIMITED == 0


# ------------------------------------------------------------------ watchdog and hold


def run_then_stop(
    action: DriveMode, stop_after: int = 50, total: int = 250
) -> tuple[Rig, list[DriveFeedback], float]:
    """Command 2.5 Nm for ``stop_after`` ticks, then only SYNCs; x [m] when it stopped."""
    drive = Rig(slope_plant(), DriveParams(timeout_action=action))
    feedback = []
    x_stop = 0.0
    for k in range(total):
        feedback.append(tick(drive, 2.5 if k < stop_after else None))
        if k == stop_after:
            x_stop = drive.plant_state.x
    return drive, feedback, x_stop


def test_timeout_engages_hold_and_the_wheel_does_not_roll_away() -> None:
    drive, fbs, x_stop = run_then_stop(DriveMode.HOLD)
    st = drive.plant_state
    # the last command was set at tick 49 (t = 0.49 s); 50 ms later the hold engages
    assert all(fb.status & STATUS_TIMEOUT == 0 for fb in fbs[:54])
    assert all(fb.status & STATUS_TIMEOUT for fb in fbs[55:])
    assert all(fb.status & STATUS_ENABLED for fb in fbs[55:])  # hold is an active stage
    assert drive.timed_out
    # 2 s later the wheel stands still where the hold caught it. The body only creeps at
    # the velocity-based law's creep speed (mu(s) N = 30 N at s ~ 1.8 mm/s < v_s): the
    # friction model has no true stiction, the drive is not rolling.
    assert abs(st.omega) < 1e-6
    assert abs(st.v) < FrictionParams().v_s
    assert abs(st.x - x_stop) < 0.02
    assert abs(st.torque) < 10.0  # holding against 30 N * 0.06 m = 1.8 Nm, not saturated
    assert st.torque == pytest.approx(30.0 * 0.06 + 0.01 * st.omega, abs=0.05)


def test_freewheel_timeout_rolls_away() -> None:
    # the same scenario with the FREEWHEEL action: the load pulls the robot back, so the
    # hold test above can fail
    drive, fbs, x_stop = run_then_stop(DriveMode.FREEWHEEL)
    assert fbs[-1].status & STATUS_TIMEOUT
    assert fbs[-1].status & STATUS_ENABLED == 0
    assert drive.plant_state.x - x_stop < -0.5
    assert drive.plant_state.torque == 0.0


def test_timeout_time_is_measured_from_the_last_valid_command() -> None:
    drive = Rig(blocked_plant(), DriveParams(command_timeout=0.05))
    drive.on_sync()
    drive.advance(0.1)
    assert drive.timed_out  # watchdog runs from construction
    drive.set_command(1.0, True, 0)  # t = 0.1
    drive.on_sync()
    assert not drive.timed_out
    drive.advance(0.049)
    assert not drive.timed_out
    drive.advance(0.002)
    assert drive.timed_out
    assert drive.status() & STATUS_TIMEOUT


def test_hold_engages_mid_tick_at_the_deadline() -> None:
    # the watchdog is checked at every plant step: the hold engages at the step of the
    # deadline (35 ms), inside the 10 ms the owner advances
    drive = Rig(slope_plant(), DriveParams(command_timeout=0.035))
    drive.on_sync()
    drive.set_command(1.0, True, 0)  # t = 0
    drive.advance(0.03)
    assert not drive.timed_out
    drive.advance(0.01)  # deadline at 0.035 inside this call
    assert drive.timed_out
    assert drive.t == pytest.approx(0.04)
    assert drive.plant_state.torque > 0.0  # holding against the load, not freewheeling


def test_invalid_commands_do_not_feed_the_watchdog() -> None:
    drive = Rig(blocked_plant())
    for _ in range(3):
        tick(drive, 1.0)
    bads = ((math.nan, True, 0), (math.inf, True, 0), (1.0, True, 7), (1.0, "yes", 0),
            (1.0, True, True))
    for bad in bads:
        assert not drive.set_command(*bad)  # type: ignore[arg-type]
    assert drive.rejected_commands == 5
    for _ in range(10):
        drive.on_sync()
        drive.set_command(math.nan, True, 0)
        drive.advance(TICK)
    assert drive.timed_out


def test_new_valid_command_clears_the_timeout_at_the_next_sync() -> None:
    drive, _fbs, _ = run_then_stop(DriveMode.HOLD, stop_after=5, total=20)
    assert drive.timed_out
    assert drive.set_command(0.5, True, DriveMode.TORQUE)
    assert drive.timed_out  # still holding until the command takes effect
    fb = drive.on_sync()
    assert fb.status & STATUS_TIMEOUT  # sampled before the switch
    assert not drive.timed_out
    drive.advance(TICK)
    assert drive.plant_state.torque == 0.5
    assert drive.on_sync().status & STATUS_TIMEOUT == 0


def test_stale_pending_command_is_dropped_on_timeout() -> None:
    # the controller sent a command, then the SYNCs stopped: the drive holds, and the old
    # command must not take effect when SYNCs come back
    drive = Rig(slope_plant())
    tick(drive, 2.0)
    drive.on_sync()
    drive.set_command(9.0, True, 0)
    drive.advance(0.2)  # no SYNC for 200 ms
    assert drive.timed_out and drive.pending is None
    drive.on_sync()
    drive.advance(TICK)
    assert drive.timed_out
    assert drive.plant_state.torque != 9.0


@pytest.mark.parametrize("j", [0.005, 0.06, 0.2])
def test_commanded_hold_stops_a_spinning_wheel(j: float) -> None:
    plant = WheelPlant(
        WheelParams(J=j), FrictionParams(), NormalForce(amplitude=0.0),
        QuarterVehicle(f_load=30.0, c_load=0.0),
    )
    drive = Rig(plant)
    for _ in range(30):
        tick(drive, 9.0)
    assert drive.plant_state.omega > 5.0
    thetas = []
    for _ in range(300):
        tick(drive, 0.0, mode=DriveMode.HOLD)
        thetas.append(drive.plant_state.theta)
    st = drive.plant_state
    assert abs(st.omega) < 1e-3 and abs(st.v) < FrictionParams().v_s  # body creep only
    assert all(math.isfinite(x) for x in (st.theta, st.omega, st.x, st.v))
    # it braked to a stop and held there: no driving back to where the hold began
    # (only the static give of the PD against the 1.8 Nm load: 1.8 / 40 = 0.045 rad)
    assert max(thetas) - thetas[-1] < 0.1
    assert thetas[-1] - thetas[0] > 0.5  # it did have to brake over a distance


def test_fault_gives_zero_torque_and_status() -> None:
    drive = Rig(blocked_plant())
    tick(drive, 3.0)
    tick(drive, 3.0)
    drive.inject_fault()
    fb = tick(drive, 3.0)
    assert fb.status & STATUS_FAULT and not fb.status & STATUS_ENABLED
    assert drive.plant_state.torque == 0.0
    drive.clear_fault()
    tick(drive, 3.0)
    assert drive.plant_state.torque == 3.0


# ------------------------------------------------------------------ params


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"counts_per_rev": 0}, "counts_per_rev"),
        ({"counts_per_rev": 1.5}, "counts_per_rev"),
        ({"time_bits": 0}, "time_bits"),
        ({"time_offset_us": -1}, "time_offset_us"),
        ({"count_offset": 0.5}, "count_offset"),
        ({"torque_limit": 0.0}, "torque_limit"),
        ({"torque_limit": math.nan}, "torque_limit"),
        ({"command_timeout": -0.05}, "command_timeout"),
        ({"hold_kp": 0.0}, "hold_kp"),
        ({"hold_kd": math.inf}, "hold_kd"),
        ({"hold_latch_speed": 0.0}, "hold_latch_speed"),
        ({"timeout_action": DriveMode.TORQUE}, "timeout_action"),
        ({"timeout_action": 9}, "timeout_action"),
    ],
)
def test_params_validation_names_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}:"):
        DriveParams(**kwargs)  # type: ignore[arg-type]


def test_advance_validation() -> None:
    drive = Rig(blocked_plant())
    with pytest.raises(ValueError, match="duration"):
        drive.advance(-1.0)
    st = drive.plant_state
    assert drive.advance(0.0) is st


def test_disabled_drive_brakes_and_does_not_roll_away() -> None:
    """enable = False (the daemon's shutdown command): power stage off, holding brake on."""
    drive = Rig(slope_plant(), DriveParams(command_timeout=10.0))
    for _ in range(50):
        drive.set_command(2.5, True, int(DriveMode.TORQUE))
        drive.on_sync()
        drive.advance(0.01)
    x_stop = drive.plant_state.x
    for _ in range(200):  # 2 s of valid "disable" commands: the watchdog never fires
        drive.set_command(0.0, False, int(DriveMode.TORQUE))
        fb = drive.on_sync()
        drive.advance(0.01)
    assert not drive.timed_out
    assert fb.status & STATUS_ENABLED == 0
    assert abs(drive.plant_state.omega) < 1e-6
    assert abs(drive.plant_state.x - x_stop) < 0.02  # the load would pull it back > 0.5 m


def test_apply_now_acts_at_once_and_drops_the_pending_command() -> None:
    drive = Rig(blocked_plant())
    drive.on_sync()
    assert drive.set_command(2.0, True, 0)  # pending, for the next SYNC
    assert drive.drive.apply_now(0.0, True, int(DriveMode.HOLD))
    assert drive.applied.mode is DriveMode.HOLD and drive.pending is None
    drive.on_sync()
    assert drive.applied.mode is DriveMode.HOLD  # the stale pending command is gone
    drive.advance(0.2)  # the watchdog engages without commands ...
    assert drive.timed_out
    assert drive.drive.apply_now(0.0, False, int(DriveMode.HOLD))  # ... and a reaction ends it
    assert not drive.timed_out and drive.applied.enable is False
    before = drive.rejected_commands
    assert not drive.drive.apply_now(float("nan"), True, 0)
    assert not drive.drive.apply_now(1.0, True, 7)
    assert drive.rejected_commands == before + 2 and drive.applied.enable is False
