"""The DBCs carry cycle times (``GenMsgCycleTime``), and they are the ones the
firmware and the emulator keep.

The periods are measured: a lockstep run of the daemon's node against the emulated drives
(native and cia402) records the simulated time of every frame sent, and each periodic
message's median interval must equal its ``cycle_time`` as cantools loads it. Event frames
(tuning, SDO, NMT, EMCY) have none."""

from __future__ import annotations

import itertools
import statistics
from collections import defaultdict
from typing import Any

import cantools
import pytest
from stickslip_dbc import cia402_dbc_path, dbc_path
from stickslip_fw.config import DrivesConfig, default_config, wheel_setups
from stickslip_fw.node import REJECTS_EVERY
from stickslip_sim.config import EmulatorConfig
from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario

CFG = default_config()
PERIOD_MS = round(CFG.loop.period * 1000)
EVENT_FRAMES = ("TUNE_", "SDO_", "NMT", "EMCY_", "TPDO2_")


def _measured(profile: str) -> dict[int, int]:
    """Frame id -> median interval [ms] of what a 1.2 s lockstep run sends."""
    setups = wheel_setups(CFG)
    plant = WheelScenario().wheels([s.node for s in setups])
    # (the runner's [drives] is DrivesConfig(profile=profile))
    runner = LockstepRunner(setups, plant, period=CFG.loop.period, profile=profile)
    seen: dict[int, list[float]] = defaultdict(list)
    for bus in (runner.ctrl_bus, runner.drive_bus):
        send = bus.send

        def recording(msg: Any, timeout: float | None = None, _send: Any = send) -> None:
            seen[msg.arbitration_id].append(runner.clock())
            _send(msg, timeout)

        bus.send = recording  # type: ignore[method-assign]
    runner.run(1.2)
    return {fid: round(1000 * statistics.median(b - a for a, b in itertools.pairwise(ts)))
            for fid, ts in seen.items() if len(ts) >= 3}


def _db(path: Any) -> cantools.database.can.Database:
    db = cantools.database.load_file(str(path), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    return db


@pytest.mark.parametrize("profile,path", [("native", dbc_path()), ("cia402", cia402_dbc_path())])
def test_cycle_times_are_what_the_bus_carries(profile: str,
                                              path: Any) -> None:
    db = _db(path)
    measured = _measured(profile)
    checked = 0
    for m in db.messages:
        if m.name.startswith(EVENT_FRAMES):  # on demand (the config read-back's SDO too)
            assert m.cycle_time is None, m.name
        elif m.frame_id in measured:
            assert m.cycle_time == measured[m.frame_id], (m.name, m.cycle_time,
                                                          measured[m.frame_id])
            checked += 1
    # SYNC, 6 x (feedback, command, telemetry, heartbeat), status, rejects (+ the controller's
    # heartbeat on cia402)
    assert checked >= 1 + 6 * 4 + 2


def test_cycle_times_follow_the_firmware_and_emulator_constants() -> None:
    """What the lockstep cannot show (PLANT_TRUTH is sent by the wall-clock emulator only),
    and the sources of the figures: the loop period, REJECTS_EVERY, the heartbeats."""
    db = _db(dbc_path())
    ct = {m.name: m.cycle_time for m in db.messages}
    hb_ms = round(EmulatorConfig().heartbeat_period * 1000)
    for n in range(1, 7):
        for fam in ("DRIVE_FEEDBACK", "DRIVE_COMMAND", "CTRL_TELEMETRY", "PLANT_TRUTH"):
            assert ct[f"{fam}_{n}"] == PERIOD_MS, (fam, n)
        assert ct[f"DRIVE_HEARTBEAT_{n}"] == hb_ms
    assert ct["SYNC"] == ct["CTRL_STATUS"] == PERIOD_MS
    assert ct["CTRL_REJECTS"] == REJECTS_EVERY * PERIOD_MS
    assert ct["TUNE_REQUEST"] is None and ct["TUNE_RESPONSE"] is None
    cia = {m.name: m.cycle_time for m in _db(cia402_dbc_path()).messages}
    hb = DrivesConfig().heartbeat_ms
    assert all(cia[f"HEARTBEAT_{n}"] == hb for n in range(1, 7)) and cia["CTRL_HEARTBEAT"] == hb
    assert all(cia[f"{k}_{n}"] == PERIOD_MS for k in ("TPDO1", "RPDO1") for n in range(1, 7))
