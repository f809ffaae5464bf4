"""Short cross-process runs that `make test` keeps: daemon, drive emulator and bus logger as
three OS processes (udp_multicast in a private network namespace, or vcan0), 3 s per profile.

Only what host timing cannot change is asserted: no frame lost between the senders and the bus
log, every SYNC of the log accounted for by the daemon's ticks and its shutdown, commands that
name the SYNC they answer, the scheduler's deadline grid (every 10 ms boundary a tick or a
counted skip), stale ticks accounted for by late answers, the controller's own rules (eq. 15's
state switches, the torque ramps, a stale tick holds its torque), a clean confirmed shutdown.
The long runs with figures that depend on the host (slip against lockstep, stale fractions)
are in `make hil` (tests marked ``hil``).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from hil_env import run_hil, threshold_switches
from stickslip_dbc import cia402_dbc_path, dbc_path
from stickslip_fw.core.params import TractionParams
from stickslip_fw.profiles.cia402 import SYNC_OVERFLOW
from stickslip_fw.wire.ds402 import TorqueScale

DURATION = 3.0
ROOT = Path(__file__).resolve().parents[1]
TRACTION_WHEELS = (2, 3, 5, 6)
SYNC_ID = 0x080
SCALE = TorqueScale(0.177, 80.0, 0.9)  # the EDS's 0x6076 (177000 uNm), [drives] defaults


@pytest.fixture(scope="module", params=["native", "cia402"])
def run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
        ) -> dict[str, Any]:
    profile = request.param
    out = tmp_path_factory.mktemp(f"xproc-{profile}")
    if profile == "native":
        res = run_hil(out, DURATION, "traction", dbc_path())
    else:
        config = out / "paper-cia402.toml"
        config.write_text((ROOT / "config" / "paper.toml").read_text()
                          + '\n[drives]\nprofile = "cia402"\n')
        res = run_hil(out, DURATION, "traction", cia402_dbc_path(), config)
    res["profile"] = profile
    return res


def _ticks(res: dict[str, Any]) -> list[list[tuple[int, dict[str, float]]]]:
    """The log from the first SYNC on, in SYNC-started groups of (id, signals)."""
    out: list[list[tuple[int, dict[str, float]]]] = []
    for _, fid, sig in res["decoded"]:
        if fid == SYNC_ID:
            out.append([])
        if out:
            out[-1].append((fid, sig))
    return out


def _torque(res: dict[str, Any], sig: dict[str, float]) -> float:
    """A command's torque at the wheel [Nm], either profile."""
    if res["profile"] == "native":
        return float(sig["torque"])
    return SCALE.to_wheel(int(sig["target_torque"]))


def _enabled(res: dict[str, Any], sig: dict[str, float]) -> bool:
    return bool(sig["enable"]) if res["profile"] == "native" else sig["controlword"] == 0x000F


def test_no_frame_lost_between_the_senders_and_the_bus_log(run: dict[str, Any]) -> None:
    # the cia402 logger also hears the boot's SDO answers and NMT boot-ups (nobody's "sent")
    if run["profile"] == "native":
        assert run["frames_logged"] == run["frames_sent"]
    else:
        assert run["frames_logged"] >= run["frames_sent"]
    assert run["daemon"]["send_errors"] == 0 and run["daemon"]["recv_errors"] == 0


def test_every_sync_is_a_tick_or_the_shutdown_and_the_grid_is_kept(run: dict[str, Any]) -> None:
    d = run["daemon"]
    syncs = [int(s["sync_counter"]) for _, i, s in run["decoded"] if i == SYNC_ID]
    assert len(syncs) == d["ticks"] + d["shutdown"]["syncs_sent"]
    # consecutive counters (native: 8 bits; cia402: CiA 301's 1..240): a skipped deadline
    # sends no SYNC and takes no counter
    wrap = 256 if run["profile"] == "native" else SYNC_OVERFLOW
    first = 0 if run["profile"] == "native" else 1
    assert all(b == first + (a - first + 1) % wrap for a, b in itertools.pairwise(syncs))
    # absolute deadlines: every boundary of the run's grid is a tick or a counted skip
    assert d["ticks"] + d["skipped"] == pytest.approx(DURATION * 100, abs=1)
    assert d["skipped"] <= d["overruns"]


