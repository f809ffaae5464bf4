"""Hardware-in-the-loop stairs climbs: daemon, emulator (robot on stairs) and bus logger.

Three OS processes on vcan0 where the kernel has it, else on udp_multicast inside a private
network namespace created for the test (the transport and skip rules of ``test_hil.py``).
One velocity-control climb (``--controller velocity``: every wheel PID) and one
traction-control climb (the daemon's default ``[wheels]``: Table 3's layout), each ended by
the emulator (``--until-finish``) at the finish line or stuck, with the rule of the lockstep
climbs; then the same climbs in lockstep (:func:`run_stairs`) and the two compared.

Tolerances (measured on this 2-core shared VM over several runs, with the paper's
parameters, literal traction controller and PID kp 3, ki 30, and with the robot's tuned
defaults, governed traction controller and PID kp 0.85, ki 1.75):

* A climb whose timing was clean (every drive sample on its SYNC's 10 ms grid of 1 ms plant
  steps, no stale tick, no skipped tick) is the lockstep climb: the same end tick, slip and
  contact work equal (measured: identical to 1e-7 m). Then ``CLEAN_TOL`` applies.
* Host jitter (a SYNC read > 0.5 ms late moves that sample by a plant step; a stall makes
  ticks stale or skipped) changes the trajectory after that tick. Climbs that reach the top
  hardly notice: measured end within 0.06 s, slip per wheel within 5 % (1.2 mm), contact
  work within 6 % -> ``TOL["top"]``. A stuck climb (the literal controller with the paper's
  Table 2) is chaotic: its breakaway/re-stick switching makes a one-step change grow, and
  its rear-wheel slip is mostly the spinning during the 6 s stuck window; measured end
  +0.09..+0.63 s, slip +14..+27 % on the rear wheel, +5..+13 % on the others, always stuck
  at the same riser -> ``TOL["stuck"]``, about 1.5x the worst seen. At the default plant
  (0.5 ms, 20 N s/mm) the traction climb's middle wheel has two modes under sampling jitter
  (one more slip episode or not: 0.029 or 0.070 m, 0.82 or 1.98 J over 8 lockstep jitter
  seeds), so a jittered climb outside ``TOL`` of lockstep's is judged against the spread of
  ``JITTER_SEEDS`` lockstep climbs under sampling jitter as late as its own latest sample.
* Off-grid samples are not limited in number (how often a SYNC comes late is the host's):
  each must be at the plant step of its SYNC's arrival in the bus log (matched by the SYNC
  echo), or late where the emulator counts a SYNC that found its plant stepped past the
  arrival, so the emulator's placement is checked sample by sample whatever the jitter.
* A climb with more stalls than that (over 1 % stale wheel-ticks or 0.5 % skipped ticks,
  e.g. while another job holds the CPUs) is run once more; if the retry is disturbed too,
  only the ticks before the first disturbance are compared (command for command, as for
  every grade), not the end figures.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from hil_env import HostLoad, timing_claim
from stickslip_fw.runtime.netns import enter_private_netns_cmd
from stickslip_sim.harness.realtime import _ANCHOR_SYNCS, ClimbWatch, FinishRule
from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

CONTROLLERS = ("velocity", "traction")
DRIVER = Path(__file__).parent / "hil" / "stairs_driver.py"
PERIOD = 0.01  # [s] controller tick (default [loop] period)
WRAP_US = 1 << 20  # DRIVE_FEEDBACK sample_time wraps (DriveParams.time_bits = 20)

#: lockstep outcome -> (end time [s], relative slip / contact work, absolute slip [m]),
#: for a climb with host jitter (see the module doc)
TOL: dict[str, tuple[float, float, float]] = {
    "top": (0.2, 0.10, 0.002),
    "stuck": (1.0, 0.40, 0.01),
    "timeout": (1.0, 0.40, 0.01),
}
CLEAN_TOL = (PERIOD + 1e-3, 1e-3, 1e-4)  # one tick; float noise


def _env() -> tuple[list[str], str, str] | None:
    from hil_env import hil_env  # the same transport choice and skip rule as test_hil

    return hil_env()


# --------------------------------------------------------------------------- the runs


def _climb(cmd_env: tuple[list[str], str, str], out: Path, names: tuple[str, ...],
           driver: Path = DRIVER, timeout: float = 240.0) -> dict[str, dict[str, Any]]:
    """Run ``driver`` (its own private namespace) for ``names``; their graded results."""
    prefix, iface, channel = cmd_env
    argv = [sys.executable, str(driver), str(out), iface, channel, *names]
    cmd = enter_private_netns_cmd(argv) if prefix else argv
    load = HostLoad()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    load.stop()
    assert r.returncode == 0, r.stderr[-2000:]
    res = {}
    for c in names:
        h = json.loads((out / c / "result.json").read_text())
        h.update(_from_log(Path(h["log"]), h["emulator"]["syncs_answered"]))
        h["grade"] = _grade(h)
        h["host_load"] = load  # the host's load over the climbs (timing_claim)
        res[c] = h
    return res


def graded_climbs(tmp_path_factory: pytest.TempPathFactory, tag: str, names: tuple[str, ...],
                  driver: Path = DRIVER, timeout: Callable[[int], float] = lambda n: 240.0,
                  ) -> dict[str, dict[str, Any]]:
    """The climbs ``names`` over the bus, graded; a climb disturbed by host stalls (another
    job on the shared machine) once more, the better try kept. Skips without a transport."""
    env = _env()
    if env is None:
        pytest.skip("no vcan0 and no private network namespace possible (not root, "
                    "no user namespaces)")
    res = _climb(env, tmp_path_factory.mktemp(tag), names, driver, timeout(len(names)))
    again = tuple(c for c in names if res[c]["grade"] == "disturbed")
    if again:
        for c, h in _climb(env, tmp_path_factory.mktemp(f"{tag}_retry"), again, driver,
                           timeout(len(again))).items():
            h["retried"] = res[c]["grade"]
            if h["grade"] != "disturbed" or h["stale_before_end"] < res[c]["stale_before_end"]:
                res[c] = h
    return res


def _grade(h: dict[str, Any]) -> str:
    """``clean``, ``jittered`` (the loop kept its period) or ``disturbed`` (host stalls)."""
    d = h["daemon"]
    if h["off_grid"] == 0 and h["stale_before_end"] == 0 and d["skipped"] == 0:
        return "clean"
    ticks = h["emulator"]["syncs_answered"]
    if h["stale_before_end"] <= 0.01 * 6 * ticks and d["skipped"] <= 0.005 * ticks:
        return "jittered"
    return "disturbed"


@pytest.fixture(scope="module")
def climbs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    res = graded_climbs(tmp_path_factory, "hil_stairs", CONTROLLERS)
    for c, h in res.items():
        h["lockstep"] = ls = lockstep(c)  # after the HIL runs: the CPU was theirs
        e = h["emulator"]
        print(f"\n{c}: lockstep {ls.outcome} {ls.time:.2f} s slip "
              f"{[round(w['slip_distance'], 4) for w in ls.wheels.values()]} work "
              f"{[round(w['contact_work'], 3) for w in ls.wheels.values()]} | HIL "
              f"{e['climb']['outcome']} {e['climb']['time']:.2f} s slip "
              f"{[round(e['drives'][str(n)]['slip_distance'], 4) for n in (1, 2, 3)]} work "
              f"{[round(e['drives'][str(n)]['contact_work'], 3) for n in (1, 2, 3)]} | "
              f"catch-ups {e['catch_ups']} (max {e['max_steps_behind']} steps), step "
              f"{e['step_us']['median']:.0f} us median, off-grid samples {h['off_grid']}, "
              f"stale before end {h['stale_before_end']}, skipped {h['daemon']['skipped']}, "
              f"{h['grade']}" + (f" (retried after {h['retried']})" if "retried" in h else ""))
    return res


#: lockstep climbs under sampling jitter that bound a jittered climb over the bus
JITTER_SEEDS = 8


def sampling_jitter(h: dict[str, Any]) -> float:
    """[s] a bus run's sampling jitter: its drive sample farthest from its 10 ms grid point."""
    period_us = round(PERIOD * 1e6)
    return max((min(u % period_us, -u % period_us) for u in h["samples_us"]),
               default=0) * 1e-6


