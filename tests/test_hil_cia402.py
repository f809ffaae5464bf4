"""Hardware-in-the-loop with the cia402 drive profile: daemon, CiA 402 drive emulator and bus
logger as three OS processes (udp_multicast in a private network namespace, or vcan0).

The daemon boots the six emulated EPOS4 drives by NMT and SDO and then runs the paper's
controllers on PDOs; the closed-loop checks of test_hil.py, adapted to the CiA 402 frames
(per-mille torque), and agreement with the native profile.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from hil_env import (
    not_stepped,
    run_hil,
    split_end,
    threshold_switches,
    undisturbed_ticks,
)
from stickslip_dbc import cia402_dbc_path
from stickslip_fw.config import load_config, wheel_setups
from stickslip_fw.core.params import TractionParams
from stickslip_fw.wire.ds402 import TorqueScale

DURATION = 30.0
TRACTION_WHEELS = (2, 3, 5, 6)
ROOT = Path(__file__).resolve().parents[1]
SCALE = TorqueScale(0.177, 80.0, 0.9)  # the EDS's 0x6076 (177000 uNm), [drives] defaults

pytestmark = pytest.mark.hil


@pytest.fixture(scope="module")
def hil(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("hil402")
    config = out / "paper-cia402.toml"
    config.write_text((ROOT / "config" / "paper.toml").read_text()
                      + '\n[drives]\nprofile = "cia402"\n')
    res = run_hil(out, DURATION, "traction", cia402_dbc_path(), config)
    res["config"] = str(config)
    return res


def _of(res: dict[str, Any], fid: int) -> list[dict[str, float]]:
    return [sig for _, i, sig in res["decoded"] if i == fid]


def test_boot_by_sdo_then_pdos_and_a_confirmed_shutdown(hil: dict[str, Any]) -> None:
    d = hil["daemon"]
    assert d["profile"] == "cia402"
    boot = d["boot"]
    assert boot["nodes"] == [1, 2, 3, 4, 5, 6]
    assert all(i["state"] == "OPERATION_ENABLED" for i in boot["info"].values())
    assert 0.0 < boot["seconds"] < 5.0
    ids = [i for _, i, _ in hil["decoded"]]
    assert ids.count(0x000) == 2  # NMT reset communication, NMT start
    assert all(0x600 + n in ids and 0x580 + n in ids for n in range(1, 7))  # SDO both ways
    first_sync = ids.index(0x080)
    assert all(ids.index(0x600 + n) < first_sync for n in range(1, 7))  # boot, then loop
    syncs = _of(hil, 0x080)
    assert len(syncs) == d["ticks"] + d["shutdown"]["syncs_sent"]
    assert [s["sync_counter"] for s in syncs[:3]] == [1, 2, 3]
    assert d["shutdown"]["disabled_confirmed"] == [1, 2, 3, 4, 5, 6]
    assert _of(hil, 0x77F)  # the controller's heartbeat, consumed by the drives


def test_no_frame_lost_in_the_logger(hil: dict[str, Any]) -> None:
    # the logger also saw the boot (SDO, NMT, boot-ups) and the drives' heartbeats
    assert hil["frames_logged"] >= hil["frames_sent"]
    assert hil["frames_logged"] > DURATION * 100 * 19


def test_loop_kept_its_period_and_every_drive_answered(hil: dict[str, Any]) -> None:
    d = hil["daemon"]
    info = {k: d.get(k) for k in ("ticks", "overruns", "skipped", "stale_ticks", "send_errors")}
    # every deadline of the grid is a tick or a counted skip; the drives answered every SYNC
    assert d["ticks"] + d["skipped"] == pytest.approx(DURATION * 100, abs=2), info
    assert d["skipped"] <= d["overruns"], info
    emu = hil["emulator"]
    assert emu["syncs_answered"] + emu["syncs_ignored"] == (
        d["ticks"] + d["shutdown"]["syncs_sent"]), info
    # a SYNC missing from a drive's counter sequence is one the emulator's reader ignored (it
    # came within a quarter period of the last, after the reader stalled on a loaded host)
    assert emu["missed_syncs"] <= emu["syncs_ignored"], info
    # and it ignores one only if the SYNC came that soon: the emulator places a frame at its
    # kernel receive time, so the bus log's SYNCs (the logger's kernel receive times) show
    # the daemon's late tick followed by an on-time one (measured in this run; a fresh-clone
    # make hil beside a make test had 1 of 3000, with the CPU pressure at 24 %)
    sync_t = [t for t, i, _ in hil["decoded"] if i == 0x080]
    soon = sum(1 for a, b in itertools.pairwise(sync_t) if b - a < 0.25 * 0.01 + 5e-5)
    # (a SYNC the emulator placed by its own clock, its kernel time older than 0.5 s, may
    # seem soon to it alone)
    own_clock = emu["syncs_answered"] + emu["syncs_ignored"] - emu["kernel_rx_used"]
    assert emu["syncs_ignored"] <= soon + max(0, own_clock), (
        emu["syncs_ignored"], soon, own_clock, info)
    # a wheel is put in its safe action only after stale feedback; the summary's stale ticks
    # are the ticks the telemetry flagged
    flagged = {str(w): sum(int(s["flag_stale"]) for s in _of(hil, 0x690 + w)) for w in range(1, 7)}
    assert flagged == d["stale_ticks"], info
    assert all(d["safe_ticks"][w] <= d["stale_ticks"][w] for w in flagged), info
    assert d["send_errors"] == 0, info


def test_torque_ramps_at_k_i_and_k_d_in_per_mille(hil: dict[str, Any]) -> None:
    """RPDO target torque (per mille of the rated torque) steps by k_i T or -k_d T at the
    wheel, or holds on a stale tick (and on the ticks its controller did not step: after a
    loop gap, while the drive held; or at a torque limit, flag_limit), to within one per-mille
    step (0.0127 Nm) of quantisation."""
    p = TractionParams()
    q = SCALE.to_wheel(1)
    n = 0
    held = not_stepped(hil)  # after a loop gap or a drive's hold: the command is held
    for k, (a, b) in enumerate(itertools.pairwise(split_end(hil)[0]), start=1):
        for w in TRACTION_WHEELS:
            ca = next(s for i, s in a if i == 0x200 + w)
            cb = next(s for i, s in b if i == 0x200 + w)
            if ca["controlword"] != 0x000F or cb["controlword"] != 0x000F:
                continue
            tel = next(s for i, s in b if i == 0x690 + w)
            stale = tel["flag_stale"]
            allowed = [p.k_i * p.period, -p.k_d * p.period] + (
                [0.0] if stale or tel["flag_limit"] or w in held[k] else [])
            dq = SCALE.to_wheel(int(cb["target_torque"])) - SCALE.to_wheel(int(ca["target_torque"]))
            assert min(abs(dq - x) for x in allowed) <= q + 1e-9, (w, dq, stale)
            n += 1
    assert n > 0.9 * len(TRACTION_WHEELS) * hil["daemon"]["ticks"]


def test_state_switches_at_the_thresholds(hil: dict[str, Any]) -> None:
    p = TractionParams()
    tel = [_of(hil, 0x690 + w) for w in TRACTION_WHEELS]
    assert threshold_switches(tel, p.alpha_max, p.alpha_min) > 8  # breaks away, re-ramps



def test_agrees_with_the_native_profile_and_cia402_lockstep(hil: dict[str, Any]) -> None:
    """Up to the first breakaway (and the first tick the host disturbed: a skipped deadline
    or a late answer), every command over the bus is the cia402 lockstep run's; the first
    breakaway within 3 ticks and 0.15 Nm of both lockstep runs; the lockstep runs of the two
    profiles within 3 % of each other in slip.

    Not compared: the slip over the bus after the first breakaway. The literal controller on
    the single wheel never re-sticks and the speed it spins at follows every count of
    difference in a sample (alpha_max 1 rad/s^2 is 2.5 counts per tick at 160,000 per
    revolution); CiA 402 drives sample at the SYNC's arrival (they stamp no sample time), so
    host jitter moves the samples, and the slip over 30 s is chaotic in it: cia402 lockstep
    with the sample instants jittered by 5 us rms gave -5.7..+11 % over 16 seeds, by 100 us
    -6.7..+51.8 %, and HIL runs on a fresh clone gave +93 % (48.5 m against 25.1 m) under light
    load and -28 % (17.96 m against 25.06 m) idle. A figure that host load decides is not a
    pass mark; the native HIL test compares its whole undisturbed run exactly."""
    from stickslip_sim.config import build_drives, build_plant, emulator_config_of
    from stickslip_sim.harness.lockstep import LockstepRunner

    cfg = load_config(hil["config"])
    emu = emulator_config_of(cfg)
    ls = {p: LockstepRunner(wheel_setups(cfg, "traction"), build_plant(emu), build_drives(emu),
                            cfg.loop.period, profile=p).run(DURATION)  # type: ignore[arg-type]
          for p in ("native", "cia402")}
    rows = {w: [r for r in ls["cia402"].rows if r[1] == w] for w in TRACTION_WHEELS}
    k_first = min(next(i for i, r in enumerate(rows[w]) if r[4] == 2) for w in TRACTION_WHEELS)
    n = min(k_first, undisturbed_ticks(hil, "cia402"))
    ticks = split_end(hil)[0]  # the control ticks, none of the stop
    for k in range(n):
        for w in TRACTION_WHEELS:
            tel = next(s for i, s in ticks[k] if i == 0x690 + w)
            assert tel["torque_cmd"] == pytest.approx(rows[w][k][5], abs=0.013), (k, w)
    for w in TRACTION_WHEELS:
        tel = _of(hil, 0x690 + w)
        k_rt = next(i for i, t in enumerate(tel) if t["ramp_state"] == 2)
        for prof, r in ls.items():
            rw = [row for row in r.rows if row[1] == w]
            k_ls = next(i for i, row in enumerate(rw) if row[4] == 2)
            assert abs(k_rt - k_ls) <= 3, (prof, w, k_rt, k_ls)
            assert tel[k_rt]["torque_cmd"] == pytest.approx(rw[k_ls][5], abs=0.15)
        slip_native = ls["native"].metrics[w].slip_distance
        slip_402 = ls["cia402"].metrics[w].slip_distance
        assert slip_402 == pytest.approx(slip_native, rel=0.03), (w, slip_402, slip_native)