def test_each_command_answers_the_sync_of_its_tick(run: dict[str, Any]) -> None:
    """One enabled command per drive in each tick of the loop (the native ones carry that
    tick's SYNC counter), then the shutdown's rounds of disable commands, each followed by a
    SYNC (native: disable twice; cia402: quick stop, disable voltage, shutdown)."""
    ids = {0x200 + n for n in range(1, 7)}
    loop = off = 0
    for tick in _ticks(run):
        counter = tick[0][1]["sync_counter"]
        on = [(i, s) for i, s in tick if i in ids and _enabled(run, s)]
        assert len(on) == len({i for i, _ in on}), "two commands for one drive in a tick"
        if run["profile"] == "native":
            assert all(s["cmd_counter"] == counter for _, s in on)
        loop += len(on)
        off += sum(1 for i, s in tick if i in ids and not _enabled(run, s))
    assert loop == 6 * run["daemon"]["ticks"]
    shutdown = run["daemon"]["shutdown"]
    assert off == shutdown["commands_sent"] == 6 * shutdown["syncs_sent"]


def test_stale_ticks_are_the_telemetrys_and_late_answers(run: dict[str, Any]) -> None:
    """The stale ticks the daemon reports are the ticks its telemetry flagged stale, wheel by
    wheel. Native feedback names the SYNC it answers, so there a stale tick is an answer that
    reached the daemon after its collect phase, which the daemon counts as late feedback (the
    last tick's may land after the loop ended: at most one per drive)."""
    d = run["daemon"]
    flagged = {str(w): 0 for w in range(1, 7)}
    for _, i, s in run["decoded"]:
        if 0x690 < i <= 0x696:
            flagged[str(i - 0x690)] += int(s["flag_stale"])
    assert flagged == d["stale_ticks"]
    if run["profile"] == "native":
        stale = sum(d["stale_ticks"].values())
        assert stale <= d["late_feedback"] + 6, (d["stale_ticks"], d["late_feedback"])


def test_the_controller_keeps_its_rules_over_the_bus(run: dict[str, Any]) -> None:
    """Eq. 15 on the telemetry; the torque steps by k_i T or -k_d T, and holds on a stale
    tick (to the per-mille step of the cia402 frames)."""
    p = TractionParams()
    tol = 1.5e-3 if run["profile"] == "native" else SCALE.to_wheel(1) + 1e-9
    tel_ids = {0x690 + w: w for w in TRACTION_WHEELS}
    cmd_ids = {0x200 + w: w for w in TRACTION_WHEELS}
    tel: dict[int, list[dict[str, float]]] = {w: [] for w in TRACTION_WHEELS}
    for _, i, s in run["decoded"]:
        if i in tel_ids:
            tel[tel_ids[i]].append(s)
    threshold_switches(list(tel.values()), p.alpha_max, p.alpha_min)  # asserts eq. 15
    steps = 0
    for tick_a, tick_b in itertools.pairwise(_ticks(run)):
        a = {cmd_ids[i]: s for i, s in tick_a if i in cmd_ids}
        b = {cmd_ids[i]: s for i, s in tick_b if i in cmd_ids}
        stale = {tel_ids[i]: bool(s["flag_stale"]) for i, s in tick_b if i in tel_ids}
        for w in TRACTION_WHEELS:
            if w not in a or w not in b or not (_enabled(run, a[w]) and _enabled(run, b[w])):
                continue
            dq = _torque(run, b[w]) - _torque(run, a[w])
            allowed = [p.k_i * p.period, -p.k_d * p.period]
            if stale.get(w):
                allowed.append(0.0)
            assert min(abs(dq - x) for x in allowed) <= tol, (w, dq, stale.get(w))
            steps += 1
    assert steps >= 0.9 * len(TRACTION_WHEELS) * run["daemon"]["ticks"]


def test_the_shutdown_leaves_every_drive_disabled_and_confirmed(run: dict[str, Any]) -> None:
    """Disable commands to all six drives at zero torque, and the drives' answers to the
    last SYNC say they are not enabled (native status bit 0; cia402 statusword not in
    OPERATION ENABLED)."""
    d = run["daemon"]
    assert d["stop_reason"] == "duration"
    assert d["shutdown"]["disabled_confirmed"] == [1, 2, 3, 4, 5, 6]
    ticks = _ticks(run)
    n = d["shutdown"]["syncs_sent"]
    offs = [s for t in ticks[-n - 1:] for i, s in t
            if 0x200 < i <= 0x206 and not _enabled(run, s)]
    assert len(offs) == 6 * n and all(_torque(run, s) == 0.0 for s in offs)
    fb_ids = {0x180 + n for n in range(1, 7)}
    last = {i: s for i, s in ticks[-1] if i in fb_ids}
    assert sorted(last) == sorted(fb_ids)
    if run["profile"] == "native":
        assert all(not int(s["status"]) & 1 for s in last.values())
    else:
        assert all(int(s["statusword"]) & 0x6F != 0x27 for s in last.values())

