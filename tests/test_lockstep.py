"""Lockstep runs: determinism, the one-tick command delay, frames through the DBC."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from stickslip_fw.runtime.trace import SIM_COLUMNS, read_trace, write_trace
from stickslip_sim.harness.lockstep import WheelScenario, run_wheel


def test_same_run_twice_gives_byte_identical_traces(tmp_path: Path) -> None:
    scn = WheelScenario(duration=3.0)
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    ra = run_wheel("traction", scn)
    rb = run_wheel("traction", scn)
    write_trace(a, ra.columns, ra.rows)
    write_trace(b, rb.columns, rb.rows)
    assert a.read_bytes() == b.read_bytes()
    assert len(ra.rows) == 300


def test_trace_has_contract_columns_and_state_semantics(tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    for ctl in ("traction", "velocity"):
        r = run_wheel(ctl, WheelScenario(duration=0.5))
        write_trace(p, r.columns, r.rows)
        cols = read_trace(p)
        assert tuple(cols) == SIM_COLUMNS
        assert float(cols["t"][1]) == pytest.approx(0.01)
        if ctl == "traction":
            assert set(cols["state"]) <= {"2", "3"}
        else:
            assert set(cols["state"]) == {""}


def test_torque_ramp_matches_eq15_while_stuck() -> None:
    """Stuck wheel: the commanded torque rises by k_i*dt per tick from X_0."""
    r = run_wheel("traction", WheelScenario(duration=0.3))
    torques = [row[5] for row in r.rows]
    assert torques[:5] == pytest.approx([0.04, 0.08, 0.12, 0.16, 0.20], abs=1e-9)


def test_plant_sees_command_one_tick_later() -> None:
    """The torque commanded at tick k is the torque applied over [t_{k+1}, t_{k+2})."""
    from stickslip_fw.node import WheelSetup
    from stickslip_sim.harness.lockstep import LockstepRunner

    scn = WheelScenario(duration=0.1)
    runner = LockstepRunner([WheelSetup(2, "traction")], scn.wheels((2,)))
    applied = []
    for _ in range(6):
        runner.tick()
        applied.append(runner.plant.state(2).torque)
    cmds = [row[5] for row in runner.rows]
    # after tick k the plant has run one period with the command of tick k-1
    assert applied[0] == 0.0
    for k in range(1, 6):
        assert applied[k] == pytest.approx(cmds[k - 1], abs=1e-3)  # DBC resolution 1 mNm


def test_traction_stays_within_friction_band_most_of_the_time() -> None:
    """Invariant of the paper's claim: T in [mu_k N, mu_s N] once the wheel broke away."""
    r = run_wheel("traction", WheelScenario(duration=10.0))
    m = r.metrics[2]
    assert m.band_fraction > 0.8
    assert math.isfinite(m.slip_distance)
    assert r.dropped == 0


def test_frames_go_through_the_bus() -> None:
    r = run_wheel("velocity", WheelScenario(duration=1.0))
    # per tick: SYNC, 1 feedback, 1 command, 1 telemetry, 1 status; heartbeats every 100 ms;
    # CTRL_REJECTS every 10th tick
    assert r.frames == 100 * 5 + 10 + 10
