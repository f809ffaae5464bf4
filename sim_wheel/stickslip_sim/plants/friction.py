"""Velocity-based Coulomb friction with smooth stiction (Choi et al. 2007, Fig. 6).

The ADAMS-style model: the friction coefficient is an odd function of the slip
velocity ``v`` [m/s] at the contact,

* ``|v| <= v_s``:       ``mu = STEP(v, -v_s, -mu_s, v_s, mu_s)``  (0 at 0, mu_s at v_s)
* ``v_s < |v| < v_k``:  ``mu = sign(v) * STEP(|v|, v_s, mu_s, v_k, mu_k)``
* ``|v| >= v_k``:       ``mu = sign(v) * mu_k``

``STEP`` is the ADAMS cubic (zero slope at both ends), so ``mu`` is C1 everywhere.
On the first branch the cubic simplifies to ``mu_s * u * (3 - u**2) / 2`` with
``u = v / v_s``: its slope at zero slip is ``1.5 * mu_s / v_s`` (175 per m/s for the
defaults), the stiffest part of the model. If ``mu_k > mu_s`` (part of the Fig. 8
grid) the second branch rises instead of falling; nothing else changes.

Pure functions, scalar floats, no numpy: these are called in the plant's inner loop.
"""

from __future__ import annotations

from dataclasses import dataclass

from stickslip_fw.core.numbers import NumberError, finite_float

__all__ = ["FrictionParams", "dmu_dv", "max_slope", "mu", "step"]


def _check_finite(name: str, value: float) -> float:
    try:
        return finite_float(value)
    except NumberError as exc:
        raise ValueError(f"{name}: {exc}") from None


@dataclass(frozen=True, slots=True)
class FrictionParams:
    """Parameters of the velocity-based friction law (Sect. 4.1 defaults)."""

    mu_s: float = 0.7  # [-] maximum static friction coefficient
    mu_k: float = 0.5  # [-] kinetic friction coefficient
    v_s: float = 0.006  # [m/s] static transition slip speed (mu reaches mu_s)
    v_k: float = 0.020  # [m/s] kinetic transition slip speed (mu reaches mu_k)

    def __post_init__(self) -> None:
        for name in ("mu_s", "mu_k", "v_s", "v_k"):
            object.__setattr__(self, name, _check_finite(name, getattr(self, name)))
        if self.mu_s < 0.0:
            raise ValueError(f"mu_s: must be >= 0, got {self.mu_s!r}")
        if self.mu_k < 0.0:
            raise ValueError(f"mu_k: must be >= 0, got {self.mu_k!r}")
        if self.v_s <= 0.0:
            raise ValueError(f"v_s: must be > 0, got {self.v_s!r}")
        if self.v_k <= self.v_s:
            raise ValueError(f"v_k: must be > v_s ({self.v_s!r}), got {self.v_k!r}")


def step(x: float, x0: float, h0: float, x1: float, h1: float) -> float:
    """ADAMS ``STEP``: ``h0`` for ``x <= x0``, ``h1`` for ``x >= x1``, cubic between.

    The cubic ``h0 + (h1 - h0) * d**2 * (3 - 2 d)``, ``d = (x - x0) / (x1 - x0)``, has
    zero slope at both ends. Requires ``x1 > x0``.
    """
    if x1 <= x0:
        raise ValueError(f"x1: must be > x0 ({x0!r}), got {x1!r}")
    if x <= x0:
        return h0
    if x >= x1:
        return h1
    d = (x - x0) / (x1 - x0)
    return h0 + (h1 - h0) * d * d * (3.0 - 2.0 * d)


def mu(v_slip: float, p: FrictionParams) -> float:
    """Friction coefficient [-] at slip velocity ``v_slip`` [m/s]; odd, ``mu(0) = 0``."""
    a = -v_slip if v_slip < 0.0 else v_slip
    if a >= p.v_k:
        m = p.mu_k
    elif a > p.v_s:
        d = (a - p.v_s) / (p.v_k - p.v_s)
        m = p.mu_s + (p.mu_k - p.mu_s) * d * d * (3.0 - 2.0 * d)
    else:
        u = a / p.v_s
        m = 0.5 * p.mu_s * u * (3.0 - u * u)
    return -m if v_slip < 0.0 else m


def dmu_dv(v_slip: float, p: FrictionParams) -> float:
    """Derivative ``d mu / d v_slip`` [s/m]; even in ``v_slip``, continuous."""
    a = -v_slip if v_slip < 0.0 else v_slip
    if a >= p.v_k:
        return 0.0
    if a > p.v_s:
        w = p.v_k - p.v_s
        d = (a - p.v_s) / w
        return (p.mu_k - p.mu_s) * 6.0 * d * (1.0 - d) / w
    u = a / p.v_s
    return 1.5 * p.mu_s * (1.0 - u * u) / p.v_s


def max_slope(p: FrictionParams) -> float:
    """Largest ``|d mu / d v|`` [s/m] of the law (stiffness bound for integrators)."""
    return max(1.5 * p.mu_s / p.v_s, 1.5 * abs(p.mu_k - p.mu_s) / (p.v_k - p.v_s))