def jitter_on_grid(scn: StairsScenario, late: float) -> float:
    """[s] ``late`` as a scenario's sampling jitter: at least one plant step, on its grid."""
    j = min(max(late, scn.plant_dt), scn.period - scn.plant_dt)
    return math.ceil(j / scn.plant_dt - 1e-9) * scn.plant_dt


def lockstep_jittered(controller: str, late: float, seeds: int = JITTER_SEEDS) -> list[Any]:
    """The lockstep climb again with the drives sampling up to ``late`` [s] late (on the
    plant's grid, at least one plant step), one climb per jitter seed: the spread that
    sampling jitter of that size gives a climb, to judge a jittered climb over the bus by."""
    from dataclasses import replace

    scn, cfg = lockstep(controller, build_only=True)
    j = jitter_on_grid(scn, late)
    return [run_stairs(controller, replace(scn, jitter=j, seed=k),  # type: ignore[arg-type]
                       traction=cfg.traction, pid=cfg.velocity) for k in range(seeds)]


def lockstep(controller: str, build_only: bool = False) -> Any:
    """The lockstep climb with the daemon's and the emulator's own configuration.

    Both processes run with no ``--config``: the built-in defaults, whose controller
    parameters and ``[emulator]`` plant (wheel J, B, friction, the stairs plant's step) are
    used here too.
    """
    from dataclasses import replace

    from stickslip_fw.config import default_config
    from stickslip_sim.config import emulator_config_of
    from stickslip_sim.stairs import plant_step
    from stickslip_sim.stairs.geometry import default_robot

    cfg = default_config()
    e = emulator_config_of(cfg)
    scn = StairsScenario(geometry=replace(default_robot(), J=e.wheel.J, B=e.wheel.B),
                         friction=e.friction, plant_dt=plant_step(e), period=cfg.loop.period)
    if build_only:
        return scn, cfg
    return run_stairs(controller, scn, traction=cfg.traction, pid=cfg.velocity)  # type: ignore[arg-type]


