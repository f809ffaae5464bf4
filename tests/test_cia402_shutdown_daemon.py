"""Issue 17 shutdown, through the daemon's real path: the real Daemon stopped as by SIGTERM in
the simulated cia402 world (deterministic, simulated clock). After the stop every drive is
disabled (confirmed), its heartbeat consumer stopped (confirmed) before our last heartbeat,
and 2 s later none has latched an error (0x1001 = 0, no EMCY 0x8130)."""

from __future__ import annotations

import logging
from typing import Any

import pytest
from stickslip_fw.runtime.daemon import Daemon
from stickslip_fw.wire.ds402 import State
from stickslip_sim.harness.faults.cia402_world import Cia402World
from stickslip_sim.harness.faults.matrix_cia402 import cia402_config

NODES = [1, 2, 3, 4, 5, 6]


def _sigterm_run(release: bool = True) -> tuple[Cia402World, dict[str, Any]]:
    c = cia402_config()
    w = Cia402World(c)
    bus = w.bus()
    holder: list[Daemon] = []

    def sleep_then_signal(s: float) -> None:
        w.sleep(s)
        if w.t >= 0.8 and holder and holder[0].stop_reason is None:
            holder[0].request_stop("SIGTERM")  # what the signal handler does

    d = Daemon(c, bus, w.clock, sleep_then_signal, rt=False, wall=w.wall, trace="",
               force=True)
    holder.append(d)
    if not release:
        d.profile.release_messages = lambda: []  # type: ignore[attr-defined]
    try:
        summary = d.run(3.0)  # (a bound: the signal comes at 0.8 s)
    finally:
        bus.shutdown()
    w.run_idle(2.0)  # our heartbeat is gone now; the drives' consumers would fire
    return w, summary


def test_clean_stop_leaves_every_drive_disabled_without_a_latched_error(
        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.CRITICAL, "stickslip_fw")
    w, s = _sigterm_run()
    assert s["stop_reason"] == "SIGTERM"
    assert s["shutdown"]["disabled_confirmed"] == NODES
    assert s["shutdown"]["consumer_stopped_confirmed"] == NODES
    assert s["problems"] == []  # exit 0
    for n in NODES:
        assert w.cia.value(n, 0x1001) == 0 and w.cia.value(n, 0x603F) == 0
        assert w.state(n) in (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON)
        assert w.cia.value(n, 0x1016, 1) == 0


def test_without_the_consumer_stop_every_drive_latches_0x8130_and_it_is_reported(
        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.CRITICAL, "stickslip_fw")
    w, s = _sigterm_run(release=False)  # the shutdown as it was before issue 17
    assert any("not confirmed stopped" in p for p in s["problems"])  # non-zero exit
    assert all(w.cia.value(n, 0x603F) == 0x8130 for n in NODES)
