"""Issue 17 shutdown: after a SIGKILL of the daemon the drives' heartbeat consumer fires (EMCY
0x8130, QUICK STOP ACTIVE); ``stickslip drives reset`` clears that too, not only FAULT.

The crash is made deterministically: the real Daemon in the simulated cia402 world, ended
without its shutdown, and the world run on for 1 s; then those very drives are put on a
virtual bus for the CLI (as ``stickslip emulate`` serves them)."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterator

import pytest
from stickslip_fw.wire.ds402 import State
from stickslip_sim.harness.faults.matrix_cia402 import run_daemon
from test_drives_cli import FAST, Slaves, run

NODES = (1, 2, 3, 4, 5, 6)


@pytest.fixture
def crashed(caplog: pytest.LogCaptureFixture) -> Iterator[Slaves]:
    caplog.set_level(logging.CRITICAL, "stickslip_fw")
    r = run_daemon(0.5, kill=True, idle_after=1.0)  # SIGKILL: no disable, no consumer stop
    w = r.world
    for n in NODES:
        assert w.state(n) is State.QUICK_STOP_ACTIVE, w.state(n)
        assert w.cia.value(n, 0x1001) != 0 and w.cia.value(n, 0x603F) == 0x8130
    s = Slaves(NODES)
    with s.lock:  # the crashed drives, on the bus from their own time on
        s.emu = w.cia
        s._t0 = time.monotonic() - w.cia.t
    yield s
    s.close()


def test_reset_clears_quick_stop_and_the_latched_heartbeat_error(crashed: Slaves) -> None:
    code, out = run(crashed, "reset", *map(str, NODES), "--json", *FAST)
    assert code == 0, out
    res = json.loads(out)
    assert all(r["before"] == "QUICK STOP ACTIVE" and r["reset_sent"] for r in res), res
    assert all(r["after"] == "SWITCH ON DISABLED" and r["error_register"] == 0 for r in res)
    with crashed.lock:
        for n in NODES:
            assert crashed.emu.state(n) is State.SWITCH_ON_DISABLED
            assert crashed.emu.value(n, 0x1001) == 0


def test_reset_of_a_quick_stop_without_error_is_a_disable_voltage(crashed: Slaves) -> None:
    with crashed.lock:  # node 3: the error gone (its heartbeat came back), still stopped
        crashed.emu.slaves[3].drive_state.error_register = 0
        crashed.emu.slaves[3].drive_state.error_code = 0
    code, out = run(crashed, "reset", "3", *FAST)
    assert code == 0, out
    assert "QUICK STOP ACTIVE -> SWITCH ON DISABLED by disable voltage" in out
    assert crashed.cw_writes[3] == [0x0000]
