"""The project's goal over the bus: traction control against velocity control on the stairs.

Three climbs, each the daemon, the drive emulator (the robot on stairs, ``--until-finish``)
and a bus logger as three OS processes (the demo's climbs, :mod:`stickslip_sim.demo.stairs`;
the transport, skip and retry rules of ``test_hil_stairs.py``): velocity control at the
paper's gains (kp 3, ki 30), velocity control at the tuned gains (``baseline.toml``) and the
shipped traction controllers. The figures are the emulator's plant truth (one side, planar
wheels 1-3). Goal:

* against the paper's baseline, traction control cuts total slip by >= 40.5 % and contact
  work by >= 48.4 %;
* against the tuned baseline, less total slip and less contact work;
* every climb reaches the top, and traction control arrives no more than 10 % later than
  either baseline.

Lockstep margins (this machine): slip 0.073 vs 0.260 / 0.133 m (-72 % / -45 %), work 2.05
vs 6.82 / 2.70 J (-70 % / -24 %), arrival 20.68 vs 20.91 / 21.44 s; a clean HIL climb is
the lockstep climb, a jittered one within a few per cent of it (``test_hil_stairs.py``).
A climb disturbed by host stalls (another job holding the CPUs) is run once more; if the
retry is disturbed too, the goal is not judged on it (skipped with the numbers).
"""

from __future__ import annotations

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


def test_traction_slips_and_dissipates_less_than_the_tuned_baseline(
        climbs: dict[str, dict[str, Any]]) -> None:
    r = _judged(climbs, "velocity_tuned", "traction")
    tr, base = r["traction"]["totals"], r["velocity_tuned"]["totals"]
    assert tr["slip_distance"] < base["slip_distance"], (tr, base)
    assert tr["contact_work"] < base["contact_work"], (tr, base)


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
