"""The end of a run (docs/daemon.md, "The end of a run"), without processes: the last control
tick is the last deadline before the end, the same for the daemon (its summary, its trace, its
frames) and lockstep; the stop's frames follow it and are no control tick (tests/hil_env.py's
``split_end``, which the HIL comparisons use)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cantools
import pytest
from hil_env import COMMAND_IDS, by_tick, split_end
from stickslip_dbc import dbc_path
from stickslip_fw.config import default_config, wheel_setups
from stickslip_fw.runtime.scheduler import control_ticks
from stickslip_fw.runtime.trace import read_trace
from stickslip_sim.config import build_drives, build_plant, emulator_config_of
from stickslip_sim.harness.lockstep import LockstepRunner
from test_daemon import Rig

PERIOD_NS = 10_000_000


@pytest.mark.parametrize(("duration", "ticks"), [
    (0.05, 5), (0.025, 3), (0.02, 2), (0.0201, 3), (2.2, 220), (60.0, 6000), (0.0, 0)])
def test_control_ticks_are_the_deadlines_before_the_end(duration: float, ticks: int) -> None:
    assert control_ticks(duration, PERIOD_NS) == ticks
    with pytest.raises(ValueError, match="period_ns"):
        control_ticks(1.0, 0)


def _daemon_run(duration: float, trace: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """A daemon run on the fake clock and scripted drives; (summary, the bus as the HIL
    tests read it: ``decoded`` frames and the summary as ``daemon``)."""
    rig = Rig(trace=trace)
    try:
        s = rig.daemon.run(duration=duration)
    finally:
        rig.bus.shutdown()
        rig.peer.bus.shutdown()
    db = cantools.database.load_file(str(dbc_path()))
    decoded = [(t * 1e-9, m.arbitration_id,
                db.decode_message(m.arbitration_id, m.data, decode_choices=False))
               for t, m in rig.peer.log]
    return s, {"decoded": decoded, "daemon": s}


@pytest.mark.parametrize("duration", [0.05, 0.025, 0.3])
def test_the_daemon_and_lockstep_end_at_the_same_control_tick(duration: float,
                                                              tmp_path: Path) -> None:
    """The daemon's ticks, its trace's ticks and its control ticks on the bus are the
    deadlines before the end, and lockstep runs as many (0.025 s: 3, where rounding the
    duration to ticks gave lockstep 2); the trace's last torques are the last control tick's
    commands, and the stop (zero torque, disabled) is in no control tick."""
    s, bus = _daemon_run(duration, tmp_path / "trace.csv")
    n = control_ticks(duration, PERIOD_NS)
    cfg = default_config()
    emu = emulator_config_of(cfg)
    ls = LockstepRunner(wheel_setups(cfg, "traction"), build_plant(emu), build_drives(emu),
                        cfg.loop.period).run(duration)
    assert s["ticks"] == ls.ticks == n and s["skipped"] == 0
    tr = read_trace(tmp_path / "trace.csv")
    ts = sorted({float(t) for t in tr["t"]})
    assert len(ts) == n and ts[-1] == pytest.approx((n - 1) * 0.01)
    last = {int(w): float(q) for t, w, q in zip(tr["t"], tr["wheel"], tr["torque"], strict=True)
            if float(t) == ts[-1]}
    ticks, stop = split_end(bus)
    assert len(ticks) == n
    for tick in ticks:
        assert sum(i in COMMAND_IDS for i, _ in tick) == 6
    got = {i - 0x200: sig["torque"] for i, sig in ticks[-1] if i in COMMAND_IDS}
    assert got == pytest.approx(last, abs=0.0006) and any(abs(q) > 0.001 for q in got.values())
    cmds = [sig for i, sig in stop if i in COMMAND_IDS]
    assert stop[0][0] in COMMAND_IDS and len(cmds) == 6 * s["shutdown"]["syncs_sent"]
    assert all(c["torque"] == 0.0 and not c["enable"] for c in cmds)
    # counted by SYNC groups alone, the stop's first round lands in the last control tick
    # (the failure: zero torque at tick n - 1); split_end keeps it out
    naive = {i - 0x200: sig["torque"] for i, sig in by_tick(bus)[n - 1] if i in COMMAND_IDS}
    assert naive != got and set(naive.values()) == {0.0}


@pytest.mark.parametrize(("stall_ticks", "at"), [(23.5, 27), (5.5, 10), (40.0, 5)])
def test_a_stall_across_the_end_counts_only_the_runs_deadlines_skipped(
        stall_ticks: float, at: int) -> None:
    """The daemon stalls ``stall_ticks`` periods at the SYNC of tick ``at`` of a 0.3 s run
    (30 control ticks): ticks + skipped is the run's 30, whether the stall ends inside the
    run or past its end (a make test run counted 286 + 37 = 323 of 300: the deadlines a stall
    skipped after the end were counted), and overruns cover the skipped."""
    rig = Rig()
    rig.on_tick(at, lambda p, m: setattr(p.clock, "ns",
                                         p.clock.ns + int(stall_ticks * PERIOD_NS)))
    s = rig.run(30)
    assert s["ticks"] + s["skipped"] == control_ticks(0.3, PERIOD_NS) == 30, s
    assert 0 < s["skipped"] <= s["overruns"] and s["ticks"] >= at + 1
