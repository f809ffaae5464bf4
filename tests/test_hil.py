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
from hil_env import (
    COMMAND_IDS,
    not_stepped,
    run_hil,
    split_end,
    threshold_switches,
    undisturbed_ticks,
)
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
    (the last command is held) or at a torque limit (the ramp clamped: telemetry's
    flag_limit; a run the host disturbed can ramp down to zero), at the DBC's resolution."""
    p = TractionParams()
    step_up, step_down = p.k_i * p.period, -p.k_d * p.period
    held = not_stepped(hil)  # stale, first after a loop gap, drive watchdog hold (+1 tick)
    n = 0
    for k, (a, b) in enumerate(itertools.pairwise(split_end(hil)[0]), start=1):
        for w in TRACTION_WHEELS:
            ca = next(s for i, s in a if i == 0x200 + w)
            cb = next(s for i, s in b if i == 0x200 + w)
            limit = next(s for i, s in b if i == 0x690 + w)["flag_limit"]
            hold = w in held[k] or bool(limit)
            allowed = (step_up, step_down, 0.0) if hold else (step_up, step_down)
            dq = cb["torque"] - ca["torque"]
            assert min(abs(dq - x) for x in allowed) < 1.5e-3, (k, w, dq, hold)
            n += 1
    assert n >= len(TRACTION_WHEELS) * (hil["daemon"]["ticks"] - 1)


def test_state_switches_at_the_thresholds(hil: dict[str, Any]) -> None:
    """Literal eq. 15: st_{k+1} = 2 iff a_k > alpha_max, 3 iff a_k < alpha_min, else st_k, on
    the ticks the controller stepped (not the priming tick after a loop gap, nor while the
    drive's watchdog held the wheel: a loaded host makes those)."""
    p = TractionParams()
    tel = [_telemetry(hil, w) for w in TRACTION_WHEELS]
    held = not_stepped(hil)
    stepped = [[w not in held[k] for k in range(len(t))] for w, t in zip(TRACTION_WHEELS, tel,
                                                                          strict=True)]
    # it breaks away and re-ramps
    assert threshold_switches(tel, p.alpha_max, p.alpha_min, stepped=stepped) > 8


def test_real_time_agrees_with_lockstep(hil: dict[str, Any]) -> None:
    """Same config, same plant: up to the first tick the host disturbed, every torque command
    over the bus is the lockstep run's (at the DBC's 0.001 Nm) and the plant's slip (its
    PLANT_TRUTH frames) is lockstep's (at their 1e-5 m). An idle host leaves all 6000 ticks
    undisturbed; a loaded one fewer, which the run itself measures. The comparison covers
    every control tick and none of the stop (``split_end``: the stop's zero torque goes out
    after the last control tick's commands, in its SYNC's group)."""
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
    ticks = split_end(hil)[0]
    rows = {w: [r for r in ls.rows if r[1] == w] for w in range(1, 7)}
    from stickslip_fw.runtime.scheduler import control_ticks

    # lockstep runs every deadline before the end: the daemon's control ticks and its skips
    assert n <= len(ticks) <= ls.ticks == len(rows[1]) == control_ticks(
        DURATION, round(cfg.loop.period * 1e9))
    for k in range(n):
        got = {i - 0x200: s["torque"] for i, s in ticks[k] if i in COMMAND_IDS}
        want = {w: rows[w][k][5] for w in range(1, 7)}
        assert got == pytest.approx(want, abs=0.0006), (k, got, want)
    last = n - 1
    slip = {i - 0x6E0: s["slip_distance"] for i, s in ticks[last] if 0x6E0 < i <= 0x6E6}
    assert slip == pytest.approx({w: rows[w][last][11] for w in range(1, 7)}, abs=2e-5)


def test_the_run_ends_at_its_last_control_tick(hil: dict[str, Any]) -> None:
    """The end of a run (docs/daemon.md), the same in the daemon's trace, over the bus and in
    lockstep: the daemon's ``ticks`` control ticks are its trace's ticks and the bus log's
    control ticks, one command per drive each, the trace's torques those commands; the last
    control tick is the last deadline before the end (lockstep runs exactly those deadlines);
    the stop is what follows: zero torque + disable to every drive once per stop SYNC, in no
    trace row. Fails if the stop's frame is counted as a control tick, or a control tick is
    lost (on either side), whatever the host's load: nothing here is timing."""
    from stickslip_fw.runtime.scheduler import control_ticks
    from stickslip_fw.runtime.trace import read_trace

    d = hil["daemon"]
    n = d["ticks"]
    period_ns = round(d["period_s"] * 1e9)
    grid = control_ticks(DURATION, period_ns)
    ticks, stop = split_end(hil)
    # the daemon's trace: n ticks of 6 rows, on the deadline grid before the end
    tr = read_trace(hil["trace"])
    ts = sorted({float(t) for t in tr["t"]})
    assert len(tr["t"]) == 6 * n and len(ts) == n, (len(tr["t"]), len(ts), n)
    idx = [round(t / d["period_s"]) for t in ts]
    assert idx[-1] <= grid - 1 and idx[-1] >= grid - 1 - d["skipped"], (idx[-1], grid)
    # over the bus: n control ticks, each one SYNC and one enabled command per drive, the
    # trace's torque for that tick (the DBC's 0.001 Nm)
    assert len(ticks) == n
    by_t: dict[float, dict[int, float]] = {}
    for t, w, q in zip(tr["t"], tr["wheel"], tr["torque"], strict=True):
        by_t.setdefault(float(t), {})[int(w)] = float(q)
    for k, (tick, t) in enumerate(zip(ticks, ts, strict=True)):
        assert tick[0][0] == 0x080 and sum(i == 0x080 for i, _ in tick) == 1, k
        cmds = {i - 0x200: s for i, s in tick if i in COMMAND_IDS}
        assert len(cmds) == sum(i in COMMAND_IDS for i, _ in tick) == 6, k
        assert all(s["enable"] for s in cmds.values()), k
        got = {w: s["torque"] for w, s in cmds.items()}
        assert got == pytest.approx(by_t[t], abs=0.0006), (k, got, by_t[t])
    # the stop: a zero torque, disabled command to every drive before each of its SYNCs
    sh = d["shutdown"]
    stop_cmds = [s for i, s in stop if i in COMMAND_IDS]
    assert sum(i == 0x080 for i, _ in stop) == sh["syncs_sent"] >= 1
    assert len(stop_cmds) == sh["commands_sent"] == 6 * sh["syncs_sent"]
    assert stop[0][0] in COMMAND_IDS  # the stop's first frame: a command, before its SYNC
    assert all(s["torque"] == 0.0 and not s["enable"] for s in stop_cmds)
    # lockstep runs the same deadlines (test_real_time_agrees_with_lockstep, and without
    # processes tests/test_run_end.py)
    assert grid == round(DURATION / d["period_s"]) >= n
