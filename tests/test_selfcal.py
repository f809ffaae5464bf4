"""The selfcal traction variant: selectable, the other variants unchanged, its friction
estimates against plant truth (flat ground +-10 %, the stairs +-20 %), its derived parameters.

The must-show figures are the same cases ``python -m stickslip_sim.stairs.estimates`` prints
(docs/controller.md, "Self-calibration").
"""

from __future__ import annotations

import itertools
import math
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import cantools
import pytest
from stickslip_dbc import dbc_path
from stickslip_fw.config import load_config, wheel_setups
from stickslip_fw.core.params import ParameterError, TractionParams, Variant, replace_validated
from stickslip_fw.core.selfcal import SelfcalState, selfcal_step
from stickslip_fw.core.traction import GovernedState, TractionController, TractionState
from stickslip_fw.node import REJECTS_EVERY, WheelSetup
from stickslip_fw.runtime.trace import ESTIMATE_COLUMNS, SIM_COLUMNS
from stickslip_fw.wire.frames import CtrlFriction
from stickslip_sim.drives.model import DriveParams
from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario, run_wheel
from stickslip_sim.stairs.estimates import flat_case, stairs_case, summary
from stickslip_sim.stairs.param_design import FREE_PARAMS, derive_selfcal

ROBOT_TOML = (Path(__file__).resolve().parents[1] / "sim_wheel" / "stickslip_sim" / "stairs"
              / "data" / "robot.toml")
INCOMPAT = (4.416, 2.243)  # [rad/s^2] eq. 7's climb on the reference stairs (max, p99)
SELFCAL_KEYS = ("wheel_j", "wheel_b", "slide_speed")


# --------------------------------------------------------------------------- selection


