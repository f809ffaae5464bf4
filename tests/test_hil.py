"""Hardware-in-the-loop: daemon, drive emulator and bus logger as three OS processes.

On vcan0 where the kernel has it, else on udp_multicast inside a private network
namespace created for the test (needs root or unprivileged user namespaces). One
60 s traction-control run is shared by the tests of this module; the same
scenario is run in lockstep and compared.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from hil_env import run_hil, threshold_switches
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
                                  "lateness_us", "stop_reason")}
    # absolute deadlines: every 10 ms boundary of the run is either a tick or a deadline the
    # scheduler skipped (and counted) after a stall; a hypervisor stall of a few ticks on a
    # shared VM is machine noise, drift or bursts would be a bug
    assert d["ticks"] + d["skipped"] == pytest.approx(DURATION * 100, abs=2), info
    assert d["skipped"] <= d["overruns"], info
    assert d["ticks"] >= 0.99 * DURATION * 100, info
    assert sum(d["stale_ticks"].values()) <= 0.01 * d["ticks"] * 6, info
    assert d["send_errors"] == 0, info


def test_torque_ramps_at_k_i_and_k_d(hil: dict[str, Any]) -> None:
    p = TractionParams()
    step_up, step_down = p.k_i * p.period, -p.k_d * p.period
    for w in TRACTION_WHEELS:
        tq = [c["torque"] for c in _commands(hil, w)]
        steps = [b - a for a, b in itertools.pairwise(tq)]
        ok = sum(1 for s in steps if abs(s - step_up) < 1.5e-3 or abs(s - step_down) < 1.5e-3)
        assert ok >= 0.99 * len(steps), f"wheel {w}: {ok}/{len(steps)} ramp steps"


def test_state_switches_at_the_thresholds(hil: dict[str, Any]) -> None:
    """Literal eq. 15: st_{k+1} = 2 iff a_k > alpha_max, 3 iff a_k < alpha_min, else st_k."""
    p = TractionParams()
    tel = [_telemetry(hil, w) for w in TRACTION_WHEELS]
    assert threshold_switches(tel, p.alpha_max, p.alpha_min) > 8  # breaks away, re-ramps



def test_real_time_agrees_with_lockstep(hil: dict[str, Any]) -> None:
    """Same config, same plant: first breakaway within 3 ticks and 0.15 Nm; slip within 20 %."""
    from stickslip_fw.config import load_config, wheel_setups
    from stickslip_sim.config import build_drives, build_plant, emulator_config_of
    from stickslip_sim.harness.lockstep import LockstepRunner

    cfg = load_config(Path(__file__).resolve().parents[1] / "config" / "paper.toml")
    emu = emulator_config_of(cfg)
    ls = LockstepRunner(wheel_setups(cfg, "traction"), build_plant(emu), build_drives(emu),
                        cfg.loop.period).run(DURATION)
    for w in TRACTION_WHEELS:
        rows = [r for r in ls.rows if r[1] == w]
        k_ls = next(i for i, r in enumerate(rows) if r[4] == 2)
        tel = _telemetry(hil, w)
        k_rt = next(i for i, t in enumerate(tel) if t["ramp_state"] == 2)
        assert abs(k_rt - k_ls) <= 3, (w, k_rt, k_ls)
        assert tel[k_rt]["torque_cmd"] == pytest.approx(rows[k_ls][5], abs=0.15)
        slip_rt = hil["drives"][str(w)]["slip_distance"]
        slip_ls = ls.metrics[w].slip_distance
        assert slip_rt == pytest.approx(slip_ls, rel=0.20), (w, slip_rt, slip_ls)
