"""Wheel-stair contact: the wheel circle against the stair polyline, and eq. 17's normal force.

Pure functions of geometry and speeds, no MuJoCo. Features of the stairs are treads
(horizontal), risers (vertical, facing -x) and nosings (the convex corner at the top of each
riser). A face contacts where the wheel centre projects onto it; a nosing only in its own
region (centre in front of and above the corner: left of the riser and above the tread),
so a wheel rolling over a nosing is never counted twice. The concave corner at the foot of a
riser gives two face contacts (tread and riser), which is physical.

Normal force, eq. 17 (ADAMS IMPACT): ``N = k_c g^n + c STEP(g, 0, d_max) dg/dt`` for
penetration ``g > 0``, with k_c = 150 N/mm^2.1, n = 2.1, c = 20 N s/mm, d_max = 0.1 mm;
never pulling (N >= 0). Tangential force: ``mu(v) N`` with ``mu`` the Fig. 6 law of
:mod:`stickslip_sim.plants.friction`, ``v`` the slip velocity of the wheel's surface point,
``N`` eq. 17 at the step's start (the N the plant reports). The plant linearises the friction
at the step's start slip speed and redoes a step whose friction ends off ``mu(v_end) N`` by more
than ``ContactLaw.tol`` N (at most ``max_iter`` solves; :mod:`.multibody`). :func:`law_check`
checks a climb's trace against the law.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.geometry import Stairs

__all__ = ["PLANT_DT", "Contact", "ContactLaw", "StairFeatures", "law_check", "normal_force"]

#: [s] the robot plant's default step: with eq. 17's damping (20 N s/mm) the reference climbs
#: and the building velocity climb at this step agree with its half and quarter within 2 %
#: (the outcome, the slip, the work and the arrival over 5 jitter seeds: ``stickslip bench
#: contact --stairs reference,building``, ``docs/robot.md``); 1 ms does not. The building
#: traction climb has the same outcome at every step but its slip and work are biased low here
#: (its seeds' distribution stops moving from 0.25 ms on); 0.25 ms costs the 80x lockstep target
#: (docs/robot.md)
PLANT_DT = 5e-4


@dataclass(frozen=True, slots=True)
class ContactLaw:
    """Eq. 17 parameters in SI units."""

    k_c: float = 150.0 * 1000.0**2.1  # [N/m^n] 150 N/mm^2.1
    n: float = 2.1  # [-] exponent
    c: float = 20.0 * 1000.0  # [N s/m] eq. 17's 20 N s/mm (docs/robot.md: the convergence)
    d_max: float = 1e-4  # [m] penetration over which the damping ramps in (0.1 mm)
    #: the step's friction iteration (see the module doc): at most this many solves per step
    #: (1: the friction linearised at the step's start slip speed only, never redone)
    max_iter: int = 8
    #: [-] a step is redone while a contact's friction is off mu(v_end) N by more than tol N
    tol: float = 0.005

    def __post_init__(self) -> None:
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) \
                or self.max_iter < 1:
            raise ValueError(f"max_iter: must be an integer >= 1, got {self.max_iter!r}")
        if not (isinstance(self.tol, float | int) and self.tol > 0.0):
            raise ValueError(f"tol: must be > 0, got {self.tol!r}")
        if not (isinstance(self.c, float | int) and self.c >= 0.0):
            raise ValueError(f"c: must be >= 0, got {self.c!r}")

    def elastic_energy(self, g: float) -> float:
        """[J] stored in a penetration ``g`` [m]: k_c g^(n+1) / (n+1)."""
        return self.k_c * g ** (self.n + 1.0) / (self.n + 1.0) if g > 0.0 else 0.0


def normal_force(law: ContactLaw, g: float, gdot: float) -> tuple[float, float]:
    """Eq. 17: (spring part k_c g^n [N], damping coefficient c STEP(g) [N s/m]) for ``g`` [m].

    The force is ``spring + coeff * gdot`` clamped at >= 0; the caller applies the damping
    implicitly.
    """
    if g <= 0.0:
        return 0.0, 0.0
    spring = law.k_c * g**law.n
    if g >= law.d_max:
        coeff = law.c
    else:
        d = g / law.d_max
        coeff = law.c * d * d * (3.0 - 2.0 * d)
    return spring, coeff


#: One wheel-stair contact: (penetration g [m], unit normal nx, nz (into the wheel), point
#: px, pz [m]); plain tuples, since the plant's step loop builds them for every wheel every step.
Contact = tuple[float, float, float, float, float]


class StairFeatures:
    """The stairs as faces and nosings for fast circle queries."""

    __slots__ = ("nosings", "risers", "treads")

    def __init__(self, stairs: Stairs) -> None:
        xs = stairs.risers()
        self.treads: list[tuple[float, float, float]] = []  # (x0, x1, z)
        self.risers: list[tuple[float, float, float]] = []  # (x, z0, z1)
        self.nosings: list[tuple[float, float]] = []  # (x, z)
        x0 = -stairs.approach
        for i, xr in enumerate(xs):
            self.treads.append((x0, xr, i * stairs.rise))
            self.risers.append((xr, i * stairs.rise, (i + 1) * stairs.rise))
            self.nosings.append((xr, (i + 1) * stairs.rise))
            x0 = xr
        self.treads.append((x0, x0 + stairs.landing, stairs.top))

    def contacts(self, cx: float, cz: float, r: float) -> list[Contact]:
        """Every contact of a wheel of radius ``r`` centred at (cx, cz) [m]."""
        out = []
        hi = cx + r
        for x0, x1, z in self.treads:
            if x0 <= cx <= x1 and z < cz < z + r:
                out.append((r - (cz - z), 0.0, 1.0, cx, z))
        for xr, z0, z1 in self.risers:
            if cx < xr < hi and z0 <= cz <= z1:
                out.append((r - (xr - cx), -1.0, 0.0, xr, cz))
        for xn, zn in self.nosings:
            if cx < xn < hi and cz > zn:
                dx, dz = cx - xn, cz - zn
                d2 = dx * dx + dz * dz
                if d2 < r * r:
                    d = math.sqrt(d2)
                    out.append((r - d, dx / d, dz / d, xn, zn))
        return out

    def min_clearance(self, cx: float, cz: float, r: float) -> float:
        """Largest penetration [m] of the wheel (0 when clear)."""
        return max((c[0] for c in self.contacts(cx, cz, r)), default=0.0)


def _number(x: object) -> float | None:
    """A trace cell as a float (numbers, or text as read from a CSV); None when empty."""
    if isinstance(x, bool):
        raise ValueError(f"law_check: not a number: {x!r}")
    if isinstance(x, int | float):
        return float(x)
    if isinstance(x, str):
        return float(x) if x.strip() else None
    if x is None:
        return None
    raise ValueError(f"law_check: not a number: {x!r}")


def law_check(columns: Sequence[str], rows: Iterable[Sequence[object]],
              friction: FrictionParams, tol_k: float = 0.02,
              tol_s: float = 0.02) -> dict[str, Any]:
    """Check the friction law on trace rows (the lockstep trace's columns; numbers, or the text
    of a trace CSV).

    A row is sliding when ``|slip_velocity| >= v_k`` and, with a ``slip_min`` column (the
    robot's trace), every contact of the wheel slides (``slip_min >= v_k``): a wheel on a tread
    and a nosing may slide on one and stick on the other, and the row's traction and N are
    sums over both.

    Returns counts and worst cases: ``contact_rows`` (N > 0), ``sliding_rows``,
    ``sliding_off`` (sliding rows off mu_k N by more than ``tol_k``), ``worst_sliding``
    (largest ``| |T| / (mu_k N) - 1 |``), ``over_mu_s`` (rows with ``|T| > (1 + tol_s) mu_s
    N``), ``max_mu_s_ratio`` (largest ``|T| / (mu_s N)``) and ``passed``.
    """
    ix = {k: i for i, k in enumerate(columns)}
    iv, it, i_n = ix["slip_velocity"], ix["traction"], ix["normal_force"]
    i_min = ix.get("slip_min")
    fp = friction
    contact = sliding = off = over = 0
    worst = ratio = 0.0
    for row in rows:
        n = _number(row[i_n])
        if n is None or n <= 0.0:
            continue
        v, t = _number(row[iv]), _number(row[it])
        if v is None or t is None:
            raise ValueError(f"law_check: a row with N = {n} has no slip_velocity/traction")
        contact += 1
        a = abs(t)
        if fp.mu_s > 0.0:
            ratio = max(ratio, a / (fp.mu_s * n))
        if a > (1.0 + tol_s) * fp.mu_s * n:
            over += 1
        vm = _number(row[i_min]) if i_min is not None else v
        if vm is None:
            raise ValueError(f"law_check: a row with N = {n} has no slip_min")
        if abs(v) >= fp.v_k and abs(vm) >= fp.v_k and fp.mu_k > 0.0:
            sliding += 1
            dev = abs(a / (fp.mu_k * n) - 1.0)
            worst = max(worst, dev)
            if dev > tol_k:
                off += 1
    return {"contact_rows": contact, "sliding_rows": sliding, "sliding_off": off,
            "worst_sliding": worst, "over_mu_s": over, "max_mu_s_ratio": ratio,
            "tol_k": tol_k, "tol_s": tol_s, "passed": off == 0 and over == 0}
