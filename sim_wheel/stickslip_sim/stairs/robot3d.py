"""Both sides of the robot in 3-D: each side's wheels on its own stairs and friction.

The planar model (:class:`.robot.RobotPlant`) is one side with half the robot's mass and stays
the reference. :class:`Robot3DPlant` is the whole robot (:func:`.mjcf.build_mjcf3d`): one
chassis with the full chassis mass that slides in x and z and turns in pitch and roll, and two
linkages, the left one (y = +track/2) carrying wheels w1, w2, w3 (drive nodes 1, 2, 3: front,
middle, rear), the right one (y = -track/2) w4, w5, w6 (nodes 4, 5, 6). Yaw and the lateral
slide are held (a guided climb, as along a wall or rails); :attr:`Robot3DPlant.yaw_moment`
reports the yaw moment the unequal sides' wheel forces would turn the chassis with.

Contact: the planar wheel-stair law of :mod:`.contact` and :mod:`.multibody` for every wheel,
against its own side's stairs with its own side's friction. A wheel is a circle of radius r in
the vertical x-z plane through its axle (a round-profile tyre: a small roll does not change its
footprint), its forces lie in that plane, and the slip speed is the full 3-D velocity of the
contact point along the contact tangent. With identical sides and a symmetric robot the roll
stays zero and the model is two copies of the planar one.

The reference step loop is :meth:`Robot3DPlant._step_python` (that of :mod:`.multibody`
with per-wheel features and friction and 3-D velocities); the compiled loop
(``csrc/stairs_step.c``) does the same arithmetic in its 3-D mode (``three_d``: the right
side's features, friction and stop, the lateral lever arms, the yaw moment), bit for bit, and
runs unless ``compiled=False`` or it does not build.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import mujoco

from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.contact import PLANT_DT, ContactLaw, StairFeatures
from stickslip_sim.stairs.geometry import GeometryError, RobotGeometry, Stairs
from stickslip_sim.stairs.mjcf import SIDES3D, STOP_C, STOP_K, WHEELS3D, build_mjcf3d
from stickslip_sim.stairs.multibody import MultibodyWheels, _Wheel
from stickslip_sim.stairs.robot import RobotPlant

__all__ = ["Robot3DPlant"]


class Robot3DPlant(RobotPlant):
    """Coupled plant of the whole robot in 3-D (the Plant protocol; drive nodes 1..6)."""

    def __init__(
        self,
        geometry: RobotGeometry,
        left: Stairs,
        right: Stairs | None = None,
        friction: FrictionParams | None = None,
        right_friction: FrictionParams | None = None,
        law: ContactLaw | None = None,
        dt: float = PLANT_DT,
        settle: float = 0.5,
        compiled: bool | None = None,
    ) -> None:
        """``left``/``right``: each side's stairs; ``friction``/``right_friction``: each side's
        friction law (right ones default to the left's); ``compiled``: None uses the compiled
        step loop if it builds, False never."""
        if isinstance(dt, bool) or not isinstance(dt, float | int) or not 0.0 < dt <= 0.005:
            raise GeometryError(f"dt: must be in (0, 0.005] s, got {dt!r}")
        right = right if right is not None else left
        fl = friction if friction is not None else FrictionParams()
        fr = right_friction if right_friction is not None else fl
        self.geometry = geometry
        self.stairs = left
        self.right_stairs = right
        self.right_friction = fr
        self.sides = 2
        self.nodes = (1, 2, 3, 4, 5, 6)
        feats = (StairFeatures(left), StairFeatures(right))
        MultibodyWheels.__init__(self, build_mjcf3d(geometry, left, right, float(dt)), WHEELS3D,
                                 "chassis", feats[0], geometry.r, geometry.B, fl,
                                 law if law is not None else ContactLaw())
        #: per wheel (w1..w6): its side's stair features and friction law
        self._feat = [feats[0]] * 3 + [feats[1]] * 3
        self._fric = [fl] * 3 + [fr] * 3
        m = self.model
        self._node_wheel = {n: n - 1 for n in self.nodes}
        self._chassis = m.body("chassis").id
        self._p_dof = int(m.jnt_dofadr[m.joint("pitch").id])
        self._p_q = int(m.jnt_qposadr[m.joint("pitch").id])
        self._roll_q = int(m.jnt_qposadr[m.joint("roll").id])
        #: per side (L, R): (stop actuator, rocker a qpos adr, rocker a dof)
        self._stops3 = [(m.actuator(f"stops_{t}").id,
                         int(m.jnt_qposadr[m.joint(f"rocker_a_{t}").id]),
                         int(m.jnt_dofadr[m.joint(f"rocker_a_{t}").id])) for t, _, _ in SIDES3D]
        self._ra_q = self._stops3[0][1]
        self._ra_dof = self._stops3[0][2]
        self._stop_act = self._stops3[0][0]
        lo, hi = geometry.stops
        self._qlim = (-hi, -lo)  # MuJoCo's hinge sign is opposite to the x-z angle
        self._stopb = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)]  # (b0, b1, b2) in force per side
        self._stopq = [0.0, 0.0]
        self._yaw = [0.0, 0.0, 0.0]  # (last step [N m], integral [N m s], peak |.| [N m])
        self.sampled = None
        self._check_start()
        self._setup_fast(compiled)
        self._settle(settle)
        self.reset_accounts()

    # ------------------------------------------------------------------ set-up

    def _check_start(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        r = self.geometry.r
        for i, name in enumerate(WHEELS3D):
            c = d.xpos[m.body(name).id]
            g = self._feat[i].min_clearance(float(c[0]), float(c[2]), r)
            if g > 1e-3:
                side = "stairs" if i < 3 else "right stairs"
                raise GeometryError(
                    f"[{side}] first_riser: wheel {name} starts inside a step"
                    f" (penetration {g * 1e3:.1f} mm at x = {c[0]:.3f} m)")
        if d.ncon:
            raise GeometryError(
                "[stairs] first_riser: the chassis or the linkage starts inside the stairs")

    def reset_accounts(self) -> None:
        """Zero every accumulator and the clock (the yaw moment's too)."""
        self._yaw = [0.0, 0.0, 0.0]
        if self._fast is not None:
            for i in range(3):
                self._ctx.yaw[i] = 0.0
        super().reset_accounts()

    # ------------------------------------------------------------------ compiled loop

    def _setup_fast(self, use: bool | None = None) -> None:
        """The compiled loop in its 3-D mode (the right side's features, friction and stop;
        the lateral lever arms; the yaw moment), or the Python loop if it does not build."""
        from stickslip_sim.stairs import fast

        super()._setup_fast(use)  # the planar fields: the left side's features, law, stop
        if self._fast is None:
            return
        f = self._feat[3]
        if max(len(f.treads), len(f.risers), len(f.nosings)) > fast.MAXF:
            self._fast = None
            return
        c = self._ctx
        c.three_d = 1
        for i in range(6):
            c.side[i] = 1 if i >= 3 else 0
        g = c.feat2
        g.ntread, g.nriser, g.nnose = len(f.treads), len(f.risers), len(f.nosings)
        for i, (a0, a1, a2) in enumerate(f.treads):
            g.tread[i][0], g.tread[i][1], g.tread[i][2] = a0, a1, a2
        for i, (a0, a1, a2) in enumerate(f.risers):
            g.riser[i][0], g.riser[i][1], g.riser[i][2] = a0, a1, a2
        for i, (b0, b1) in enumerate(f.nosings):
            g.nose[i][0], g.nose[i][1] = b0, b1
        fr = self._fric[3]
        c.law2.mu_s, c.law2.mu_k, c.law2.v_s, c.law2.v_k = fr.mu_s, fr.mu_k, fr.v_s, fr.v_k
        c.stop2_act, c.stop2_qadr, c.stop2_dof = self._stops3[1]

    def _fast_done(self, rc: int) -> bool:
        unstable = super()._fast_done(rc)
        y = self._ctx.yaw
        self._yaw = [y[0], y[1], y[2]]
        return unstable

    # ------------------------------------------------------------------ the stops (two)

    def _pre_step(self, qv: list[float]) -> None:
        lo, hi = self._qlim
        qpos = self.data.qpos
        for s, (act, qa, _) in enumerate(self._stops3):
            q = float(qpos[qa])
            if q > hi:
                b = (STOP_K * hi, -STOP_K, -STOP_C)
            elif q < lo:
                b = (STOP_K * lo, -STOP_K, -STOP_C)
            else:
                b = (0.0, 0.0, 0.0)
            if b != self._stopb[s]:
                self.model.actuator_biasprm[act, :3] = b
                self._stopb[s] = b
            self._stopq[s] = q

    def _post_step(self, qv: list[float], qv1: list[float], hdt: float) -> float:
        out = 0.0
        for s, (_, _, dof) in enumerate(self._stops3):
            b0, b1, b2 = self._stopb[s]
            if b1 != 0.0:
                f = b0 + b1 * self._stopq[s] + b2 * qv1[dof]
                out -= f * (qv[dof] + qv1[dof]) * hdt
        return out

    def _stop_energy(self) -> float:
        lo, hi = self._qlim
        e = 0.0
        for _, qa, _ in self._stops3:
            q = float(self.data.qpos[qa])
            over = q - hi if q > hi else (q - lo if q < lo else 0.0)
            e += 0.5 * STOP_K * over * over
        return e

    # ------------------------------------------------------------------ Plant protocol

    def _planar_torques(self, torques: Mapping[int, float]) -> list[float]:
        """Per wheel w1..w6 [Nm]: its own drive's torque (a missing node: 0)."""
        acc = [0.0] * 6
        for node, tau in torques.items():
            acc[node - 1] += tau
        return acc

    def trace_truth(self, node: int) -> tuple[float, float, float, float, float, float, float]:
        """:meth:`RobotPlant.trace_truth` with the wheel's side's friction in mu_s_n, mu_k_n
        (:meth:`RobotPlant.truth` is built on it)."""
        i = self._node_wheel[node]
        w = self._wheels[i]
        if self.sampled is not None:
            self.sampled.append((node, w.slip_min))
        fp = self._fric[i]
        n = w.n_sum
        return (w.main_v, w.t_sum, n, fp.mu_s * n, fp.mu_k * n, w.slip, self._dissipated(w))

    # ------------------------------------------------------------------ extras

    def roll(self) -> float:
        """[rad] chassis roll, positive with the left side (y > 0) up."""
        return float(self.data.qpos[self._roll_q])

    def linkage_angles(self) -> tuple[float, float]:
        """[rad] left and right rocker a from their start angle (counter-clockwise +)."""
        q = self.data.qpos
        return (-float(q[self._stops3[0][1]]), -float(q[self._stops3[1][1]]))

    @property
    def yaw_moment(self) -> dict[str, float]:
        """The yaw moment [N m] about the vertical through the chassis of the wheels' contact
        forces (-sum y F_x; positive turns left), which the held yaw absorbs: ``last`` (the
        last step), ``mean`` (since :meth:`reset_accounts`) and ``peak`` (largest |.|)."""
        last, integral, peak = self._yaw
        t = float(self.data.time)
        return {"last": last, "mean": integral / t if t > 0.0 else 0.0, "peak": peak}

    # ------------------------------------------------------------------ the step

    def _wheel_penetration_energy(self, w: _Wheel) -> float:
        law = self.law
        c = self.data.xpos[w.body]
        f = self._feat[self._wheels.index(w)]
        return sum(law.elastic_energy(con[0])
                   for con in f.contacts(float(c[0]), float(c[2]), self.r))

    # the shared reference loop (multibody.MultibodyWheels._step_python) with the lateral
    # terms: each wheel against its own side's features with its own friction, contact-point
    # velocities with the lateral lever arms, the yaw moment kept
    _lateral = True

    def _wheel_contacts(self) -> list[Any]:
        return [f.contacts for f in self._feat]

    def _wheel_friction(self) -> list[FrictionParams]:
        return list(self._fric)

    def _yaw_step(self, yaw: float) -> None:
        y = self._yaw
        y[0] = yaw
        y[1] += yaw * self.dt
        if abs(yaw) > y[2]:
            y[2] = abs(yaw)
        if not math.isfinite(yaw):
            self._unstable()
