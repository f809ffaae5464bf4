"""The one finite-number check (stickslip_fw.core.numbers) behind every entry that takes one."""

from __future__ import annotations

import math

import pytest
from stickslip_fw.config import ConfigError, config_from_dict
from stickslip_fw.core.numbers import (
    NumberError,
    finite_float,
    non_negative_float,
    positive_float,
)
from stickslip_fw.core.params import ParameterError, TractionParams
from stickslip_sim.drives.model import DriveParams
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs import geometry

HUGE = 10**400  # an int no float can hold: float() overflows, math.isfinite() too


@pytest.mark.parametrize("v", [0, 1, -2.5, 1e300, 7])
def test_finite_float_accepts(v: float) -> None:
    assert finite_float(v) == float(v) and type(finite_float(v)) is float


@pytest.mark.parametrize(("v", "why"), [
    (True, "a number"), ("1.0", "a number"), (None, "a number"), (1j, "a number"),
    (math.nan, "finite"), (math.inf, "finite"), (-math.inf, "finite"), (HUGE, "finite"),
])
def test_finite_float_refuses(v: object, why: str) -> None:
    with pytest.raises(NumberError, match=f"must be {why}"):
        finite_float(v)


def test_every_entry_refuses_a_huge_int_with_its_own_error() -> None:
    """A huge int used to escape as OverflowError from float() / math.isfinite()."""
    with pytest.raises(ParameterError, match="k_i: must be finite"):
        TractionParams(k_i=HUGE)
    with pytest.raises(ConfigError, match="k_i: must be finite"):
        config_from_dict({"traction": {"k_i": HUGE}})
    with pytest.raises(ValueError, match="mu_s: must be finite"):
        FrictionParams(mu_s=HUGE)
    with pytest.raises(ValueError, match="torque_limit: must be finite"):
        DriveParams(torque_limit=HUGE)
    with pytest.raises(geometry.GeometryError, match="rise: must be finite"):
        geometry._num("rise", HUGE)


def test_positive_and_non_negative_float() -> None:
    """The one "> 0" / ">= 0" check: finite_float first, then the sign, with the raw value."""
    assert positive_float(2) == 2.0 and non_negative_float(0) == 0.0
    with pytest.raises(NumberError, match=r"^must be > 0, got 0$"):
        positive_float(0)
    with pytest.raises(NumberError, match=r"^must be >= 0, got -1$"):
        non_negative_float(-1)
    with pytest.raises(NumberError, match="must be finite"):
        positive_float(math.inf)
    with pytest.raises(NumberError, match="must be a number"):
        non_negative_float(True)
