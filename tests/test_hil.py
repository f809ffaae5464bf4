"""Hardware-in-the-loop: daemon, drive emulator and bus logger as three OS processes.

On vcan0 where the kernel has it, else on udp_multicast inside a private network
namespace created for the test (needs root or unprivileged user namespaces). One
60 s traction-control run is shared by the tests of this module; the same
scenario is run in lockstep and compared.

What the host's timing decides is measured in the same run and judged by it: the run over the
bus must be the lockstep run command for command up to the first tick the host disturbed (a
skipped deadline, a late answer, a sample off the lockstep grid: ``undisturbed_ticks``), and
the rest is checked by invariants (the deadline grid, stale ticks as counted late answers,
eq. 15, the ramps).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from hil_env import by_tick, not_stepped, run_hil, threshold_switches, undisturbed_ticks
from stickslip_dbc import dbc_path
from stickslip_fw.core.params import TractionParams

pytestmark = pytest.mark.hil  # a 60 s run: `make hil`

DURATION = 60.0
TRACTION_WHEELS = (2, 3, 5, 6)


@pytest.fixture(scope="module")
def hil(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return run_hil(tmp_path_factory.mktemp("hil"), DURATION, "traction", dbc_path())


def _telemetry(res: dict[str, Any], wheel: int) -> list[dict[str, float]]:
    fid = 0x690 + wheel  # CTRL_TELEMETRY_n (the id plan: off the CANopen ids)
    return [sig for _, i, sig in res["decoded"] if i == fid]


def _commands(res: dict[str, Any], wheel: int) -> list[dict[str, float]]:
    fid = 0x200 + wheel
    return [sig for _, i, sig in res["decoded"] if i == fid]


def test_no_frame_lost_in_the_logger(hil: dict[str, Any]) -> None:
    assert hil["frames_logged"] == hil["frames_sent"]
    assert hil["frames_logged"] > DURATION * 100 * 19  # 19+ frames per tick


def test_bus_log_decodes_with_cantools(hil: dict[str, Any]) -> None:
    names = {i for _, i, _ in hil["decoded"]}
    assert 0x080 in names and all(0x180 + n in names for n in range(1, 7))
    syncs = [s for _, i, s in hil["decoded"] if i == 0x080]
    # one per tick, plus the SYNCs after the shutdown commands (drives apply at SYNC)
    assert len(syncs) == hil["daemon"]["ticks"] + hil["daemon"]["shutdown"]["syncs_sent"]
    assert hil["daemon"]["shutdown"]["disabled_confirmed"] == [1, 2, 3, 4, 5, 6]


def test_loop_kept_its_period_and_every_drive_answered(hil: dict[str, Any]) -> None:
    d = hil["daemon"]
    info = {k: d.get(k) for k in ("ticks", "overruns", "skipped", "stale_ticks", "send_errors",
                                  "late_feedback", "lateness_us", "stop_reason")}
    # absolute deadlines: every 10 ms boundary of the run is either a tick or a deadline the
    # scheduler skipped (and counted) after a stall; drift or bursts would be a bug
    assert d["ticks"] + d["skipped"] == pytest.approx(DURATION * 100, abs=2), info
    assert d["skipped"] <= d["overruns"], info
    # the emulator answered every SYNC; a stale tick is an answer that came after the collect
    # phase, which the daemon counts, in the loop or in the shutdown (the last tick's may
    # land after the shutdown ended)
    # (one read right after a stall of the emulator looks sooner than a quarter period: it is
    # ignored and counted)
    emu = hil["emulator"]
    assert emu["syncs_answered"] + emu["syncs_ignored"] == (
        d["ticks"] + d["shutdown"]["syncs_sent"]), info
    late = d["late_feedback"] + d["shutdown"]["late_loop_answers"]
    assert sum(d["stale_ticks"].values()) <= late + 6 * emu["syncs_ignored"] + 6, info
    assert d["send_errors"] == 0, info


def test_torque_ramps_at_k_i_and_k_d(hil: dict[str, Any]) -> None:
    """Every step of a traction wheel's command is +k_i T or -k_d T, or 0 on a stale tick
    (the last command is held), at the DBC's resolution."""
    p = TractionParams()
    step_up, step_down = p.k_i * p.period, -p.k_d * p.period
    held = not_stepped(hil)  # stale, first after a loop gap, drive watchdog hold (+1 tick)
    n = 0
    for k, (a, b) in enumerate(itertools.pairwise(by_tick(hil)[: hil["daemon"]["ticks"]]),
                               start=1):
        for w in TRACTION_WHEELS:
            ca = next(s for i, s in a if i == 0x200 + w)
            cb = next(s for i, s in b if i == 0x200 + w)
            hold = w in held[k]
            allowed = (step_up, step_down, 0.0) if hold else (step_up, step_down)
            dq = cb["torque"] - ca["torque"]
            assert min(abs(dq - x) for x in allowed) < 1.5e-3, (k, w, dq, hold)
            n += 1
    assert n >= len(TRACTION_WHEELS) * (hil["daemon"]["ticks"] - 1)


def test_state_switches_at_the_thresholds(hil: dict[str, Any]) -> None:
    """Literal eq. 15: st_{k+1} = 2 iff a_k > alpha_max, 3 iff a_k < alpha_min, else st_k."""
    p = TractionParams()
    tel = [_telemetry(hil, w) for w in TRACTION_WHEELS]
    assert threshold_switches(tel, p.alpha_max, p.alpha_min) > 8  # breaks away, re-ramps



def test_real_time_agrees_with_lockstep(hil: dict[str, Any]) -> None:
    """Same config, same plant: up to the first tick the host disturbed, every torque command
    over the bus is the lockstep run's (at the DBC's 0.001 Nm) and the plant's slip (its
    PLANT_TRUTH frames) is lockstep's (at their 1e-5 m). An idle host leaves all 6000 ticks
    undisturbed; a loaded one fewer, which the run itself measures."""
    from stickslip_fw.config import load_config, wheel_setups
    from stickslip_sim.config import build_drives, build_plant, emulator_config_of
    from stickslip_sim.harness.lockstep import LockstepRunner

    cfg = load_config(Path(__file__).resolve().parents[1] / "config" / "paper.toml")
    emu = emulator_config_of(cfg)
    ls = LockstepRunner(wheel_setups(cfg, "traction"), build_plant(emu), build_drives(emu),
                        cfg.loop.period).run(DURATION)
    n = undisturbed_ticks(hil)
    print(f"undisturbed ticks: {n} of {hil['daemon']['ticks']}")
    assert n >= 1
    ticks = by_tick(hil)
    rows = {w: [r for r in ls.rows if r[1] == w] for w in range(1, 7)}
    for k in range(n):
        got = {i - 0x200: s["torque"] for i, s in ticks[k] if 0x200 < i <= 0x206}
        want = {w: rows[w][k][5] for w in range(1, 7)}
        assert got == pytest.approx(want, abs=0.0006), (k, got, want)
    last = n - 1
    slip = {i - 0x6E0: s["slip_distance"] for i, s in ticks[last] if 0x6E0 < i <= 0x6E6}
    assert slip == pytest.approx({w: rows[w][last][11] for w in range(1, 7)}, abs=2e-5)
