"""Check a MuJoCo model and its trajectory for solid parts, knowing only MuJoCo (and numpy).

``python -m stickslip_sim.stairs.mjcheck M.xml Q.npy``: for every row of ``Q.npy`` (one
``qpos`` per row, the model's qpos order) sets the state, runs ``mj_forward`` and verifies

- every body holds what it carries: the anchors of its own hinge and ball joints and of its
  child bodies' (the pins and axles it carries; a slide joint has no place), its sites
  (tendon pins) and its centre of mass
  lie inside its colliders (geoms that collide: ``contype`` or ``conaffinity`` non-zero; a
  body with none, a wheel whose contact is not MuJoCo's, is checked against its geoms);
- no collider of the robot (a geom of a moving body) is more than ``--depth`` (3 mm) inside
  a geom of the world body (the stairs), by ``mj_geomDistance`` (every pair, whatever the
  collision filter says).

Nothing here reads the project's code: the model file is the only input besides the
trajectory. Prints one JSON object (rows, worst margins, the first problems) and exits 0 if
every row passes, 1 if not, 2 on bad input (one line).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

__all__ = ["INSIDE_TOL", "PENETRATION", "Report", "check", "check_state", "held_points",
           "main", "point_depth"]

#: [m] a held point counts as inside a collider up to this far outside its surface
INSIDE_TOL = 1e-6
#: [m] deepest a robot collider may be inside the stairs
PENETRATION = 3e-3


def point_depth(m: mujoco.MjModel, d: mujoco.MjData, g: int, p: np.ndarray) -> float:
    """Signed distance [m] of the world point ``p`` from geom ``g``'s surface (< 0 inside);
    after ``mj_kinematics``. ValueError for a geom type without a formula here."""
    R = d.geom_xmat[g].reshape(3, 3)
    q = R.T @ (np.asarray(p, dtype=float) - d.geom_xpos[g])
    s = m.geom_size[g]
    t = int(m.geom_type[g])
    T = mujoco.mjtGeom
    if t == T.mjGEOM_SPHERE:
        return float(np.linalg.norm(q) - s[0])
    if t == T.mjGEOM_CAPSULE:
        dz = max(abs(q[2]) - s[1], 0.0)
        return float(np.sqrt(q[0] ** 2 + q[1] ** 2 + dz ** 2) - s[0])
    if t == T.mjGEOM_BOX:
        e = np.abs(q) - s[:3]
        return float(np.linalg.norm(np.maximum(e, 0.0)) + min(float(e.max()), 0.0))
    if t == T.mjGEOM_CYLINDER:
        e = np.array([np.hypot(q[0], q[1]) - s[0], abs(q[2]) - s[1]])
        return float(np.linalg.norm(np.maximum(e, 0.0)) + min(float(e.max()), 0.0))
    if t == T.mjGEOM_ELLIPSOID:  # a bound: exact on the axes
        return float((np.linalg.norm(q / s[:3]) - 1.0) * s[:3].min())
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
    raise ValueError(f"geom {name}: type {T(t).name} has no inside test here")


def _name(m: mujoco.MjModel, kind: Any, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"#{i}"


def _colliders(m: mujoco.MjModel, b: int) -> list[int]:
    """Body ``b``'s colliders, or every geom of it if it has none."""
    mine = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
    coll = [g for g in mine if m.geom_contype[g] or m.geom_conaffinity[g]]
    return coll or mine


def held_points(m: mujoco.MjModel, d: mujoco.MjData, b: int) -> list[tuple[str, np.ndarray]]:
    """(label, world point) of what body ``b`` carries: its hinge and ball joints' and its
    child bodies' hinge and ball joints' anchors, its sites and (if it has mass) its centre
    of mass; after mj_forward."""
    out: list[tuple[str, np.ndarray]] = []
    J = mujoco.mjtObj.mjOBJ_JOINT
    pins = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_BALL))
    for j in range(m.njnt):
        if int(m.jnt_type[j]) not in pins:
            continue
        jb = int(m.jnt_bodyid[j])
        if jb == b:
            out.append((f"joint {_name(m, J, j)}", d.xanchor[j]))
        elif int(m.body_parentid[jb]) == b:
            out.append((f"joint {_name(m, J, j)} (of {_name(m, mujoco.mjtObj.mjOBJ_BODY, jb)})",
                        d.xanchor[j]))
    for s in range(m.nsite):
        if int(m.site_bodyid[s]) == b:
            out.append((f"site {_name(m, mujoco.mjtObj.mjOBJ_SITE, s)}", d.site_xpos[s]))
    if m.body_mass[b] > 0.0:
        out.append(("centre of mass", d.xipos[b]))
    return out


