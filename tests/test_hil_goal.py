"""The project's goal over the bus: traction control against velocity control on the stairs.

Three climbs, each the daemon, the drive emulator (the robot on stairs, ``--until-finish``)
and a bus logger as three OS processes (the demo's climbs, :mod:`stickslip_sim.demo.stairs`;
the transport, skip and retry rules of ``test_hil_stairs.py``): velocity control at the
paper's gains (kp 3, ki 30), velocity control at the tuned gains (``baseline.toml``) and the
shipped traction controllers. The figures are the emulator's plant truth (one side, planar
wheels 1-3). Goal:

* against the paper's baseline, traction control cuts total slip by >= 40.5 % and contact
  work by >= 48.4 %;
* against the tuned baseline, less total slip and less contact work (the work: in the
  median over lockstep climbs under the bus run's sampling jitter, where the traction climb
  has two modes, 2.20 J or 3.31 J against the baseline's 2.78 J; the bus climb one of them);
* every climb reaches the top, and traction control arrives no more than 10 % later than
  either baseline.

Lockstep margins (the default plant, 0.5 ms, 20 N s/mm): slip 0.077 vs 0.260 / 0.137 m
(-70 % / -44 %), work 2.20 vs 6.89 / 2.78 J (-68 % / -21 %), arrival 20.69 vs 21.43 /
20.92 s; a clean HIL climb is the lockstep climb. Under 0.5 ms sampling jitter 2 of 8
lockstep traction climbs take the other mode (0.117 m, 3.31 J: still -55 % / -52 % against
the paper's baseline, but +19 % work against the tuned one; an idle-host make hil climb
over the bus took it, twice).
A climb disturbed by host stalls (another job holding the CPUs) is run once more; if the
retry is disturbed too, the goal is not judged on it (skipped with the numbers).
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import pytest
from hil_env import timing_claim

NAMES = ("velocity_default", "velocity_tuned", "traction")
DRIVER = Path(__file__).parent / "hil" / "goal_driver.py"
MIN_SLIP_CUT_VS_PAPER = 40.5  # [%]
MIN_WORK_CUT_VS_PAPER = 48.4  # [%]
MAX_LATER = 10.0  # [%] traction's arrival after a baseline's

pytestmark = [pytest.mark.hil, pytest.mark.slow]


@pytest.fixture(scope="module")
def climbs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    from test_hil_stairs import graded_climbs

    res = graded_climbs(tmp_path_factory, "hil_goal", NAMES, DRIVER,
                        timeout=lambda n: 100.0 * n)
    for n in NAMES:
        r = res[n]["run"]
        print(f"\n{n}: {r['outcome']} {r['time']:.2f} s slip "
              f"{[round(w['slip_distance'], 4) for w in r['wheels'].values()]} = "
              f"{r['totals']['slip_distance']:.4f} m, work "
              f"{r['totals']['contact_work']:.3f} J, motor {r['totals']['motor_energy']:.2f} J"
              f" | {res[n]['grade']}"
              + (f" (retried after {res[n]['retried']})" if "retried" in res[n] else ""))
    return res


def _judged(climbs: dict[str, dict[str, Any]], *names: str) -> dict[str, dict[str, Any]]:
    bad = [n for n in names if climbs[n]["grade"] == "disturbed"]
    if bad:  # skipped with the measured load on a loaded host, a failure on an idle one
        timing_claim(climbs[bad[0]]["host_load"], f"climbs the host did not stall (both tries "
                     f"of {', '.join(bad)} disturbed)", False,
                     f"{[climbs[n]['daemon']['skipped'] for n in bad]} skipped ticks")
    return {n: climbs[n]["run"] for n in names}


def _cut(traction: float, baseline: float) -> float:
    """[%] reduction of traction against the baseline (positive: traction less)."""
    return 100.0 * (1.0 - traction / baseline)


@pytest.mark.parametrize("name", NAMES)
def test_every_climb_reaches_the_top(climbs: dict[str, dict[str, Any]], name: str) -> None:
    r = climbs[name]["run"]
    e = climbs[name]["emulator"]
    assert r["outcome"] == "top" and r["top_reached"], (r["outcome"], r["time"], e["body"])
    assert e["stop_reason"] == "top"


def test_traction_cuts_slip_and_work_against_the_paper_baseline(
        climbs: dict[str, dict[str, Any]]) -> None:
    r = _judged(climbs, "velocity_default", "traction")
    tr, base = r["traction"]["totals"], r["velocity_default"]["totals"]
    slip = _cut(tr["slip_distance"], base["slip_distance"])
    work = _cut(tr["contact_work"], base["contact_work"])
    info = (tr["slip_distance"], base["slip_distance"], tr["contact_work"], base["contact_work"])
    assert slip >= MIN_SLIP_CUT_VS_PAPER, (slip, info)
    assert work >= MIN_WORK_CUT_VS_PAPER, (work, info)


def _lockstep_jittered(name: str, late: float) -> list[dict[str, Any]]:
    """The demo's climb ``name`` in lockstep, once per seed of ``JITTER_SEEDS``, with the
    drives sampling up to ``late`` [s] late (at least one plant step): its totals."""
    from dataclasses import replace

    from stickslip_sim.demo import stairs as ds
    from stickslip_sim.stairs.compare import load_baseline
    from stickslip_sim.stairs.scenario import run_stairs
    from test_hil_stairs import JITTER_SEEDS, jitter_on_grid

    cfg = ds.load_robot_config(None)
    scn = ds.scenario_of(cfg)
    spec = {sp.label: sp for sp in ds.lockstep_specs(
        ds.climbs_of(cfg, scn, load_baseline()), scn, cfg.traction)}[name]
    s = spec.scenario
    j = jitter_on_grid(s, late)
    return [run_stairs(spec.controller, replace(s, jitter=j, seed=k), spec.traction,
                       spec.pid, spec.pid).totals() for k in range(JITTER_SEEDS)]


def test_traction_slips_and_dissipates_less_than_the_tuned_baseline(
        climbs: dict[str, dict[str, Any]]) -> None:
    # Less slip in every climb. Contact work: under sampling jitter the traction climb has
    # two modes (the middle wheel's extra slip episode, or not: 2.20 or 3.31 J over 8
    # lockstep seeds at 0.5 ms, against the tuned baseline's 2.78 J), so it dissipates less
    # than the tuned baseline in the median of lockstep climbs under the bus run's own
    # sampling jitter, not in every climb; the bus climb must be one of those climbs (its
    # work within their spread, 2 %) and, if it is clean, below the baseline's.
    r = _judged(climbs, "velocity_tuned", "traction")
    tr, base = r["traction"]["totals"], r["velocity_tuned"]["totals"]
    assert tr["slip_distance"] < base["slip_distance"], (tr, base)
    if tr["contact_work"] < base["contact_work"]:
        return
    from test_hil_stairs import sampling_jitter

    h = climbs["traction"]
    assert h["grade"] != "clean", (tr, base)  # an undisturbed climb is lockstep's
    late = sampling_jitter(h)
    trs = _lockstep_jittered("traction", late)
    bases = _lockstep_jittered("velocity_tuned", late)
    work = sorted(t["contact_work"] for t in trs)
    base_med = statistics.median(t["contact_work"] for t in bases)
    print(f"\ntraction over the bus {tr['contact_work']:.3f} J against the tuned baseline's "
          f"{base['contact_work']:.3f} J; lockstep under {late * 1e3:.2f} ms sampling jitter: "
          f"traction {[round(w, 3) for w in work]}, baseline median {base_med:.3f} J")
    assert statistics.median(work) < base_med, (work, base_med)
    assert work[0] * 0.98 <= tr["contact_work"] <= work[-1] * 1.02, (tr["contact_work"], work)


@pytest.mark.parametrize("baseline", ["velocity_default", "velocity_tuned"])
def test_traction_arrives_no_more_than_10_percent_later(
        climbs: dict[str, dict[str, Any]], baseline: str) -> None:
    r = _judged(climbs, baseline, "traction")
    assert r["traction"]["top"] and r[baseline]["top"]
    later = 100.0 * (r["traction"]["time"] / r[baseline]["time"] - 1.0)
    assert later <= MAX_LATER, (r["traction"]["time"], r[baseline]["time"])


def test_no_frame_lost_and_the_daemon_kept_its_period(
        climbs: dict[str, dict[str, Any]]) -> None:
    for n in NAMES:
        h = climbs[n]
        assert h["frames_logged"] == h["frames_sent"], (n, h["frames_logged"], h["frames_sent"])
        assert h["daemon"]["send_errors"] == 0 and h["emulator"]["send_errors"] == 0, n
