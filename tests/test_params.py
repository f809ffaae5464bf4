"""Parameter validation: Table 2 defaults, refused values name their field, frozen copies."""

from __future__ import annotations

import dataclasses
import math

import pytest
from stickslip_fw.core.params import (
    ParameterError,
    PIDParams,
    SwitchTiming,
    TractionParams,
    replace_validated,
)

NAN, INF = math.nan, math.inf


def test_traction_defaults_are_table_2() -> None:
    p = TractionParams()
    assert p.k_i == 4.0
    assert p.k_d == 4.0
    assert p.alpha_max == 1.0
    assert p.alpha_min == -0.7
    assert p.sigma == 100.0
    assert p.period == 0.01
    assert p.tau_v == 0.0
    assert p.direction == 1
    assert p.switch is SwitchTiming.LITERAL
    assert p.tau_min < p.tau_max


def test_pid_defaults() -> None:
    p = PIDParams()
    assert p.period == 0.01
    assert p.v_ref == 0.06  # 60 mm/s, the paper's velocity-control speed
    assert p.radius == 0.06  # R = 60 mm
    assert p.omega_ref == pytest.approx(1.0)
    assert p.tau_max > 0


def _raises(cls: type, field: str, **kw: object) -> ParameterError:
    with pytest.raises(ParameterError) as ei:
        cls(**kw)
    assert ei.value.field == field
    assert str(ei.value).startswith(f"{field}:")
    return ei.value


@pytest.mark.parametrize("name", ["k_i", "k_d", "sigma", "period"])
@pytest.mark.parametrize("value", [0.0, -1.0, -1e-9, 0])
def test_traction_non_positive_refused(name: str, value: float) -> None:
    _raises(TractionParams, name, **{name: value})


def test_tau_max_non_positive_refused() -> None:
    _raises(TractionParams, "tau_max", tau_max=0.0, tau_min=-1.0)


@pytest.mark.parametrize("amax, amin", [(1.0, 1.0), (-0.8, -0.7), (0.0, 0.5)])
def test_alpha_max_not_above_alpha_min(amax: float, amin: float) -> None:
    e = _raises(TractionParams, "alpha_max", alpha_max=amax, alpha_min=amin)
    assert "alpha_min" in e.reason


def test_alpha_max_just_above_alpha_min_ok() -> None:
    p = TractionParams(alpha_max=-0.69, alpha_min=-0.7)
    assert p.alpha_max == -0.69


TRACTION_NUMERIC = ["k_i", "k_d", "alpha_max", "alpha_min", "sigma", "period", "tau_v", "tau_max",
                    "tau_min", "direction"]
PID_NUMERIC = ["kp", "ki", "kd", "v_ref", "radius", "period", "tau_max"]


@pytest.mark.parametrize("name", TRACTION_NUMERIC)
@pytest.mark.parametrize("value", [NAN, INF, -INF, "1.0", None, True])
def test_traction_nan_inf_string_refused(name: str, value: object) -> None:
    _raises(TractionParams, name, **{name: value})


@pytest.mark.parametrize("name", PID_NUMERIC)
@pytest.mark.parametrize("value", [NAN, INF, -INF, "1.0", None])
def test_pid_nan_inf_string_refused(name: str, value: object) -> None:
    _raises(PIDParams, name, **{name: value})


@pytest.mark.parametrize("name", ["kp", "ki", "kd"])
def test_pid_negative_gain_refused(name: str) -> None:
    _raises(PIDParams, name, **{name: -0.1})


@pytest.mark.parametrize("name", ["radius", "period", "tau_max"])
def test_pid_non_positive_refused(name: str) -> None:
    _raises(PIDParams, name, **{name: 0.0})


def test_pid_zero_gains_allowed_and_negative_v_ref() -> None:
    p = PIDParams(kp=0.0, ki=0.0, kd=0.0, v_ref=-0.06)
    assert p.omega_ref == pytest.approx(-1.0)


@pytest.mark.parametrize("tmin, tmax", [(10.0, 10.0), (2.0, 1.0)])
def test_tau_min_not_below_tau_max(tmin: float, tmax: float) -> None:
    _raises(TractionParams, "tau_min", tau_min=tmin, tau_max=tmax)


@pytest.mark.parametrize("d", [0, 2, -2, 0.5, True, False])
def test_direction_must_be_plus_minus_one(d: object) -> None:
    _raises(TractionParams, "direction", direction=d)


def test_direction_minus_one_ok() -> None:
    assert TractionParams(direction=-1).direction == -1


@pytest.mark.parametrize("s", ["delayed", "", 3, None])
def test_bad_switch(s: object) -> None:
    _raises(TractionParams, "switch", switch=s)


def test_switch_from_string() -> None:
    assert TractionParams(switch="immediate").switch is SwitchTiming.IMMEDIATE  # type: ignore[arg-type]


def test_ints_are_coerced_to_float() -> None:
    p = TractionParams(k_i=5, sigma=50)
    assert isinstance(p.k_i, float) and p.k_i == 5.0
    assert isinstance(p.sigma, float)


# -- replace_validated ---------------------------------------------------------------------


def test_replace_validated_good_change() -> None:
    p = TractionParams()
    q = replace_validated(p, k_i=6.0, alpha_max=2.0)
    assert (q.k_i, q.alpha_max) == (6.0, 2.0)
    assert q.k_d == p.k_d
    assert (p.k_i, p.alpha_max) == (4.0, 1.0)


def test_replace_validated_unknown_name() -> None:
    p = TractionParams()
    with pytest.raises(ParameterError) as ei:
        replace_validated(p, k_p=1.0)
    assert ei.value.field == "k_p"
    with pytest.raises(ParameterError) as ei:
        replace_validated(PIDParams(), k_i=1.0)  # a traction name on the PID params
    assert ei.value.field == "k_i"
    assert p == TractionParams()


@pytest.mark.parametrize(
    "change, field",
    [({"k_i": 0.0}, "k_i"), ({"alpha_max": -1.0}, "alpha_max"), ({"alpha_min": 1.5}, "alpha_max"),
     ({"sigma": NAN}, "sigma"), ({"tau_min": 20.0}, "tau_min"), ({"direction": 0}, "direction")],
)
def test_replace_validated_bad_value_leaves_original(change: dict[str, object], field: str) -> None:
    p = TractionParams(k_i=5.0)
    before = dataclasses.astuple(p)
    with pytest.raises(ParameterError) as ei:
        replace_validated(p, **change)
    assert ei.value.field == field
    assert dataclasses.astuple(p) == before


def test_replace_validated_pid() -> None:
    p = PIDParams()
    q = replace_validated(p, v_ref=0.12)
    assert q.omega_ref == pytest.approx(2.0)
    with pytest.raises(ParameterError) as ei:
        replace_validated(p, kp=-1.0)
    assert ei.value.field == "kp"
    assert p.kp == 3.0


@pytest.mark.parametrize("obj, name", [(TractionParams(), "k_i"), (PIDParams(), "kp")])
def test_frozen(obj: object, name: str) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(obj, name, 1.0)
    with pytest.raises((AttributeError, TypeError)):
        obj.new_attr = 1  # type: ignore[attr-defined]  # slots: no stray attributes


def test_parameter_error_is_value_error() -> None:
    e = ParameterError("k_i", "must be > 0")
    assert isinstance(e, ValueError)
    assert (e.field, e.reason, str(e)) == ("k_i", "must be > 0", "k_i: must be > 0")
