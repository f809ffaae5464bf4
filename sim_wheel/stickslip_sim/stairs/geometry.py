"""Robot and stairs geometry: one parameter set, validated, with the four-bar's kinematics.

Planar (x forward, z up), one side of a ROBHAZ-6WHEEL-like robot; the other side is alike
(the 3-D model, :func:`.mjcf.build_mjcf3d`, mirrors it at y = +-track/2, y to the left).
Chassis frame: origin at the rear wheel (w3) axle, x forward, z up, in the flat start pose.

The bogie carrying the middle (w2) and front (w1) wheels hangs from the chassis on a passive
four-bar: rocker a from chassis pivot A to bogie pin C, rocker b from chassis pivot B to bogie
pin D, coupler CD is the bogie. The pin of rocker a on the chassis has limit stops. The
linkage's instant centre (where the rockers' lines meet) is where the bogie pivots for small
motions. Wheel axles on the bogie are given in the coupler frame: origin C, u along C->D,
v perpendicular (u rotated +90 deg, i.e. up for a CD pointing forward).

Lengths [m], angles [deg] in files (radians inside), masses [kg], inertias [kg m^2].
Every check names the field it refuses, in one line (:class:`GeometryError`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from stickslip_fw.core.numbers import (
    NumberError,
    finite_float,
    non_negative_float,
    positive_float,
)

__all__ = [
    "PLAUSIBLE",
    "GeometryError",
    "RobotGeometry",
    "Stairs",
    "default_robot",
    "default_stairs",
    "load_robot",
    "load_stairs",
]

Vec = tuple[float, float]

DATA = Path(__file__).with_name("data")


class GeometryError(ValueError):
    """A geometry or stairs file that cannot be built; the message names the field."""


def _checked(check: Callable[[Any], float], name: str, v: Any) -> float:
    try:
        return check(v)
    except NumberError as exc:
        raise GeometryError(f"{name}: {exc}") from None


def _num(name: str, v: Any) -> float:
    return _checked(finite_float, name, v)


def _pos(name: str, v: Any) -> float:
    return _checked(positive_float, name, v)


def _nonneg(name: str, v: Any) -> float:
    return _checked(non_negative_float, name, v)


#: Plausible ranges of the geometry's values (a robot of this kind, in the file's units):
#: outside them MuJoCo either goes unstable (J = 1e-300) or runs on for ever (a chassis of
#: 1e300 kg). (low, high), both inclusive.
PLAUSIBLE: dict[str, tuple[float, float]] = {
    "r": (0.005, 1.0),  # [m]
    "J": (1e-4, 10.0),  # [kg m^2]
    "B": (0.0, 100.0),  # [N m s]
    "wheel_mass": (0.01, 1000.0),  # [kg]
    "chassis_mass": (0.01, 1000.0),  # [kg]
    "chassis_inertia": (1e-4, 1000.0),  # [kg m^2]
    "rocker_a": (0.001, 5.0),  # [m]
    "rocker_b": (0.001, 5.0),  # [m]
    "coupler": (0.001, 5.0),  # [m]
    "rocker_mass": (0.001, 1000.0),  # [kg]
    "bogie_mass": (0.001, 1000.0),  # [kg]
    "link_radius": (0.001, 0.5),  # [m]
    "ground_clearance": (0.001, 1.0),  # [m]
    "body_mu": (0.0, 5.0),  # [-]
    "track": (0.05, 5.0),  # [m]
    "chassis_roll_inertia": (1e-4, 1000.0),  # [kg m^2]
    "first_riser": (0.001, 1e4),  # [m] (far away: no stairs)
    "rise": (0.001, 1.0),  # [m]
    "run": (0.01, 1e4),  # [m]
    "landing": (0.01, 1e4),  # [m]
    "approach": (0.01, 1e4),  # [m]
}
#: Any point of the robot (pivots, axles, outline) within this of the rear axle [m].
PLAUSIBLE_EXTENT = 10.0


def _plausible(name: str, v: float) -> float:
    lo, hi = PLAUSIBLE[name]
    if not lo <= v <= hi:
        raise GeometryError(f"{name}: {v!r} is implausible for this robot; must be in "
                            f"[{lo:g}, {hi:g}]")
    return v


def _vec(name: str, v: Any, extent: float = PLAUSIBLE_EXTENT) -> Vec:
    if not isinstance(v, list | tuple) or len(v) != 2:
        raise GeometryError(f"{name}: must be a pair [x, z] in m, got {v!r}")
    out = (_num(f"{name}[0]", v[0]), _num(f"{name}[1]", v[1]))
    if max(abs(out[0]), abs(out[1])) > extent:
        raise GeometryError(f"{name}: {list(v)!r} is implausible for this robot; each "
                            f"coordinate must be within +-{extent:g}")
    return out


@dataclass(frozen=True)
class RobotGeometry:
    """One side of the robot (half of Table 1's masses), chassis frame, flat start pose."""

    r: float = 0.06  # [m] wheel radius (Table 1)
    J: float = 0.06  # [kg m^2] wheel inertia about its axle, reflected rotor (hinge armature)
    B: float = 0.01  # [N m s] wheel module viscous damping
    wheel_mass: float = 2.0  # [kg] each wheel module
    chassis_mass: float = 6.5  # [kg] half of body 10 + batteries 3
    chassis_com: Vec = (0.33, 0.06)  # [m] chassis centre of mass (batteries placed here)
    chassis_inertia: float = 0.20  # [kg m^2] about its com, pitch axis
    w3: Vec = (0.0, 0.0)  # [m] rear axle, fixed to the chassis
    A: Vec = (0.42, 0.12)  # [m] rocker a chassis pivot (with the stops)
    B_pivot: Vec = (0.58, 0.12)  # [m] rocker b chassis pivot
    rocker_a: float = 0.10  # [m] |AC|
    rocker_b: float = 0.10  # [m] |BD|
    coupler: float = 0.12  # [m] |CD|, the bogie
    rocker_a_angle: float = -1.7  # [rad] direction of A->C at the start, from +x
    branch: int = 1  # which closure of the four-bar (+1: D left of B->C, -1: right)
    w2_uv: Vec = (-0.05, -0.05)  # [m] middle axle in the coupler frame
    w1_uv: Vec = (0.16, -0.05)  # [m] front axle in the coupler frame
    rocker_mass: float = 0.75  # [kg] each rocker (linkage 4 kg per side with the bogie)
    bogie_mass: float = 2.5  # [kg] coupler/bogie frame
    stops: Vec = (-0.6, 0.6)  # [rad] rocker a hinge range about its start angle
    #: [m] rear and front ends (x) of the chassis body, a box: the body's material, holding
    #: the rear axle, pivots A and B and the chassis centre of mass (battery and boards)
    chassis_x: Vec = (-0.08, 0.62)
    chassis_top: float = 0.16  # [m] z of the chassis body's top deck (chassis frame)
    #: [m] height of the chassis body's underside above the floor in the flat start pose
    #: (wheels on the floor): the box spans z = ground_clearance - r .. chassis_top
    ground_clearance: float = 0.05
    #: [m] collision radius of the links (rockers, bogie arms) and of the brackets that join a
    #: pivot or an axle outside the chassis box to it
    link_radius: float = 0.015
    #: [-] friction coefficient of the links' and the body's material on the stairs (MuJoCo's
    #: contact of those colliders; the wheels' friction is the Fig. 6 law)
    body_mu: float = 0.5
    #: [m] lateral distance between the two sides' wheel planes (3-D model only: the planar
    #: model is one side)
    track: float = 0.40
    #: [kg m^2] the whole chassis (both halves, 2 chassis_mass) about its roll axis (3-D model
    #: only): a 13 kg plate 0.40 m wide and 0.15 m tall, m (w^2 + h^2) / 12
    chassis_roll_inertia: float = 0.20

    def __post_init__(self) -> None:
        for name in ("r", "J", "wheel_mass", "chassis_mass", "chassis_inertia", "rocker_a",
                     "rocker_b", "coupler", "rocker_mass", "bogie_mass", "link_radius", "track",
                     "chassis_roll_inertia", "ground_clearance"):
            object.__setattr__(self, name, _plausible(name, _pos(name, getattr(self, name))))
        object.__setattr__(self, "B", _plausible("B", _nonneg("B", self.B)))
        object.__setattr__(self, "body_mu", _plausible("body_mu", _nonneg("body_mu",
                                                                          self.body_mu)))
        object.__setattr__(self, "chassis_top", _num("chassis_top", self.chassis_top))
        object.__setattr__(self, "rocker_a_angle", _num("rocker_a_angle", self.rocker_a_angle))
        if abs(self.rocker_a_angle) > 4.0 * math.pi:
            raise GeometryError(f"rocker_a_angle: {self.rocker_a_angle!r} rad is implausible; "
                                "must be within +-720 deg")
        for name in ("chassis_com", "w3", "A", "B_pivot", "w2_uv", "w1_uv", "stops", "chassis_x"):
            object.__setattr__(self, name, _vec(name, getattr(self, name)))
        if self.branch not in (1, -1):
            raise GeometryError(f"branch: must be 1 or -1, got {self.branch!r}")
        lo, hi = self.stops
        if not lo < 0.0 < hi:
            raise GeometryError(f"stops: must be [lower < 0, upper > 0] rad, got {self.stops!r}")
        x0, x1 = self.chassis_x
        if not x0 < x1:
            raise GeometryError(f"chassis_x: must be [rear < front] m, got {list(self.chassis_x)}")
        z0 = self.ground_clearance - self.r
        if not self.chassis_top > z0:
            raise GeometryError(
                f"chassis_top: {self.chassis_top!r} m must be above the chassis underside "
                f"(ground_clearance - r = {z0:.4f} m)")
        if abs(self.chassis_top) > PLAUSIBLE_EXTENT:
            raise GeometryError(f"chassis_top: {self.chassis_top!r} is implausible for this "
                                f"robot; must be within +-{PLAUSIBLE_EXTENT:g}")
        cx, cz = self.chassis_com
        if not (x0 <= cx <= x1 and z0 <= cz <= self.chassis_top):
            raise GeometryError(
                f"chassis_com: {list(self.chassis_com)} m is outside the chassis body (x "
                f"{x0:.4f}..{x1:.4f}, z {z0:.4f}..{self.chassis_top:.4f} m from chassis_x, "
                "ground_clearance - r and chassis_top): the battery and board masses must be "
                "inside it")
        self.start_pose()  # raises if the linkage does not close
        w = self.wheels()
        if w["w1"][0] <= w["w2"][0] or w["w2"][0] <= w["w3"][0]:
            raise GeometryError(
                f"w1_uv: wheels must be ordered front w1 > middle w2 > rear w3 in x, got "
                f"x = {w['w1'][0]:.3f}, {w['w2'][0]:.3f}, {w['w3'][0]:.3f}")
        for a, b in (("w1", "w2"), ("w2", "w3")):
            if math.dist(w[a], w[b]) < 2.0 * self.r:
                raise GeometryError(f"{a}_uv: wheels {a} and {b} overlap "
                                    f"({math.dist(w[a], w[b]):.3f} m < 2 r)")

    # ------------------------------------------------------------------ kinematics

    def closure(self, angle: float) -> tuple[Vec, Vec]:
        """Pins C and D [m, chassis frame] with rocker a at ``angle`` [rad]; raises if open."""
        ax, az = self.A
        cx, cz = ax + self.rocker_a * math.cos(angle), az + self.rocker_a * math.sin(angle)
        bx, bz = self.B_pivot
        d = math.hypot(cx - bx, cz - bz)
        lb, lc = self.rocker_b, self.coupler
        if d > lb + lc or d < abs(lb - lc) or d == 0.0:
            raise GeometryError(
                f"rocker_a_angle: the linkage does not close (|BC| = {d:.4f} m, rocker_b "
                f"{lb:.4f} m, coupler {lc:.4f} m)")
        # D on circle(B, lb) and circle(C, lc)
        a = (lb * lb - lc * lc + d * d) / (2.0 * d)
        h = math.sqrt(max(lb * lb - a * a, 0.0))
        ex, ez = (cx - bx) / d, (cz - bz) / d
        px, pz = bx + a * ex, bz + a * ez
        s = float(self.branch)
        return (cx, cz), (px - s * h * ez, pz + s * h * ex)

    def start_pose(self) -> tuple[Vec, Vec]:
        """Pins C, D [m] in the start pose."""
        return self.closure(self.rocker_a_angle)

    def bogie_frame(self, C: Vec, D: Vec) -> tuple[Vec, Vec]:
        """Unit vectors u (C->D) and v (u rotated +90 deg)."""
        L = math.dist(C, D)
        u = ((D[0] - C[0]) / L, (D[1] - C[1]) / L)
        return u, (-u[1], u[0])

    def wheels(self) -> dict[str, Vec]:
        """Axle positions [m, chassis frame] in the start pose."""
        C, D = self.start_pose()
        u, v = self.bogie_frame(C, D)
        out = {"w3": self.w3}
        for name, (a, b) in (("w2", self.w2_uv), ("w1", self.w1_uv)):
            out[name] = (C[0] + a * u[0] + b * v[0], C[1] + a * u[1] + b * v[1])
        return out

    @property
    def chassis_box(self) -> tuple[float, float, float, float]:
        """The chassis body (x rear, x front, z underside, z top) [m, chassis frame]."""
        return (self.chassis_x[0], self.chassis_x[1], self.ground_clearance - self.r,
                self.chassis_top)

    def instant_centre(self) -> Vec | None:
        """Where the rocker lines meet [m] (None if parallel): the bogie's pivot for small
        motions."""
        C, D = self.start_pose()
        (ax, az), (bx, bz) = self.A, self.B_pivot
        d1 = (C[0] - ax, C[1] - az)
        d2 = (D[0] - bx, D[1] - bz)
        den = d1[0] * d2[1] - d1[1] * d2[0]
        if abs(den) < 1e-12:
            return None
        t = ((bx - ax) * d2[1] - (bz - az) * d2[0]) / den
        return (ax + t * d1[0], az + t * d1[1])

    @property
    def total_mass(self) -> float:
        """[kg] of this side."""
        return self.chassis_mass + 3 * self.wheel_mass + 2 * self.rocker_mass + self.bogie_mass


@dataclass(frozen=True)
class Stairs:
    """Flat approach, ``steps`` equal steps (rise, run), then a landing, as a polyline."""

    first_riser: float = 0.75  # [m] x of the first riser (chassis frame: rear axle at x = 0)
    rise: float = 0.06  # [m] riser height
    run: float = 0.30  # [m] tread depth
    steps: int = 2  # number of risers
    landing: float = 1.0  # [m] top landing depth
    approach: float = 1.0  # [m] floor behind the rear wheel

    def __post_init__(self) -> None:
        for name in ("first_riser", "rise", "run", "landing", "approach"):
            object.__setattr__(self, name, _plausible(name, _pos(name, getattr(self, name))))
        if (isinstance(self.steps, bool) or not isinstance(self.steps, int)
                or not 1 <= self.steps <= 20):
            raise GeometryError(f"steps: must be an integer in 1..20, got {self.steps!r}")

    def risers(self) -> list[float]:
        """x [m] of each riser."""
        return [self.first_riser + i * self.run for i in range(self.steps)]

    @property
    def top(self) -> float:
        """[m] height of the landing."""
        return self.steps * self.rise

    @property
    def last_riser(self) -> float:
        return self.first_riser + (self.steps - 1) * self.run

    def polyline(self) -> list[Vec]:
        """Surface points from the back of the approach to the end of the landing."""
        pts: list[Vec] = [(-self.approach, 0.0)]
        for i, x in enumerate(self.risers()):
            pts.append((x, i * self.rise))
            pts.append((x, (i + 1) * self.rise))
        pts.append((self.last_riser + self.landing, self.top))
        return pts

    def height(self, x: float) -> float:
        """Surface height [m] at x (the tread under x)."""
        h = 0.0
        for i, xr in enumerate(self.risers()):
            if x >= xr:
                h = (i + 1) * self.rise
        return h


def _from_table(cls: type, t: Mapping[str, Any], where: str) -> Any:
    known = {f.name: f for f in fields(cls)}
    kw: dict[str, Any] = {}
    for k, v in t.items():
        if k == "chassis_outline":
            raise GeometryError(f"{where} chassis_outline: no longer read; the chassis is a "
                                "solid box now: give chassis_x = [rear, front], chassis_top "
                                "and ground_clearance [m] (docs/robot.md)")
        if k not in known:
            raise GeometryError(f"{where} {k}: unknown key {k!r}")
        if k.endswith("angle") or k == "stops":
            v = [math.radians(_num(k, x)) for x in v] if k == "stops" else math.radians(_num(k, v))
        kw[k] = v
    try:
        return cls(**kw)
    except GeometryError as exc:
        raise GeometryError(f"{where} {exc}") from None
    except TypeError as exc:
        raise GeometryError(f"{where} {exc}") from None


def _read(path: str | Path) -> dict[str, Any]:
    from stickslip_fw.tomlfile import read_toml

    return read_toml(path, GeometryError)


def _load(path: str | Path, table: str, cls: type) -> Any:
    data = _read(path)
    t = data.get(table)
    if not isinstance(t, dict):
        raise GeometryError(f"{path}: needs a [{table}] table")
    return _from_table(cls, t, f"{Path(path).name}: [{table}]")


def load_robot(path: str | Path) -> RobotGeometry:
    """Robot geometry from a TOML file (table ``[robot]``; angles in degrees)."""
    return _load(path, "robot", RobotGeometry)  # type: ignore[no-any-return]


def load_stairs(path: str | Path) -> Stairs:
    """Stairs from a TOML file (table ``[stairs]``)."""
    return _load(path, "stairs", Stairs)  # type: ignore[no-any-return]


def default_robot() -> RobotGeometry:
    """The shipped parameter set (``data/robot.toml``)."""
    return load_robot(DATA / "robot.toml")


def default_stairs() -> Stairs:
    """The shipped stairs (``data/stairs.toml``)."""
    return load_stairs(DATA / "stairs.toml")


__all__ += ["field", "replace"]
