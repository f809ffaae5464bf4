"""The robot as the model has it, for pictures: the compiled planar MJCF posed from a trace.

One source for the pictures and the simulation: :class:`ModelPose` builds the model that
:class:`.robot.RobotPlant` runs (:func:`.mjcf.build_mjcf`), sets its ``qpos`` from a trace's
pose (rear axle x, z [m], pitch [rad] nose up +, rocker a's angle from its start [rad]
counter-clockwise +; the bogie's angle follows from the four-bar's closure, which the stiff
strut holds to micrometres) or takes a recorded ``qpos`` row, runs ``mj_kinematics`` and reads
every collider's type, size and pose back from MuJoCo: capsules and boxes as outlines in the
x-z plane, the wheels as circles, the pins A, B, C, D from the joints and sites.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import mujoco
import numpy as np

from stickslip_sim.stairs.geometry import RobotGeometry, Stairs
from stickslip_sim.stairs.mjcf import WHEELS, build_mjcf

__all__ = ["ModelPose", "model_pose", "outline"]


def outline(m: mujoco.MjModel, d: mujoco.MjData, g: int, n: int = 12) -> np.ndarray:
    """Geom ``g``'s outline in the x-z plane (k x 2, closed polygon, [m]), after
    mj_kinematics: a capsule's stadium (``n`` points per end cap), a box's projected corners
    (their convex hull). ValueError for another type."""
    t = int(m.geom_type[g])
    s = m.geom_size[g]
    c = d.geom_xpos[g]
    R = d.geom_xmat[g].reshape(3, 3)
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        ax = R[:, 2] * s[1]
        p0, p1 = (c - ax)[[0, 2]], (c + ax)[[0, 2]]
        a = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
        cap = np.linspace(-math.pi / 2, math.pi / 2, n)
        end1 = p1 + s[0] * np.c_[np.cos(a + cap), np.sin(a + cap)]
        end0 = p0 + s[0] * np.c_[np.cos(a + math.pi + cap), np.sin(a + math.pi + cap)]
        return np.vstack([end1, end0])
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)],
                           dtype=float) * s[:3]
        pts = (c + corners @ R.T)[:, [0, 2]]
        return _hull(pts)
    raise ValueError(f"geom {m.geom(g).name}: no outline for type {t}")


def _hull(pts: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points (counter-clockwise; monotone chain)."""
    p = sorted({(round(float(x), 12), round(float(z), 12)) for x, z in pts})
    if len(p) < 3:
        return np.array(p)

    def cross(o: Any, a: Any, b: Any) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lo: list[Any] = []
    for q in p:
        while len(lo) >= 2 and cross(lo[-2], lo[-1], q) <= 0:
            lo.pop()
        lo.append(q)
    hi: list[Any] = []
    for q in reversed(p):
        while len(hi) >= 2 and cross(hi[-2], hi[-1], q) <= 0:
            hi.pop()
        hi.append(q)
    return np.array(lo[:-1] + hi[:-1])


class ModelPose:
    """The planar model of a robot, posed; see the module."""

    def __init__(self, g: RobotGeometry, s: Stairs | None = None) -> None:
        self.geometry = g
        self.model = m = mujoco.MjModel.from_xml_string(build_mjcf(g, s or Stairs()))
        self.data = mujoco.MjData(m)
        self._q = {n: int(m.jnt_qposadr[m.joint(n).id])
                   for n in ("x", "z", "pitch", "rocker_a", "bogie")}
        self._lift = float(m.body_pos[m.body("chassis").id][2])
        C, D = g.start_pose()
        self._phi0 = math.atan2(D[1] - C[1], D[0] - C[0])
        self.colliders = [i for i in range(m.ngeom) if m.geom_bodyid[i] != 0
                          and (m.geom_contype[i] or m.geom_conaffinity[i])]
        self._wheels = [m.body(w).id for w in WHEELS]
        self._wgeom = {w: next(i for i in range(m.ngeom) if m.geom_bodyid[i] == m.body(w).id)
                       for w in WHEELS}

    def qpos(self, body_x: float, body_z: float, pitch: float, linkage: float) -> np.ndarray:
        """The model's qpos of a trace pose (wheel angles 0)."""
        g = self.geometry
        q: np.ndarray = np.array(self.model.qpos0, dtype=float)
        q[self._q["x"]] = body_x
        q[self._q["z"]] = body_z - self._lift
        q[self._q["pitch"]] = -pitch
        q[self._q["rocker_a"]] = -linkage
        C, D = g.closure(g.rocker_a_angle + linkage)
        phi = math.atan2(D[1] - C[1], D[0] - C[0])
        # MuJoCo's hinges about +y turn clockwise in the x-z view: the bogie turns
        # phi - phi0 counter-clockwise in the chassis, rocker a's and its own joint together
        q[self._q["bogie"]] = -(phi - self._phi0) + linkage
        return q

    def parts(self, qpos: np.ndarray) -> dict[str, Any]:
        """The posed robot [m, world x-z]: ``colliders`` [(body, geom, outline)], ``wheels``
        {name: centre}, ``r`` (the wheels' radius in the model), pins ``A, B, C, D`` and
        ``rocker_b`` [B, D] (a tendon: no collider)."""
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        xz = [0, 2]
        cols = [(m.body(int(m.geom_bodyid[i])).name, m.geom(i).name, outline(m, d, i))
                for i in self.colliders]
        wheels = {w: tuple(float(v) for v in d.xpos[m.body(w).id][xz]) for w in WHEELS}
        A = tuple(float(v) for v in d.xanchor[m.joint("rocker_a").id][xz])
        C = tuple(float(v) for v in d.xanchor[m.joint("bogie").id][xz])
        B = tuple(float(v) for v in d.site_xpos[m.site("pivot_B").id][xz])
        D = tuple(float(v) for v in d.site_xpos[m.site("pin_D").id][xz])
        r = float(m.geom_size[self._wgeom["w1"]][0])
        return {"colliders": cols, "wheels": wheels, "r": r, "A": A, "B": B, "C": C, "D": D,
                "rocker_b": [B, D]}


@functools.lru_cache(maxsize=8)
def model_pose(g: RobotGeometry) -> ModelPose:
    """A cached :class:`ModelPose` of ``g`` (the colliders do not depend on the stairs)."""
    return ModelPose(g)