def _from_log(path: Path, syncs: int) -> dict[str, Any]:
    """From the bus log: drive 1's sample times and the controller's stale flags."""
    import can
    import cantools
    from stickslip_dbc import dbc_path

    db = cantools.database.load_file(str(dbc_path()))
    fb = db.get_message_by_name("DRIVE_FEEDBACK_1")
    sync_id = db.get_message_by_name("SYNC").frame_id
    first_sync: float | None = None  # kernel receive times at the logger [s]
    answered_sync: float | None = None  # the SYNC before drive 1's last feedback
    tel = {db.get_message_by_name(f"CTRL_TELEMETRY_{n}").frame_id: n for n in range(1, 7)}
    truth_ids = {db.get_message_by_name(f"PLANT_TRUTH_{n}").frame_id: n for n in range(1, 7)}
    truth: dict[int, dict[str, float]] = {}  # the last PLANT_TRUTH per drive
    n_truth = 0
    samples: list[int] = []
    sample_sync: list[float] = []  # each sample's SYNC, as the logger received it [s]
    sync_at: dict[int, list[float]] = {}  # SYNC counter -> every SYNC with it [s]
    echoes: list[tuple[int, float]] = []  # each sample's SYNC echo, its log time [s]
    stale_before_end = 0
    ticks = dict.fromkeys(range(1, 7), 0)
    with can.LogReader(str(path)) as reader:
        for m in reader:
            if m.arbitration_id == sync_id:
                sync_at.setdefault(m.data[0], []).append(m.timestamp)
                if first_sync is None:
                    first_sync = m.timestamp
            elif m.arbitration_id == fb.frame_id:
                sig = fb.decode(m.data)
                samples.append(int(sig["sample_time"]))
                echoes.append((int(sig["sync_echo"]), m.timestamp))
            elif m.arbitration_id in truth_ids:
                truth[truth_ids[m.arbitration_id]] = dict(
                    db.decode_message(m.arbitration_id, m.data))  # type: ignore[arg-type]
                n_truth += 1
            elif m.arbitration_id in tel:
                n = tel[m.arbitration_id]
                # ticks after the emulator's last answer (it ended the climb) are stale
                if ticks[n] < syncs and db.decode_message(m.arbitration_id, m.data)[
                        "flag_stale"]:
                    stale_before_end += 1
                ticks[n] += 1
    # the SYNC each sample answers: of those its echo names (the counter wraps every 2.56 s),
    # the nearest in the log (a late answer is logged after the next SYNC; an answer was seen
    # logged before its own SYNC)
    for c, tf in echoes:
        sample_sync.append(min(sync_at.get(c, [tf]), key=lambda ts, tf=tf: abs(ts - tf)))
    answered_sync = sample_sync[-1] if sample_sync else None
    acc, unwrapped = 0, [0]
    for a, b in itertools.pairwise(samples):
        acc += (b - a) % WRAP_US
        unwrapped.append(acc)
    return {"samples_us": unwrapped, "stale_before_end": stale_before_end,
            "sample_sync_s": [t - (first_sync or 0.0) for t in sample_sync],
            "truth_last": truth, "truth_frames": n_truth,
            "sync_span_s": (answered_sync - first_sync
                            if answered_sync is not None and first_sync is not None else None),
            "off_grid": sum(1 for u in unwrapped if u % round(PERIOD * 1e6))}