def test_selfcal_is_selected_by_the_variant_key(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text('[traction]\nvariant = "selfcal"\nwheel_j = 0.08\nrelease = 0.8\n')
    c = load_config(cfg)
    assert c.traction.variant is Variant.SELFCAL and c.traction.wheel_j == 0.08
    setups = [s for s in wheel_setups(c) if s.kind == "traction"]
    assert setups and all(s.traction.variant is Variant.SELFCAL for s in setups)
    ctl = TractionController(c.traction)
    assert isinstance(ctl.x, SelfcalState)
    out = ctl.step(0.0)
    assert out.friction_s == 0.0 and out.friction_k == 0.0  # no estimate before a cycle
    ctl.set_params(replace_validated(c.traction, variant=Variant.GOVERNED))
    assert isinstance(ctl.x, GovernedState)


@pytest.mark.parametrize("bad", [{"wheel_j": 0.0}, {"wheel_b": -0.1}, {"slide_speed": 0.0},
                                 {"variant": "adaptive"}])
def test_selfcal_keys_are_validated(bad: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        replace_validated(TractionParams(variant=Variant.SELFCAL), **bad)


@pytest.mark.parametrize("variant", [Variant.LITERAL, Variant.GOVERNED])
def test_other_variants_ignore_the_selfcal_keys(variant: Variant) -> None:
    base = TractionParams(variant=variant, alpha_max=3.0)
    other = replace_validated(base, wheel_j=0.5, wheel_b=0.3, slide_speed=0.2)
    assert {f.name for f in fields(TractionParams)} >= set(SELFCAL_KEYS)
    ca, cb = TractionController(base), TractionController(other)
    seq = [0.1, 0.1, 0.3, 0.6, 0.6, 0.5, 0.2, 0.2, 0.25, 0.3] * 5
    for w in seq:
        ra, rb = ca.step(w), cb.step(w)
        assert ra == rb and ca.x == cb.x
        assert ra.friction_s == 0.0 and ra.friction_k == 0.0
    assert isinstance(ca.x, GovernedState if variant is Variant.GOVERNED else TractionState)


def test_trace_columns_gain_the_estimates_only_with_a_selfcal_wheel() -> None:
    scn = WheelScenario(duration=0.2)
    assert run_wheel("traction", scn).columns == SIM_COLUMNS
    assert run_wheel("traction", scn, traction=TractionParams(
        variant=Variant.GOVERNED)).columns == SIM_COLUMNS
    res = run_wheel("traction", scn, traction=TractionParams(variant=Variant.SELFCAL))
    assert res.columns == SIM_COLUMNS + ESTIMATE_COLUMNS
    assert all(len(r) == len(res.columns) for r in res.rows)


# --------------------------------------------------------------------------- the estimator


def _blocked_wheel(p: TractionParams, n: float, mu_s: float, mu_k: float, ticks: int,
                   j: float = 0.06, r: float = 0.06) -> list[SelfcalState]:
    """A blocked wheel (eq. 1, B = 0) with ideal stick-slip friction, 1 ms Euler steps, the
    command applied one tick after it is computed (as the drives do), the encoder's velocity
    a mean over the tick."""
    x = SelfcalState()
    theta, w, stuck = 0.0, 0.0, True
    pending, applied = 0.0, 0.0
    out = []
    for _ in range(ticks):
        theta0 = theta
        for _ in range(10):
            if stuck and abs(applied) <= mu_s * n * r:
                w = 0.0
                continue
            stuck = False
            w += (applied - mu_k * n * r) / j * 1e-3
            if w <= 0.0:
                w, stuck = 0.0, True
            theta += w * 1e-3
        applied = pending
        x = selfcal_step(p, x, (theta - theta0) / 0.01)
        pending = x.tau
        out.append(x)
    return out


def test_estimates_on_an_ideal_stick_slip_wheel() -> None:
    p = TractionParams(variant=Variant.SELFCAL, alpha_max=3.0, release=0.85, slow_band=0.95,
                       k_i=10.0, k_slow=1.0, restick_alpha=-1.0, hold_time=0.5,
                       gov_kp=2.0, gov_ki=7.0, wheel_b=0.0, slide_speed=0.01)
    xs = _blocked_wheel(p, 100.0, 0.7, 0.5, 800)
    last = xs[-1]
    assert last.cycles >= 5
    # a rigid stick (no creep): the peak is the torque at breakaway, within one ramp step
    assert last.tau_s_hat == pytest.approx(0.7 * 100 * 0.06, rel=0.03)
    assert last.tau_k_hat == pytest.approx(0.5 * 100 * 0.06, rel=0.03)
    # the ceiling is placed from the estimates: released to `release` x the kinetic
    # estimate (this cycle's own sliding mean once it has one) ...
    dec = [x for x in xs if x.cycles >= 1 and x.state == 2 and x.held > 0.05]
    assert dec and all(
        x.ceiling <= p.release * max(x.tau_k_hat, x.k_sum / max(x.k_n, 1)) + 1e-9 for x in dec)
    assert all(x.ceiling < 0.5 * 100 * 0.06 for x in dec)  # below the kinetic level
    # ... and never far above the breakaway estimate
    assert max(x.ceiling for x in xs if x.cycles >= 1) < 1.1 * last.tau_s_hat


def test_resume_keeps_the_estimates() -> None:
    p = TractionParams(variant=Variant.SELFCAL, alpha_max=3.0, release=0.85, restick_alpha=-1.0,
                       hold_time=0.5, k_i=10.0, gov_kp=2.0, gov_ki=7.0)
    ctl = TractionController(p)
    ctl.x = replace(SelfcalState(), tau_s_hat=4.2, tau_k_hat=3.0, cycles=3, tau=2.0, k_n=2)
    ctl.resume(0.5)
    x = ctl.x
    assert isinstance(x, SelfcalState)
    assert (x.tau_s_hat, x.tau_k_hat, x.cycles, x.tau, x.k_n) == (4.2, 3.0, 3, 2.0, 0)
    assert x.f_hat == 2.0 and x.omega == 0.5 and x.alpha_hat == 0.0
    assert ctl.output().friction_s == 4.2


def test_reverse_reports_the_same_magnitudes() -> None:
    p = TractionParams(variant=Variant.SELFCAL, alpha_max=3.0)
    pr = replace_validated(p, direction=-1)
    a, b = TractionController(p), TractionController(pr)
    for w in [0.0, 0.01, 0.05, 0.2, 0.5, 0.4, 0.1] * 4:
        ra, rb = a.step(w), b.step(-w)
        assert rb.torque == -ra.torque and rb.friction_s == ra.friction_s


# --------------------------------------------------------------------------- must show: truth


@pytest.mark.parametrize("mu", [(0.7, 0.5), (1.0, 0.8), (0.6, 0.4)])
@pytest.mark.parametrize("amplitude", [0.0, 50.0])
def test_flat_ground_estimates_within_10_percent(mu: tuple[float, float],
                                                 amplitude: float) -> None:
    """The blocked single wheel on flat ground (N = 100 N, or 100 + 50 sin(2 pi 0.2 t) N),
    the derived parameters: every accepted cycle within +-10 % of mu_s N r and mu_k N r."""
    errs = flat_case(*mu, amplitude=amplitude, duration=10.0)
    s = summary(errs, one_contact_only=False)
    assert s["cycles"] >= 8
    assert s["max_abs_err_s"] < 0.10 and s["max_abs_err_k"] < 0.10, s


@pytest.mark.parametrize("layout,mu,cycles", [("traction", None, 2),
                                              ("traction", (0.6, 0.4), 3)])
def test_stairs_estimates_within_20_percent(layout: str, mu: tuple[float, float] | None,
                                            cycles: int) -> None:
    """The reference climb (and at 0.6/0.4), per wheel on the cycles where the wheel was on
    one contact: within +-20 % of the robot plant's mu_s N r and mu_k N r."""
    errs, _ = stairs_case(layout, traction=derive_selfcal(incompatibility=INCOMPAT).params, mu=mu)
    s = summary(errs)
    # (3 and 3 at the default plant, 0.5 ms and 20 N s/mm; 3 and 10 at 1 ms and 2 N s/mm)
    assert s["cycles"] >= cycles, s
    assert s["max_abs_err_s"] < 0.20 and s["max_abs_err_k"] < 0.20, s
    assert {e.wheel for e in errs if e.one_contact} <= {2, 3}  # the traction wheels


# --------------------------------------------------------------------------- derivation


def test_derive_selfcal_leaves_at_most_four_free_parameters() -> None:
    assert 1 <= len(FREE_PARAMS) <= 4
    names = [f.name for f in FREE_PARAMS]
    assert len(set(names)) == len(names)
    for f in FREE_PARAMS:
        lo, hi = f.bounds
        assert lo <= f.default <= hi and f.unit and f.meaning
    d = derive_selfcal(ROBOT_TOML, incompatibility=INCOMPAT)
    p = d.params
    assert p.variant is Variant.SELFCAL
    # every TractionParams field the selfcal variant uses is derived or free
    derived = {v.name for v in d.values}
    assert derived >= {"alpha_max", "k_i", "k_slow", "release", "slow_band", "restick_alpha",
                       "hold_time", "sigma", "gov_kp", "gov_ki", "v_ref", "radius", "wheel_j",
                       "wheel_b", "slide_speed", "tau_max"}
    assert all(v.reason for v in d.values)
    # the robot file's wheel
    assert (p.wheel_j, p.radius, p.wheel_b) == (0.06, 0.06, 0.01)
    # eq. 7 + margin, below eq. 8
    assert p.alpha_max == pytest.approx(INCOMPAT[0] + 1.0, abs=0.01)
    assert p.alpha_max < d.inputs["a_reach"]
    assert p.restick_alpha < 0.0 and p.hold_time > 0.0 and p.k_i > 0.0
    # the free values reach the parameters
    q = derive_selfcal(ROBOT_TOML, {"release": 0.7, "slow_band": 0.8, "gov_gain": 2.0,
                                    "alpha_margin": 2.0}, incompatibility=INCOMPAT).params
    assert (q.release, q.slow_band) == (0.7, 0.8)
    assert q.alpha_max == pytest.approx(p.alpha_max + 1.0, abs=0.01)
    assert q.gov_kp == pytest.approx(2.0 * p.gov_kp, abs=0.01)
    assert q.gov_ki == pytest.approx(4.0 * p.gov_ki, rel=0.01)
    assert (q.k_i, q.k_slow, q.restick_alpha != p.restick_alpha) == (p.k_i, p.k_slow, True)
    # the table loads as a config's [traction]
    assert TractionParams(**{k: v for k, v in d.table().items()}) == replace(p, period=0.01)


@pytest.mark.parametrize("free", [{"release": 2.0}, {"k_i": 3.0}, {"slow_band": 0.1},
                                  {"gov_gain": 0.1}])
def test_derive_selfcal_refuses_unknown_or_out_of_bounds_free_values(
        free: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        derive_selfcal(free=free, incompatibility=INCOMPAT)


def test_derive_selfcal_runs_eq7s_climb_when_not_given() -> None:
    d = derive_selfcal()
    assert math.isfinite(d.inputs["incompatibility_max"])
    assert d.inputs["incompatibility_max"] == pytest.approx(INCOMPAT[0], abs=0.01)


# --------------------------------------------------------------------------- telemetry


def _friction_frames(tp: TractionParams, duration: float
                     ) -> tuple[list[tuple[int, float, CtrlFriction]], list[tuple[object, ...]],
                                tuple[str, ...]]:
    scn = WheelScenario(duration=duration)
    runner = LockstepRunner([WheelSetup(2, "traction", tp)], scn.wheels((2,)), DriveParams(),
                            scn.period)
    seen: list[tuple[int, float, CtrlFriction]] = []
    send = runner.ctrl_bus.send
    adapter = runner.adapter

    def recording(msg: Any, timeout: float | None = None) -> None:
        if adapter.kind_of(msg.arbitration_id) == ("CTRL_FRICTION", 2):
            f = adapter.from_message(msg)
            assert isinstance(f, CtrlFriction)
            seen.append((runner.clock.tick, runner.clock(), f))
        send(msg, timeout)

    runner.ctrl_bus.send = recording  # type: ignore[method-assign]
    res = runner.run(duration)
    return seen, res.rows, res.columns


def test_selfcal_wheels_send_their_estimates_in_ctrl_friction() -> None:
    tp = replace(derive_selfcal(incompatibility=INCOMPAT).params, period=0.01)
    seen, rows, cols = _friction_frames(tp, 3.0)
    db = cantools.database.load_file(str(dbc_path()), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    cycle_ms = db.get_message_by_name("CTRL_FRICTION_2").cycle_time
    ticks = [k for k, _, _ in seen]
    assert len(ticks) >= 25 and {b - a for a, b in itertools.pairwise(ticks)} == {REJECTS_EVERY}
    assert cycle_ms == REJECTS_EVERY * 10
    # the frame carries the trace's estimates (0.001 Nm resolution)
    i_s, i_k = cols.index("friction_s"), cols.index("friction_k")
    for k, _, f in seen:
        row = rows[k]
        assert f.friction_s == pytest.approx(float(row[i_s]), abs=6e-4)  # type: ignore[arg-type]
        assert f.friction_k == pytest.approx(float(row[i_k]), abs=6e-4)  # type: ignore[arg-type]
        assert f.tick == k & 0xFF
    assert seen[-1][2].cycles >= 3 and seen[-1][2].friction_s > seen[-1][2].friction_k > 0.0


def test_other_variants_send_no_ctrl_friction() -> None:
    seen, _, _ = _friction_frames(TractionParams(variant=Variant.GOVERNED), 0.5)
    assert seen == []


def test_a_ctrl_friction_from_another_sender_is_a_foreign_controller_frame() -> None:
    from stickslip_fw.node import ControllerNode

    node = ControllerNode([WheelSetup(2, "traction", TractionParams(variant=Variant.SELFCAL))])
    node.start_tick()
    msg = node.adapter.friction_message(5, 1.0, 0.8, 3, 0)
    assert node.handle(msg) == []
    assert node.rejected["foreign_other"] == 1
    f = node.adapter.from_message(msg)
    assert f == CtrlFriction(5, 1.0, 0.8, 3, 0)
    assert node.adapter.to_message(f).data == msg.data


def test_design_selfcal_command(tmp_path: Path) -> None:
    import json

    from click.testing import CliRunner
    from stickslip_cli.main import cli

    out = tmp_path / "robot.toml"
    r = CliRunner().invoke(cli, ["design", "selfcal", "--free", "release=0.8", "--json",
                                 "--write", str(out), "--force"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["free"]["release"] == 0.8 and d["params"]["release"]["value"] == 0.8
    c = load_config(out)
    assert c.traction.variant is Variant.SELFCAL and c.traction.release == 0.8
    bad = CliRunner().invoke(cli, ["design", "selfcal", "--free", "release=3"])
    assert bad.exit_code == 2 and "release must be within" in bad.output


def test_selfcal_params_is_a_suite_deriver() -> None:
    from stickslip_sim.stairs.geometry import default_robot, default_stairs
    from stickslip_sim.stairs.param_design import _INCOMPAT_CACHE, selfcal_params

    _INCOMPAT_CACHE.clear()
    p = selfcal_params(default_robot(), default_stairs(), 0.06, 0.01, {"release": 0.8})
    assert p.variant is Variant.SELFCAL and p.release == 0.8
    assert p == derive_selfcal(free={"release": 0.8}, incompatibility=next(
        iter(_INCOMPAT_CACHE.values()))).params
    assert len(_INCOMPAT_CACHE) == 1
    selfcal_params(default_robot(), default_stairs(), 0.06, 0.01, {})
    assert len(_INCOMPAT_CACHE) == 1  # eq. 7's climb remembered