@dataclass
class Report:
    """The check of a trajectory: ``passed`` if every row held and nothing sank too deep."""

    rows: int = 0
    #: [m] the largest distance of a held point outside its body's colliders (< 0: inside)
    worst_outside: float = -np.inf
    #: [m] the deepest a robot collider went into the stairs (0: never touched)
    worst_penetration: float = 0.0
    worst_pair: str = ""
    problems: list[str] = field(default_factory=list)
    bodies: list[str] = field(default_factory=list)
    depth: float = PENETRATION

    @property
    def passed(self) -> bool:
        return self.rows > 0 and not self.problems

    def as_dict(self) -> dict[str, Any]:
        return {"passed": self.passed, "rows": self.rows, "bodies": self.bodies,
                "worst_outside_mm": round(1e3 * self.worst_outside, 4),
                "worst_penetration_mm": round(1e3 * self.worst_penetration, 4),
                "worst_pair": self.worst_pair, "depth_limit_mm": 1e3 * self.depth,
                "problems": self.problems[:20], "problem_count": len(self.problems)}


def check_state(m: mujoco.MjModel, d: mujoco.MjData, rep: Report, row: int = 0,
                depth: float = PENETRATION) -> None:
    """Check the state in ``d`` (after mj_forward), adding to ``rep``."""
    B = mujoco.mjtObj.mjOBJ_BODY
    G = mujoco.mjtObj.mjOBJ_GEOM
    robot: list[int] = []
    for b in range(1, m.nbody):
        geoms = _colliders(m, b)
        held = held_points(m, d, b)
        if not geoms:
            if held:
                rep.problems.append(f"row {row}: body {_name(m, B, b)} carries "
                                    f"{held[0][0]} but has no geometry")
            continue
        for label, p in held:
            out = min(point_depth(m, d, g, p) for g in geoms)
            rep.worst_outside = max(rep.worst_outside, out)
            if out > INSIDE_TOL:
                rep.problems.append(f"row {row}: body {_name(m, B, b)}: {label} is "
                                    f"{out * 1e3:.2f} mm outside its colliders")
        robot += [g for g in geoms if m.geom_contype[g] or m.geom_conaffinity[g]]
    world = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0
             and (m.geom_contype[g] or m.geom_conaffinity[g])]
    for g1 in robot:
        for g2 in world:
            dist = mujoco.mj_geomDistance(m, d, g1, g2, 0.01, None)
            if -dist > rep.worst_penetration:
                rep.worst_penetration = -dist
                rep.worst_pair = f"{_name(m, G, g1)} in {_name(m, G, g2)} (row {row})"
            if dist < -depth:
                rep.problems.append(f"row {row}: collider {_name(m, G, g1)} is "
                                    f"{-dist * 1e3:.2f} mm inside {_name(m, G, g2)}")


def check(model: mujoco.MjModel, qpos: np.ndarray, depth: float = PENETRATION) -> Report:
    """Check every row of ``qpos`` (rows x nq) on ``model``."""
    q = np.asarray(qpos, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise ValueError(f"qpos: must be rows x {model.nq} (the model's nq), got shape "
                         f"{q.shape}")
    if not np.isfinite(q).all():
        raise ValueError("qpos: has non-finite values")
    d = mujoco.MjData(model)
    rep = Report(depth=depth, bodies=[_name(model, mujoco.mjtObj.mjOBJ_BODY, b)
                                      for b in range(1, model.nbody)])
    for i, row in enumerate(q):
        d.qpos[:] = row
        mujoco.mj_forward(model, d)
        check_state(model, d, rep, i, depth)
        rep.rows += 1
    return rep


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stickslip_sim.stairs.mjcheck",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("mjcf", help="the model (MJCF), e.g. from sim stairs --mjcf")
    ap.add_argument("qpos", help="the trajectory (.npy, rows x nq), e.g. from --qpos")
    ap.add_argument("--depth", type=float, default=PENETRATION,
                    help="deepest a robot collider may go into the stairs [m] (default 0.003)")
    a = ap.parse_args(argv)
    try:
        m = mujoco.MjModel.from_xml_path(a.mjcf)
        q = np.load(a.qpos, allow_pickle=False)
        rep = check(m, q, a.depth)
    except (OSError, ValueError) as exc:
        sys.stderr.write(f"mjcheck: {' '.join(str(exc).split())}\n")
        return 2
    sys.stdout.write(json.dumps(rep.as_dict(), indent=2) + "\n")
    return 0 if rep.passed else 1


if __name__ == "__main__":
    sys.exit(main())