def _tol(h: dict[str, Any]) -> tuple[float, float, float]:
    return CLEAN_TOL if h["grade"] == "clean" else TOL[h["lockstep"].outcome]


# --------------------------------------------------------------------------- HIL tests


@pytest.mark.hil
@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_no_frame_lost_between_the_senders_and_the_bus_log(
        climbs: dict[str, dict[str, Any]], controller: str) -> None:
    h = climbs[controller]
    assert h["frames_logged"] == h["frames_sent"], (h["frames_logged"], h["frames_sent"])
    assert h["frames_logged"] > h["daemon"]["ticks"] * 19  # SYNC, 6 feedback, 6 cmd, 6 tel
    assert h["daemon"]["send_errors"] == 0 and h["emulator"]["send_errors"] == 0


@pytest.mark.hil
@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_emulator_keeps_up_with_the_robot_plant(
        climbs: dict[str, dict[str, Any]], controller: str) -> None:
    e = climbs[controller]["emulator"]
    info = {k: e[k] for k in ("catch_ups", "max_steps_behind", "step_us", "plant_steps",
                              "syncs_answered", "kernel_rx_used")}
    # plant steps (the stairs plant's own 0.5 ms, as the emulator reports) locked to the wall
    # clock: at the last SYNC answered the plant is at that SYNC's arrival (its kernel receive
    # time, which the bus log also records) since the first SYNC, plus the half step and the
    # grid's re-centring, to within one step; and at
    # least syncs - 1 periods on (more when the daemon skipped ticks or a SYNC came late,
    # which the host's load decides, so only the lower bound is a count)
    dt = e["plant_dt_s"]
    assert (dt, e["plant_dt_from"]) == (5e-4, "the stairs plant's own")
    span = climbs[controller]["sync_span_s"]
    expected = span + dt / 2 - e["anchor_shift_us"] * 1e-6
    assert -dt - 5e-5 <= e["plant_time_s"] - expected <= 5e-5, (e["plant_time_s"], span,
                                                               e["anchor_shift_us"], info)
    assert round(e["plant_time_s"] / PERIOD) >= e["syncs_answered"] - 1, info
    assert e["plant_time_s"] == pytest.approx(climbs[controller]["samples_us"][-1] * 1e-6,
                                              abs=1e-9)
    assert e["step_us"]["median"] < 0.5 * dt * 1e6, info  # a step costs well under its dt
    assert e["catch_ups"] < 0.3 * e["plant_steps"], info  # counted; host stalls only
    assert e["dropped"] == 0 and e["recv_errors"] == 0, info
    # every drive sample is at a whole plant step: the step of its SYNC's arrival (the
    # logger's kernel receive time of that SYNC, since the first), so a sample off the 10 ms
    # grid is one whose SYNC came off the grid (the daemon's jitter, which the host decides
    # and this run measured), never the emulator's own error. From the grid's re-centring on:
    # the step at arrival + half a step - the shift, within the last check's 50 us; a SYNC
    # the emulator placed by its own clock (its kernel receive time was unusable) may be late
    samples = climbs[controller]["samples_us"]
    assert len(samples) == e["syncs_answered"]
    assert all(u % round(dt * 1e6) == 0 for u in samples)
    arrival = climbs[controller]["sample_sync_s"]
    shift = e["anchor_shift_us"] * 1e-6
    off = [(k, samples[k] * 1e-6 - (arrival[k] + dt / 2 - shift))
           for k in range(_ANCHOR_SYNCS, len(samples))]
    early = [(k, d) for k, d in off if d < -dt - 5e-5]
    late = [(k, d) for k, d in off if d > 5e-5]
    assert not early, (early[:5], info)
    # late only where the emulator says so: a SYNC placed by its own clock, or one that found
    # the plant stepped past its arrival while it waited (an idle make hil: 2 of 2119, 2.3 ms
    # and 0.3 ms late, with 1123 catch-ups)
    excused = max(0, e["syncs_answered"] - e["kernel_rx_used"]) + e["syncs_sampled_late"]
    assert len(late) <= excused, (late[:5], excused, info)
    print(f"\n{controller}: off-grid samples {climbs[controller]['off_grid']} of "
          f"{len(samples)}, each at its SYNC's logged arrival or late as the emulator says "
          f"({len(late)} late, {e['syncs_sampled_late']} sampled late by its count)")


