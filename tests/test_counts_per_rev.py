"""Counts per wheel revolution from the config: encoder lines x quadrature x gear ratio."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from stickslip_fw.config import ConfigError, DrivesConfig, default_config, load_config
from stickslip_fw.core.encoder import COUNTS_PER_REV, counts_per_rev
from stickslip_fw.core.params import PIDParams, TractionParams
from stickslip_fw.node import WheelSetup
from stickslip_sim.config import emulator_config_of
from stickslip_sim.drives.model import DriveParams
from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario


def _load(tmp_path: Path, drives: str) -> Any:
    p = tmp_path / "robot.toml"
    p.write_text(f"[drives]\n{drives}\n")
    return load_config(p)


def test_default_is_todays_160000() -> None:
    assert COUNTS_PER_REV == 160_000 == counts_per_rev(500, 4, 80)
    assert default_config().drives.counts_per_rev == 160_000
    assert DriveParams().counts_per_rev == 160_000
    assert emulator_config_of(default_config()).drive.counts_per_rev == 160_000


def test_other_encoder_and_gear_from_the_config(tmp_path: Path) -> None:
    c = _load(tmp_path, "encoder_lines = 1000\nquadrature = 4\ngear_ratio = 40")
    assert c.drives.counts_per_rev == 160_000
    c = _load(tmp_path, "encoder_lines = 1024\nquadrature = 4\ngear_ratio = 51")
    assert c.drives.counts_per_rev == 208_896
    assert emulator_config_of(c).drive.counts_per_rev == 208_896  # the emulator's encoders


@pytest.mark.parametrize(("text", "key"), [
    ("encoder_lines = 0", "encoder_lines"),
    ("encoder_lines = 500.5", "encoder_lines"),
    ('encoder_lines = "500"', "encoder_lines"),
    ("quadrature = 3", "quadrature"),
    ("quadrature = true", "quadrature"),
    ("encoder_lines = 333\nquadrature = 1\ngear_ratio = 1.5", "gear_ratio"),  # 499.5
    ("encoder_lines = 1000000\ngear_ratio = 100", "encoder_lines"),  # 4e8 counts
])
def test_bad_values_are_refused_in_one_line(tmp_path: Path, text: str, key: str) -> None:
    with pytest.raises(ConfigError) as ei:
        _load(tmp_path, text)
    msg = str(ei.value)
    assert "\n" not in msg and f"[drives] {key}" in msg and "robot.toml" in msg


def _spin(profile: str, cfg: DrivesConfig) -> tuple[float, float, int]:
    """A free-ish wheel under the velocity controller for 1 s: (controller omega, plant
    omega, drive count)."""
    scn = WheelScenario()
    setups = [WheelSetup(2, "velocity", TractionParams(period=scn.period),
                         PIDParams(period=scn.period, radius=scn.wheel.r, v_ref=0.3))]
    r = LockstepRunner(setups, scn.wheels((2,)), None, scn.period,
                       profile=profile, drives_cfg=cfg)  # type: ignore[arg-type]
    for _ in range(100):
        r.tick()
    omega_ctl = float(r.rows[-1][r.columns.index("omega")])  # what the controller saw
    return omega_ctl, r.plant.omega(2), r.drives[2].params.counts_per_rev


@pytest.mark.parametrize("profile", ["native", "cia402"])
def test_lockstep_controller_sees_the_plants_wheel_speed(profile: str) -> None:
    base = DrivesConfig(profile=profile)  # type: ignore[arg-type]
    other = replace(base, encoder_lines=1024, gear_ratio=51.0)  # 208,896 counts/rev
    for cfg in (base, other):
        omega_ctl, omega_plant, cpr = _spin(profile, cfg)
        assert cpr == cfg.counts_per_rev  # the emulated encoders count what the config says
        assert abs(omega_plant) > 0.5  # the wheel turns
        assert omega_ctl == pytest.approx(omega_plant, rel=0.05)


def test_lockstep_refuses_drives_that_count_otherwise() -> None:
    scn = WheelScenario()
    cfg = DrivesConfig(encoder_lines=1000)  # 320,000
    with pytest.raises(ValueError, match="counts_per_rev 160000 differs"):
        LockstepRunner([WheelSetup(2, "velocity")], scn.wheels((2,)), DriveParams(),
                       scn.period, drives_cfg=cfg)
    assert math.isclose(cfg.counts_per_rev, 320_000)
