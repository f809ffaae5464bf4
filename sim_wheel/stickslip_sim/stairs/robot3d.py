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
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco

from stickslip_sim.plants.friction import FrictionParams, mu
from stickslip_sim.stairs.contact import ContactLaw, StairFeatures
from stickslip_sim.stairs.geometry import GeometryError, RobotGeometry, Stairs
from stickslip_sim.stairs.mjcf import SIDES3D, SLOTS, STOP_C, STOP_K, WHEELS3D, build_mjcf3d
from stickslip_sim.stairs.multibody import MultibodyWheels, _linearise, _Wheel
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
        dt: float = 1e-3,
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

    def _step_python(self, taus: Sequence[float]) -> None:
        """The reference loop of :class:`.multibody.MultibodyWheels` for the 3-D model: each
        wheel against its own side's features with its own friction; contact-point velocities
        with the lateral lever arms (roll and yaw rates times the wheel's y)."""
        m, d = self.model, self.data
        dt = self.dt
        mujoco.mj_step1(m, d)
        qv = d.qvel.tolist()
        xposl = d.xpos.tolist()
        xmats = d.xmat.tolist()
        cvel = d.cvel.tolist()
        ox, oy, oz = d.subtree_com[self._root].tolist()
        r = self.r
        k_c, n_exp, c_max, d_max = self._law
        bflat, cflat, gflat, vflat, sflat = self._flat
        recs: list[list[Any]] = []  # per contact, the planar loop's layout + [fp]
        used: set[int] = set()
        for wi, w in enumerate(self._wheels):
            fp = self._fric[wi]
            b = w.body
            cx, cy, cz = xposl[b]
            cv = cvel[b]
            wx, om, wz = cv[0], cv[1], cv[2]
            vcx = cv[3] + om * (cz - oz) - wz * (cy - oy)
            vcz = cv[5] + wx * (cy - oy) - om * (cx - ox)
            cons = self._feat[wi].contacts(cx, cz, r)
            if len(cons) > SLOTS:
                cons = sorted(cons, key=lambda k: -k[0])[:SLOTS]
            R = xmats[b]
            for k, (g, nx, nz, px, pz) in enumerate(cons):
                tx, tz = nz, -nx
                ex, ez = pz - cz, cx - px  # spin lever: v_p = v_c + om * (ex, ez)
                vpx, vpz = vcx + om * ex, vcz + om * ez
                vt = tx * vpx + tz * vpz
                vn = nx * vpx + nz * vpz
                if g >= d_max:
                    coeff = c_max
                else:
                    u = g / d_max
                    coeff = c_max * u * u * (3.0 - 2.0 * u)
                n0 = k_c * g**n_exp - coeff * vn
                if n0 <= 0.0:
                    n0, coeff = 0.0, 0.0
                ta, na = w.slots[k]
                used.add(ta)
                used.add(na)
                ft0, b2 = _linearise(bflat, cflat, ta, vt, n0, fp)
                vflat[ta] = vt
                o = ta * 6  # gear in the site (= wheel body) frame: R^T t
                gflat[o] = R[0] * tx + R[6] * tz
                gflat[o + 1] = R[1] * tx + R[7] * tz
                gflat[o + 2] = R[2] * tx + R[8] * tz
                bflat[na * 10 + 2] = -coeff
                cflat[na] = n0 + coeff * vn
                vflat[na] = vn
                o = na * 6
                gflat[o] = R[0] * nx + R[6] * nz
                gflat[o + 1] = R[1] * nx + R[7] * nz
                gflat[o + 2] = R[2] * nx + R[8] * nz
                o = w.sites[k] * 3
                sflat[o] = px
                sflat[o + 1] = cy
                sflat[o + 2] = pz
                recs.append([wi, tx, tz, nx, nz, ex, ez, vt, vn, n0, coeff, ta, na,
                             vt, ft0, b2, 0.0, 0.0, fp])
        for a in self._used - used:
            bflat[a * 10 + 2] = 0.0
            cflat[a] = 0.0
        self._used = used
        tau_list = [float(x) for x in taus]
        for wi, a in enumerate(self._motor_act):
            cflat[a] = tau_list[wi]
        self._pre_step(qv)
        mujoco.mj_transmission(m, d)
        max_iter, tol = self._iter
        if max_iter > 1:
            t0 = d.time
            qp0 = d.qpos.copy()
            ws0 = d.qacc_warmstart.copy()
            act0 = d.act.copy()
        it = 1
        while True:
            mujoco.mj_step2(m, d)
            mujoco.mj_fwdVelocity(m, d)
            cvel1 = d.cvel.tolist()
            worst = 0.0
            for rec in recs:
                wi, tx, tz, nx, nz, ex, ez = rec[0:7]
                cx, cy, cz = xposl[self._wheels[wi].body]
                cv = cvel1[self._wheels[wi].body]
                wx, om, wz = cv[0], cv[1], cv[2]
                vpx = cv[3] + om * (cz - oz) - wz * (cy - oy) + om * ex
                vpz = cv[5] + wx * (cy - oy) - om * (cx - ox) + om * ez
                vt1 = tx * vpx + tz * vpz
                rec[16] = vt1
                rec[17] = nx * vpx + nz * vpz
                n0 = rec[9]
                if n0 > 0.0:
                    ft = rec[14] + rec[15] * (vt1 - rec[13])
                    e = ft + mu(vt1, rec[18]) * n0
                    e = (-e if e < 0.0 else e) / n0
                    if e > worst:
                        worst = e
            if worst <= tol:
                break
            if it >= max_iter:
                self._redo[1] += 1.0
                break
            if it == 1:
                self._redo[0] += 1.0
            it += 1
            stiff = it < max_iter
            d.qpos[:] = qp0
            d.qvel[:] = qv
            d.qacc_warmstart[:] = ws0
            d.act[:] = act0
            d.time = t0
            mujoco.mj_fwdVelocity(m, d)
            for rec in recs:
                ta = rec[11]
                vl = rec[16]
                if rec[13] * rec[16] < 0.0:
                    vl = 0.0
                elif it >= 4:
                    vl = 0.5 * (rec[13] + rec[16])
                rec[13] = vl
                rec[14], rec[15] = _linearise(bflat, cflat, ta, vl, rec[9], rec[18], stiff)
                vflat[ta] = rec[7]
                vflat[rec[12]] = rec[8]
        # ---------------------------------------------------------- bookkeeping
        qv1 = d.qvel.tolist()
        hdt = 0.5 * dt
        motor = 0.0
        qp = d.qfrc_passive.tolist()
        passive = hdt * sum(f * (a + b) for f, a, b in zip(qp, qv, qv1, strict=True))
        for wi, w in enumerate(self._wheels):
            tau = tau_list[wi]
            w0, w1 = qv[w.dof], qv1[w.dof]
            pw = tau * (w0 + w1) * hdt
            w.work_in += pw
            w.motor_energy += abs(pw)
            motor += pw
            w.n_sum = 0.0
            w.t_sum = 0.0
            w.main_n = 0.0
            w.in_contact = False
            w.slip_min = -1.0
        tang = normal = yaw = 0.0
        for rec in recs:
            wi = rec[0]
            vt0, vn0, n0, coeff = rec[7:11]
            vl, ft0, b2, vt1, vn1 = rec[13:18]
            w = self._wheels[wi]
            ft = ft0 + b2 * (vt1 - vl)
            fn = n0 - coeff * (vn1 - vn0)
            dt_ = -ft * (vt0 + vt1) * hdt
            dn_ = -fn * (vn0 + vn1) * hdt
            tang += dt_
            normal += dn_
            yaw -= (xposl[w.body][1] - oy) * (ft * rec[1] + fn * rec[3])
            w.contact_work += dt_ + dn_
            w.n_sum += n0
            w.t_sum += ft
            if n0 > 0.0:
                a = vt1 if vt1 >= 0.0 else -vt1
                if w.slip_min < 0.0 or a < w.slip_min:
                    w.slip_min = a
            w.in_contact = True
            if n0 > w.main_n:
                w.main_n = n0
                w.main_v = -vt1
        for wi, w in enumerate(self._wheels):
            if w.slip_min < 0.0:
                w.slip_min = 0.0
            if w.in_contact:
                speed = w.main_v if w.main_v >= 0.0 else -w.main_v
                w.slip += speed * dt
                if speed > self._fric[wi].v_s:
                    w.slip_sliding += speed * dt
            else:
                w.main_v = 0.0
        y = self._yaw
        y[0] = yaw
        y[1] += yaw * dt
        if abs(yaw) > y[2]:
            y[2] = abs(yaw)
        qc = d.qfrc_constraint.tolist()
        e = self._e
        e["motor"] += motor
        e["damping"] -= passive
        e["constraint"] += self._post_step(qv, qv1, hdt)
        e["tang"] += tang
        e["normal"] += normal
        e["constraint"] -= hdt * sum(f * (a + b) for f, a, b in zip(qc, qv, qv1, strict=True))
        if not math.isfinite(yaw):
            self._unstable()