@pytest.mark.hil
@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_climb_ends_at_the_finish_line_or_stuck(
        climbs: dict[str, dict[str, Any]], controller: str) -> None:
    e = climbs[controller]["emulator"]
    c = e["climb"]
    assert c["outcome"] in ("top", "stuck") and e["stop_reason"] == c["outcome"]
    assert c["finish_x"] == pytest.approx(StairsScenario().finish_x)
    assert c["passed_finish"] == (c["outcome"] == "top") == (e["body"]["x"] >= c["finish_x"])
    assert set(e["body"]) == {"x", "z", "pitch"}
    for n in range(1, 7):
        d = e["drives"][str(n)]
        assert {"slip_distance", "contact_work", "motor_energy"} <= set(d)
        if climbs[controller]["grade"] != "disturbed":
            assert not d["timed_out"]  # the daemon commanded every drive to the end


@pytest.mark.hil
@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_hil_climb_agrees_with_the_lockstep_climb(
        climbs: dict[str, dict[str, Any]], controller: str) -> None:
    h = climbs[controller]
    ls = h["lockstep"]
    # Up to the first tick the host disturbed (a skipped deadline, a late answer, a sample
    # off the lockstep grid) the climb over the bus is the lockstep climb, command for
    # command, whatever the grade; this is the comparison a disturbed climb still has.
    import can
    import cantools
    from hil_env import split_end, undisturbed_ticks
    from stickslip_dbc import dbc_path

    db = cantools.database.load_file(str(dbc_path()))
    with can.LogReader(str(h["log"])) as reader:
        decoded = [(m.timestamp, m.arbitration_id,
                    db.decode_message(m.arbitration_id, m.data, decode_choices=False))
                   for m in reader]
    res = {"decoded": decoded, "daemon": h["daemon"]}
    n = undisturbed_ticks(res)
    ticks = split_end(res)[0]  # the control ticks, none of the stop
    rows = {w: [r for r in ls.rows if r[1] == w] for w in (1, 2, 3)}
    n = min(n, *(len(r) for r in rows.values()))
    print(f"{controller}: undisturbed ticks {n} of {h['daemon']['ticks']} ({h['grade']})")
    assert n >= 1
    for k in range(n):
        got = {i - 0x200: s["torque"] for i, s in ticks[k] if 0x200 < i <= 0x206}
        for w in (1, 2, 3):  # both sides read the same planar wheel
            assert got[w] == got[w + 3] == pytest.approx(rows[w][k][5], abs=0.0006), (k, w)
    if h["grade"] == "disturbed":
        return  # after the disturbance the two are different climbs: nothing more to compare
    e = h["emulator"]
    t_tol, rel, ab = _tol(h)
    assert e["climb"]["outcome"] == ls.outcome  # top reached or not, same as lockstep
    off = [(k, rt, w[k]) for n, w in ls.wheels.items()  # planar wheel n = drive node n
           for k in ("slip_distance", "contact_work")
           if (rt := e["drives"][str(n)][k]) != pytest.approx(w[k], rel=rel, abs=ab)]
    off += [("time", e["climb"]["time"], ls.time)] * (
        e["climb"]["time"] != pytest.approx(ls.time, abs=t_tol))
    for n in ls.wheels:
        for k in ("slip_distance", "contact_work"):
            assert e["drives"][str(n + 3)][k] == e["drives"][str(n)][k]  # the same planar wheel
    if h["grade"] == "clean":
        assert not off, off  # an undisturbed climb is lockstep's
    elif off:  # a jittered climb: within TOL of lockstep's, or else within the spread that
        # lockstep climbs show under sampling jitter as late as the bus run's latest sample
        # (a traction climb's stick-slip episodes can move with one late sample)
        late = sampling_jitter(h)
        runs = lockstep_jittered(controller, late)
        assert all(r.outcome == ls.outcome for r in runs), [r.outcome for r in runs]
        out: list[Any] = []
        for n in ls.wheels:
            for k in ("slip_distance", "contact_work"):
                vals = [r.wheels[n][k] for r in runs] + [ls.wheels[n][k]]
                got = e["drives"][str(n)][k]
                if not min(vals) * (1 - rel) - ab <= got <= max(vals) * (1 + rel) + ab:
                    out.append((n, k, got, min(vals), max(vals)))
        times = [r.time for r in runs] + [ls.time]
        if not min(times) - t_tol <= e["climb"]["time"] <= max(times) + t_tol:
            out.append(("time", e["climb"]["time"], min(times), max(times)))
        print(f"{controller}: outside lockstep's TOL {off}; lockstep under {late * 1e3:.2f} ms "
              f"sampling jitter, {len(runs)} seeds: outside its spread {out}")
        timing_claim(h["host_load"], f"a {h['grade']} climb within {t_tol} s, {rel:.0%} of "
                     "lockstep's or of its spread under the same sampling jitter",
                     not out, out)


