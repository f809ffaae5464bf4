"""Velocity-based friction law (Fig. 6): shape, continuity, validation."""

from __future__ import annotations

import itertools
import math

import pytest
from stickslip_sim.plants.friction import FrictionParams, dmu_dv, max_slope, mu, step

P = FrictionParams()
GRID = [i * 1e-4 for i in range(-400, 401)]  # [m/s] -40 .. 40 mm/s in 0.1 mm/s


def test_defaults_are_the_paper_values() -> None:
    assert (P.mu_s, P.mu_k, P.v_s, P.v_k) == (0.7, 0.5, 0.006, 0.020)


def test_adams_step() -> None:
    assert step(-1.0, 0.0, 2.0, 1.0, 5.0) == 2.0
    assert step(0.0, 0.0, 2.0, 1.0, 5.0) == 2.0
    assert step(0.5, 0.0, 2.0, 1.0, 5.0) == pytest.approx(3.5)
    assert step(0.25, 0.0, 2.0, 1.0, 5.0) == pytest.approx(2.0 + 3.0 * 0.25**2 * 2.5)
    assert step(1.0, 0.0, 2.0, 1.0, 5.0) == 5.0
    assert step(7.0, 0.0, 2.0, 1.0, 5.0) == 5.0
    # zero slope at both ends
    e = 1e-6
    assert (step(e, 0.0, 2.0, 1.0, 5.0) - 2.0) / e < 1e-4
    assert (5.0 - step(1.0 - e, 0.0, 2.0, 1.0, 5.0)) / e < 1e-4
    with pytest.raises(ValueError, match="x1"):
        step(0.5, 1.0, 0.0, 1.0, 1.0)


def test_key_points() -> None:
    assert mu(0.0, P) == 0.0
    assert mu(P.v_s, P) == pytest.approx(P.mu_s, abs=1e-15)
    assert mu(P.v_k, P) == pytest.approx(P.mu_k, abs=1e-15)
    for v in (0.021, 0.05, 1.0, 100.0):
        assert mu(v, P) == P.mu_k
        assert mu(-v, P) == -P.mu_k
    # the maximum is mu_s, reached at v_s
    assert max(mu(v, P) for v in GRID) == pytest.approx(P.mu_s, abs=1e-12)


def test_matches_adams_step_definition() -> None:
    for v in GRID:
        a = abs(v)
        if a <= P.v_s:
            ref = step(v, -P.v_s, -P.mu_s, P.v_s, P.mu_s)
        else:
            ref = math.copysign(step(a, P.v_s, P.mu_s, P.v_k, P.mu_k), v)
        assert mu(v, P) == pytest.approx(ref, abs=1e-12), v


def test_odd_and_sign() -> None:
    for v in GRID:
        assert mu(-v, P) == -mu(v, P)
        assert mu(v, P) * v >= 0.0  # friction always opposes slip: dissipative


def test_monotone_pieces() -> None:
    rising = [mu(i * 1e-5, P) for i in range(0, 601)]  # 0 .. v_s
    falling = [mu(0.006 + i * 1e-5, P) for i in range(0, 1401)]  # v_s .. v_k
    assert all(b > a for a, b in itertools.pairwise(rising))
    assert all(b < a for a, b in itertools.pairwise(falling))


@pytest.mark.parametrize(
    "p",
    [P, FrictionParams(mu_s=0.4, mu_k=0.9), FrictionParams(mu_s=1.0, mu_k=0.2, v_s=0.002)],
)
def test_continuity_and_derivative(p: FrictionParams) -> None:
    # C1: values and slopes match across the branch points; dmu_dv matches finite differences
    e = 1e-9
    for v0 in (0.0, p.v_s, p.v_k, -p.v_s, -p.v_k):
        assert abs(mu(v0 + e, p) - mu(v0 - e, p)) <= 2 * e * max_slope(p) * 1.001
        assert dmu_dv(v0 + e, p) == pytest.approx(dmu_dv(v0 - e, p), abs=1e-3)
    h = 1e-10
    grid = [i * 2.5e-4 for i in range(-120, 121)]
    for v in grid:
        fd = (mu(v + h, p) - mu(v - h, p)) / (2 * h)
        assert dmu_dv(v, p) == pytest.approx(fd, rel=1e-4, abs=1e-4), v
    assert max(abs(dmu_dv(v, p)) for v in grid) <= max_slope(p) * (1 + 1e-9)


def test_slope_at_zero_is_the_stiffest_point_for_defaults() -> None:
    assert dmu_dv(0.0, P) == pytest.approx(1.5 * 0.7 / 0.006)
    assert max_slope(P) == pytest.approx(175.0)


def test_mu_k_above_mu_s_rises() -> None:
    p = FrictionParams(mu_s=0.5, mu_k=0.8)
    vals = [mu(0.006 + i * 1e-4, p) for i in range(141)]
    assert all(b >= a for a, b in itertools.pairwise(vals))
    assert mu(0.02, p) == pytest.approx(0.8)
    assert mu(0.006, p) == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mu_s": -0.1}, "mu_s"),
        ({"mu_k": -0.1}, "mu_k"),
        ({"v_s": 0.0}, "v_s"),
        ({"v_s": -0.001}, "v_s"),
        ({"v_k": 0.006}, "v_k"),
        ({"v_k": 0.001}, "v_k"),
        ({"mu_s": math.nan}, "mu_s"),
        ({"mu_k": math.inf}, "mu_k"),
        ({"v_s": math.nan}, "v_s"),
        ({"v_k": math.inf}, "v_k"),
        ({"mu_s": "0.7"}, "mu_s"),
        ({"mu_k": True}, "mu_k"),
    ],
)
def test_validation_names_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=f"^{field}:"):
        FrictionParams(**kwargs)  # type: ignore[arg-type]


def test_frozen() -> None:
    with pytest.raises(AttributeError):
        P.mu_s = 0.9  # type: ignore[misc]
