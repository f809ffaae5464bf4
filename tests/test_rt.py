"""Real-time setup. Anything that changes scheduling runs in a child process so pytest itself is
never left SCHED_FIFO or memory-locked."""

from __future__ import annotations

import gc
import json
import logging
import os
import subprocess
import sys
import textwrap

import pytest
from stickslip_fw.runtime.rt import RtConfig, RtError, apply_rt, freeze_gc, restore_gc, undo_rt

IS_ROOT = os.geteuid() == 0

CHILD = textwrap.dedent(
    """
    import json, os, sys
    from stickslip_fw.runtime.rt import RtConfig, apply_rt, undo_rt
    cfg = RtConfig(priority=int(sys.argv[1]), cpus=(int(sys.argv[2]),), mlockall=True,
                   gc_freeze=True)
    rep = apply_rt(cfg, require=True)
    policy = os.sched_getscheduler(0)
    with open("/proc/self/status") as f:
        vmlck = [l.split()[1] for l in f if l.startswith("VmLck:")][0]
    out = {
        "policy": policy & ~os.SCHED_RESET_ON_FORK,
        "reset_on_fork": bool(policy & os.SCHED_RESET_ON_FORK),
        "priority": os.sched_getparam(0).sched_priority,
        "affinity": sorted(os.sched_getaffinity(0)),
        "vmlck_kb": int(vmlck),
        "steps": {s.name: s.applied for s in rep.steps},
    }
    import gc
    out["gc_enabled"] = gc.isenabled()
    undo_rt(rep)
    with open("/proc/self/status") as f:
        vmlck = [l.split()[1] for l in f if l.startswith("VmLck:")][0]
    out["after_undo"] = {
        "policy": os.sched_getscheduler(0),
        "affinity": sorted(os.sched_getaffinity(0)),
        "vmlck_kb": int(vmlck),
        "gc_enabled": gc.isenabled(),
    }
    print(json.dumps(out))
    """
)


@pytest.mark.skipif(
    not IS_ROOT, reason="not root: SCHED_FIFO / mlockall need CAP_SYS_NICE, CAP_IPC_LOCK"
)
def test_sched_fifo_affinity_mlockall_applied_in_child_and_undone() -> None:
    cpu = min(os.sched_getaffinity(0))
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, "10", str(cpu)],
        capture_output=True,
        text=True,
        timeout=20,
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["policy"] == os.SCHED_FIFO
    assert out["reset_on_fork"] is True
    assert out["priority"] == 10
    assert out["affinity"] == [cpu]
    assert out["vmlck_kb"] > 0
    assert out["gc_enabled"] is False
    assert out["steps"] == dict.fromkeys(("affinity", "sched_fifo", "mlockall", "gc_freeze"), True)
    after = out["after_undo"]
    assert after["policy"] == os.SCHED_OTHER
    assert after["affinity"] == sorted(os.sched_getaffinity(0))
    assert after["vmlck_kb"] == 0
    assert after["gc_enabled"] is True
    # pytest itself was untouched
    assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_OTHER


def test_require_with_impossible_cpu_raises_one_line() -> None:
    before = os.sched_getaffinity(0)
    with pytest.raises(RtError) as info:
        apply_rt(RtConfig(cpus=(999,)), require=True)
    msg = str(info.value)
    assert "\n" not in msg
    assert "affinity" in msg and "999" in msg and "EINVAL" in msg
    assert os.sched_getaffinity(0) == before


def test_not_required_failure_is_warned_and_reported(caplog: pytest.LogCaptureFixture) -> None:
    before = os.sched_getaffinity(0)
    with caplog.at_level(logging.WARNING, logger="stickslip_fw.runtime.rt"):
        rep = apply_rt(RtConfig(cpus=(999,)))
    assert not rep.ok
    assert rep.step("affinity").failed and rep.step("affinity").errno == 22
    assert not rep.step("sched_fifo").requested and not rep.step("sched_fifo").applied
    assert len(rep.warnings) == 1 and "999" in rep.warnings[0]
    assert any("affinity" in r.getMessage() for r in caplog.records)
    assert os.sched_getaffinity(0) == before
    undo_rt(rep)  # nothing applied: a no-op


def test_require_failure_undoes_applied_steps() -> None:
    # gc_freeze succeeds, affinity fails: require=True must restore the gc before raising.
    assert gc.isenabled()
    with pytest.raises(RtError):
        apply_rt(RtConfig(cpus=(999,), gc_freeze=True), require=True)
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_nothing_requested_is_ok() -> None:
    cfg = RtConfig()
    assert not cfg.requested
    rep = apply_rt(cfg, require=True)
    assert rep.ok and rep.warnings == ()
    assert not any(s.applied for s in rep.steps)


@pytest.mark.parametrize(
    "kwargs",
    [{"priority": 100}, {"priority": -1}, {"priority": True}, {"cpus": (-1,)}, {"cpus": (1.5,)}],
)
def test_config_validation(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        RtConfig(**kwargs)


def test_freeze_and_restore_gc() -> None:
    assert gc.isenabled()
    try:
        was = freeze_gc()
        assert was is True
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
    finally:
        restore_gc()
    assert gc.isenabled() and gc.get_freeze_count() == 0