@pytest.mark.hil
@pytest.mark.slow
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_bus_log_alone_gives_fig13(climbs: dict[str, dict[str, Any]], controller: str,
                                       tmp_path: Path) -> None:
    """The emulator's PLANT_TRUTH frames (one per drive per SYNC answered) carry the plant's
    slip and dissipation: the last ones in the log are the emulator's own summary (to the
    last SYNC and the DBC resolution), and Fig. 13 is drawn from the log alone."""
    import numpy as np
    from stickslip_sim.figures import stairs as sf

    h = climbs[controller]
    e = h["emulator"]
    assert h["truth_frames"] == 6 * e["syncs_answered"]
    for n in range(1, 7):
        last, end = h["truth_last"][n], e["drives"][str(n)]
        for k in ("slip_distance", "contact_work"):
            # after the last SYNC the emulator runs at most one more period to its finish
            assert last[k] == pytest.approx(end[k], rel=0.02, abs=2e-4), (n, k, last, end)
    tr = sf.load_source(h["log"])
    assert tr.truth and set(tr.wheels) == set(range(1, 7))
    for n in (1, 2, 3):
        _, p, work = sf._dissipation(tr.wheels[n])
        assert work[-1] == pytest.approx(e["drives"][str(n)]["contact_work"], rel=0.02,
                                         abs=2e-4)
        assert np.nanmin(p) >= -1e-3 * np.nanmax(p) - 0.011  # the 0.1 mJ steps over 10 ms
    out = tmp_path / "fig13.png"
    sf.plot_fig13({controller: tr}, out)
    assert out.read_bytes()[:4] == b"\x89PNG"


