"""``stickslip design traction`` and stickslip_sim.stairs.param_design (eqs. 7-8)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.config import ROBOT_TRACTION, load_config
from stickslip_sim.stairs import param_design as pd

NAMES = ("alpha_max", "k_i", "sigma", "release", "restick_alpha", "hold_time", "slow_band",
         "k_slow", "gov_kp", "gov_ki", "v_ref", "radius")


def _run(*args: object) -> Any:
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def design() -> pd.TractionDesign:
    """One design of the shipped robot (a kinematic-incompatibility and a velocity climb)."""
    return pd.design_traction()


@pytest.fixture
def cached(monkeypatch: pytest.MonkeyPatch, design: pd.TractionDesign) -> None:
    """The CLI gets the module's design instead of climbing again."""
    monkeypatch.setattr(pd, "design_traction", lambda *a, **k: design)


def test_design_values_and_their_reasons(design: pd.TractionDesign) -> None:
    vals = {v.name: v for v in design.values}
    assert tuple(vals) == NAMES
    e7, e8 = design.eq7, design.eq8
    # eq. 7: above the largest kinematic-incompatibility acceleration + margin, rounded up
    assert e7["max_alpha"] + 1.0 <= vals["alpha_max"].value < e7["max_alpha"] + 1.1 + 1e-9
    # eq. 8 by hand from its inputs: ((mu_s - mu_k) N r + k_i t_r) / J, t_r = 2 dt + 1/sigma
    i = design.inputs
    assert e8["t_r"] == pytest.approx(2 * 0.01 + 1 / 100)
    want = ((i["mu_s"] - i["mu_k"]) * e8["n_low"] * i["r"] + i["k_i"] * e8["t_r"]) / i["J"]
    assert e8["a_reach"] == pytest.approx(want)
    assert e8["ok"] == (e8["a_reach"] > vals["alpha_max"].value) and design.ok == e8["ok"]
    assert e8["n_low"] == min(i["loads"][w]["n_low"] for w in (2, 3))
    # release below mu_k / mu_s, so the wheel decelerates after a breakaway
    assert 0.0 < vals["release"].value < i["mu_k"] / i["mu_s"]
    assert vals["restick_alpha"].value < -design.eq7["p99_alpha"]
    assert vals["slow_band"].value >= vals["release"].value
    assert vals["k_i"].value == ROBOT_TRACTION.k_i and vals["sigma"].value == ROBOT_TRACTION.sigma
    for v in design.values:
        assert v.reason and v.shipped == getattr(ROBOT_TRACTION, v.name)
    p = design.traction_params(ROBOT_TRACTION)  # valid parameters
    assert p.variant.value == "governed" and p.alpha_max == vals["alpha_max"].value


def test_wheel_loads_from_a_trace() -> None:
    cols = ("t", "wheel", "normal_force")
    rows: list[tuple[object, ...]] = []
    for k in range(11):
        for w in (1, 2, 3):
            rows.append((k * 0.01, w, 0.0 if (w == 2 and k < 1) else 10.0 * k + w))
    loads = pd.wheel_loads(cols, rows, 0.01, quantile=0.1, smooth=0.01)
    # wheel 1: 1, 11, ..., 101 in contact: p10 = 11, median 51; rate 1000 N/s everywhere
    assert loads[1]["n_low"] == pytest.approx(11.0) and loads[1]["n_median"] == pytest.approx(51.0)
    assert loads[1]["dn_dt_p75"] == pytest.approx(1000.0)
    # wheel 2 was off the ground in the first tick: 12 .. 102 in contact
    assert loads[2]["n_low"] == pytest.approx(21.0) and loads[2]["contact_fraction"] == 10 / 11
    with pytest.raises(ValueError, match="wheel 3 never touched"):
        pd.wheel_loads(cols, [(0.0, w, 0.0 if w == 3 else 5.0) for w in (1, 2, 3)], 0.01)


def test_cli_text() -> None:
    r = _run("design", "traction")
    assert r.exit_code == 0, r.output
    out = r.stdout
    assert "eq. 7: kinematic incompatibility" in out and "-> alpha_max" in out
    assert "eq. 8: after a breakaway at N =" in out and "t_r = 30 ms" in out
    for name in NAMES:
        assert f"  {name} " in out
    # the shipped alpha_max (8) differs from the derived one: both are printed
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("alpha_max"))
    assert "(shipped 8)" in line and "eq. 7" in line
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("k_i"))
    assert "shipped" not in line  # kept: equal


CONFIG = """\
# my robot
[loop]
period = 0.01  # tick

[traction]
alpha_max = 3.0  # threshold, comment kept
k_d = 5.0
"""


def test_cli_json_write_existing(tmp_path: Path, cached: None,
                                 design: pd.TractionDesign) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(CONFIG)
    r = _run("design", "traction", "--json", "--write", cfg)
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert set(doc["params"]) == set(NAMES) and doc["written"] == str(cfg)
    assert doc["params"]["release"]["shipped"] == ROBOT_TRACTION.release
    assert doc["eq8"]["ok"] is design.ok
    text = cfg.read_text()
    assert text.startswith("# my robot") and "# threshold, comment kept" in text
    assert "period = 0.01  # tick" in text
    t = load_config(cfg).traction
    want = design.params()
    assert t.variant.value == "governed"
    for k, v in want.items():
        if k != "variant":
            assert getattr(t, k) == v, k
    assert t.k_d == 5.0  # not derived: left alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.toml"]


def test_cli_write_missing_needs_force(tmp_path: Path, cached: None,
                                       design: pd.TractionDesign) -> None:
    new = tmp_path / "new.toml"
    r = _run("design", "traction", "--write", new)
    assert r.exit_code == 2 and "does not exist (--force creates it)" in r.output
    assert not new.exists()
    r = _run("design", "traction", "--write", new, "--force")
    assert r.exit_code == 0, r.output
    assert f"wrote [traction] (13 keys) to {new}" in r.stdout
    assert new.read_text().startswith("# Robot configuration: [traction] from")
    assert load_config(new).traction.alpha_max == design.params()["alpha_max"]
    r = _run("design", "traction", "--write", tmp_path / "nope" / "x.toml", "--force")
    assert r.exit_code == 2 and "is not a folder" in r.output


def test_cli_refuses_bad_friction() -> None:
    r = _run("design", "traction", "--mu-s", "0.5", "--mu-k", "0.5")
    # a usage error, one line, naming the option (mu_k below mu_s: else no stick-slip)
    lines = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
    assert r.exit_code == 2 and lines == [
        "Error: Invalid value for --mu-k: mu_k (0.5) must be below mu_s (0.5)"], r.output