# --------------------------------------------------------------------------- fast checks


def test_the_climb_rule_is_the_lockstep_rule() -> None:
    scn = StairsScenario()
    rule = scn.finish_rule()
    assert (rule.finish_x, rule.stuck_time, rule.progress_step, rule.max_time) == (
        scn.finish_x, scn.stuck_time, scn.progress_step, scn.max_time)
    w = ClimbWatch(rule, 0.0)
    win = rule.stuck_time
    assert w.update(1.0, 0.004) is None  # under 5 mm: no progress, still within the window
    assert w.update(5.0, 0.006) is None and w.best_t == 5.0  # progress resets the clock
    assert w.update(5.0 + win, 0.010) is None  # 4 mm since the best: not progress
    assert w.update(5.02 + win, 0.010) == "stuck" and w.time == 5.02 + win
    assert ClimbWatch(rule, 0.0).update(0.5, scn.finish_x) == "top"
    assert ClimbWatch(FinishRule(1.0, max_time=2.0), 0.0).update(2.0, 0.9) == "timeout"
    with pytest.raises(ValueError, match="stuck_time"):
        FinishRule(1.0, stuck_time=0.0)


def test_until_finish_needs_a_plant_with_a_body() -> None:
    from stickslip_cli.main import cli

    r = CliRunner().invoke(cli, ["emulate", "--plant", "wheel", "--until-finish",
                                 "--interface", "virtual", "--duration", "0.1"])
    assert r.exit_code != 0
    assert "--until-finish" in r.output and "plant" in r.output
    assert len(r.output.strip().splitlines()[-1]) < 200


def test_the_stairs_emulator_stops_itself_at_the_finish_line() -> None:
    from stickslip_sim.config import EmulatorConfig, build_plant
    from test_emulate_rt import MS, emulate, sync

    plant = build_plant(EmulatorConfig(plant="stairs"))
    x0 = plant.body()[0]
    rule = FinishRule(finish_x=x0 + 1.0)
    script = [((10 + 10 * k) * MS, sync(k)) for k in range(30)]
    _e, _b, s = emulate(script, 0.5, plant=plant, until=rule)
    assert s["stop_reason"] == "duration" and s["climb"]["outcome"] is None
    assert s["climb"]["passed_finish"] is False and s["body"]["x"] == pytest.approx(x0, abs=0.01)
    assert {"motor_energy", "contact_work", "slip_distance"} <= set(s["drives"]["1"])
    plant2 = build_plant(EmulatorConfig(plant="stairs"))
    _e, _b, s2 = emulate(script, 0.5, plant=plant2, until=FinishRule(finish_x=x0 - 0.01))
    assert s2["stop_reason"] == "top" and s2["syncs_answered"] == 1
    assert s2["climb"]["time"] == 0.0 and s2["climb"]["passed_finish"]
    with pytest.raises(ValueError, match="until-finish"):  # a bodiless plant is refused
        emulate([], 0.01, until=rule)


def test_a_first_sync_off_by_more_than_half_a_step_does_not_shift_every_sample() -> None:
    from test_emulate_rt import MS, emulate, feedback, sync

    # the first SYNC 0.7 ms late compared with the others: after re-centring the grid on
    # the typical arrival, SYNC k samples at plant time k * 10 ms, as in lockstep
    script = [(10 * MS + 700_000, sync(0))]
    script += [((10 * k + 10) * MS, sync(k)) for k in range(1, 25)]
    _emu, bus, s = emulate(script, 0.27)
    samples = {f.sync: f.sample_time_us for _, f in feedback(bus, 1)}
    assert {k: samples[k] for k in range(11, 25)} == {k: 10_000 * k for k in range(11, 25)}
    assert s["anchor_shift_us"] == -700.0
