"""MuJoCo multibody with our wheel contact: the engine under every plant with wheels on stairs.

A model (MJCF) whose wheels are hinge bodies named in ``wheels``, each with ``SLOTS`` sites and
a tangential and a normal site actuator per site (see :mod:`.mjcf`), and a root body (the
first body with the free planar joints). Per step (``_step_planar``): ``mj_step1``; every
wheel circle against the stair features (:mod:`.contact`); eq. 17's normal force and the
Fig. 6 friction at the slip velocity of the wheel's surface point, written to the contact
actuators (the friction slope where positive and the normal damping as the actuators'
velocity bias, which ``implicitfast`` integrates implicitly); ``mj_step2``; if a contact's
friction ended off the law at its end slip speed by more than ``law.tol`` N (the linearised
stick slope overshoots when the slip speed crosses v_s within the step), the step is redone
from its start linearised at the end slip speeds (at most ``law.max_iter`` solves, the last
one with the friction alone: never above mu_s N); bookkeeping of energy with trapezoidal
velocities (``mj_fwdVelocity`` after the step gives the end velocities on the step's own
geometry, so the bookkeeping matches the implicit update). The wheels report the N the
friction law used (eq. 17 at the step's start), not the implicitly damped normal force.
"""

from __future__ import annotations

import ctypes
import logging
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from stickslip_sim.plants.friction import FrictionParams, dmu_dv, mu
from stickslip_sim.stairs.contact import ContactLaw, StairFeatures
from stickslip_sim.stairs.mjcf import SLOTS

__all__ = ["EnergyTerms", "MultibodyWheels"]


class SimulationUnstableError(ValueError):
    """MuJoCo reported the simulation diverging (or the state is not finite); one line."""


_log = logging.getLogger(__name__)
# MuJoCo prints its warnings to stdout/stderr; they are counted in ``mjData.warning`` and
# judged there (SimulationUnstableError, one line), so its own text goes to the log instead.
mujoco.set_mju_user_warning(lambda msg: _log.debug("MuJoCo: %s", msg))

_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_BADQPOS = int(mujoco.mjtWarning.mjWARN_BADQPOS)
_BADQVEL = int(mujoco.mjtWarning.mjWARN_BADQVEL)


@dataclass(frozen=True, slots=True)
class EnergyTerms:
    """Energy terms since the start [J]; ``residual`` is what the balance leaves."""

    motor_work: float
    kinetic: float  # change
    potential: float  # change: gravity and the strut's spring (MuJoCo's potential energy)
    damping: float  # wheel damping B and the strut's damping
    contact_tangential: float  # dissipated by friction
    contact_normal: float  # dissipated by eq. 17's damping (elastic storage excluded)
    constraint: float  # dissipated by joint stops, the four-bar closure, body contacts
    elastic: float  # change of energy stored in the penetrations and the stops' springs

    @property
    def residual(self) -> float:
        """motor work - (every sink) [J]; ideally 0."""
        return self.motor_work - (self.kinetic + self.potential + self.damping
                                  + self.contact_tangential + self.contact_normal
                                  + self.constraint + self.elastic)


def _linearise(bflat: Any, cflat: Any, ta: int, vl: float, n0: float,
               fp: FrictionParams, stiff: bool = True) -> tuple[float, float]:
    """Set tangential actuator ``ta`` to the friction linearised at slip speed ``vl`` [m/s]:
    ``-mu(vl) N`` plus, where the law's slope is positive (the stick region) and ``stiff``,
    that slope times ``N`` as velocity bias (``stiff`` False: ``-mu(vl) N`` alone, never
    above mu_s N). Returns (ft0 [N], b2 [N s/m]): ``ft = ft0 + b2 (v - vl)``."""
    b2 = dmu_dv(vl, fp) if stiff else 0.0
    b2 = -b2 * n0 if b2 > 0.0 else 0.0
    ft0 = -mu(vl, fp) * n0
    bflat[ta * 10 + 2] = b2
    cflat[ta] = ft0 - b2 * vl
    return ft0, b2


class _Wheel:
    body: int
    dof: int
    qadr: int
    motor: int
    sites: list[int]
    slots: list[tuple[int, int]]
    arc_r: float
    __slots__ = (
        "arc_r",
        "body",
        "chain",
        "chain_fast",
        "contact_work",
        "dof",
        "in_contact",
        "main_n",
        "main_v",
        "motor",
        "motor_energy",
        "n_sum",
        "pen0",
        "pen_c",
        "pen_cx",
        "pen_cz",
        "qadr",
        "sites",
        "slip",
        "slip_min",
        "slip_sliding",
        "slots",
        "spin",
        "t_sum",
        "work_in",
    )

    def __init__(self) -> None:
        self.slip = 0.0
        self.slip_sliding = 0.0
        self.contact_work = 0.0  # [J] contact forces' work incl. the penetration's storage
        self.pen0 = 0.0  # [J] energy stored in the wheel's penetrations at reset_accounts
        self.work_in = 0.0
        self.motor_energy = 0.0
        self.main_v = 0.0
        self.main_n = 0.0
        self.n_sum = 0.0
        self.t_sum = 0.0
        self.in_contact = False
        self.slip_min = 0.0  # [m/s] smallest |slip speed| over the pushing contacts, last step
        # the compiled step's penetration energy [J] of the axle at (pen_cx, pen_cz) [m]
        # (-1: none; see MultibodyWheels._penetration_now)
        self.pen_c = -1.0
        self.pen_cx = 0.0
        self.pen_cz = 0.0



#: [m] the compiled loop's collision skip: added to each moving geom's bounding sphere (it
#: covers the motion in one step since the positions it tests were computed)
COLLISION_PAD = 0.01


def _collision_pairs(m: Any) -> list[tuple[int, int]] | None:
    """The (moving geom, fixed geom) pairs MuJoCo's collision could test (their contype and
    conaffinity match), or None when it could also test others (two moving geoms that
    match, explicit pairs, flexes): then the compiled loop never skips the collision."""
    if m.npair or m.nflex:
        return None
    ct, ca, body = m.geom_contype, m.geom_conaffinity, m.geom_bodyid
    n = m.ngeom

    def match(a: int, b: int) -> bool:
        return bool((ct[a] & ca[b]) or (ct[b] & ca[a]))

    moving = [g for g in range(n) if body[g] != 0]
    fixed = [g for g in range(n) if body[g] == 0]
    for i, a in enumerate(moving):
        for b in moving[i + 1:]:
            if body[a] != body[b] and match(a, b):
                return None
    return [(a, b) for a in moving for b in fixed if match(a, b)]


class MultibodyWheels:
    """A MuJoCo model plus the wheel-stair contact of its wheels; steps all wheels together."""

    def __init__(self, xml: str, wheels: Sequence[str], root: str, features: StairFeatures,
                 r: float, B: float, friction: FrictionParams, law: ContactLaw) -> None:
        self.xml = xml
        self.model = m = mujoco.MjModel.from_xml_string(xml)
        self.data = d = mujoco.MjData(m)
        self.features = features
        self.r = r
        self.B = B
        self.friction = friction
        self.law = law
        self.dt = float(m.opt.timestep)
        self._wheels: list[_Wheel] = []
        for name in wheels:
            w = _Wheel()
            j = m.joint(name).id
            w.body = m.body(name).id
            w.dof = int(m.jnt_dofadr[j])
            w.qadr = int(m.jnt_qposadr[j])
            w.motor = m.actuator(f"{name}_motor").id
            w.sites = [m.site(f"{name}_s{k}").id for k in range(SLOTS)]
            w.slots = [(m.actuator(f"{name}_t{k}").id, m.actuator(f"{name}_n{k}").id)
                       for k in range(SLOTS)]
            w.arc_r = r
            self._wheels.append(w)
        self._motor_act = [w.motor for w in self._wheels]
        self._used: set[int] = set()
        self._root = m.body(root).id
        self._law = (law.k_c, law.n, law.c, law.d_max)
        self._iter = (int(law.max_iter), float(law.tol))
        self._redo = [0.0, 0.0]  # steps redone; steps left off the law after max_iter solves
        # flat views for scalar writes in the hot loop (fancy indexing costs ~5-10 us a call)
        self._flat = (m.actuator_biasprm.reshape(-1), d.ctrl, m.actuator_gear.reshape(-1),
                      d.actuator_velocity, d.site_xpos.reshape(-1))
        self._xflat = d.xpos.reshape(-1)  # the bodies' positions, flat (a view)
        # the state's arrays (views MuJoCo keeps for the data's lifetime), read by item()
        self._qpos = d.qpos
        self._qvel = d.qvel
        self._stored0 = (0.0, 0.0, 0.0)
        self._fast: Any = None  # the compiled loop, set up by _setup_fast() once the model is final
        self._e = dict(motor=0.0, damping=0.0, tang=0.0, normal=0.0, constraint=0.0)
        self._e0 = (0.0, 0.0)

    # ------------------------------------------------------------------ compiled loop

    def _stop_config(self) -> tuple[int, int, int, float, float, float, float] | None:
        """(actuator, qpos adr, dof, q_lo, q_hi, K, C) of a joint stop, or None."""
        return None

    def _setup_fast(self, use: bool | None = None) -> None:
        """Use the compiled step loop if it builds (``use=False``: the Python loop)."""
        from stickslip_sim.stairs import fast

        lib = fast.load() if use is not False else None
        if lib is None:
            self._fast = None
            return
        c = fast.Ctx()
        c.nw = len(self._wheels)
        if c.nw > fast.MAXW:
            self._fast = None
            return
        for i, w in enumerate(self._wheels):
            c.body[i], c.dof[i], c.motor[i] = w.body, w.dof, w.motor
            for k in range(SLOTS):
                c.site[i][k] = w.sites[k]
                c.tact[i][k], c.nact[i][k] = w.slots[k]
        c.root = self._root
        c.r = self.r
        f = self.features
        if max(len(f.treads), len(f.risers), len(f.nosings)) > fast.MAXF:
            self._fast = None
            return
        c.ntread, c.nriser, c.nnose = len(f.treads), len(f.risers), len(f.nosings)
        for i, (a0, a1, a2) in enumerate(f.treads):
            c.tread[i][0], c.tread[i][1], c.tread[i][2] = a0, a1, a2
        for i, (a0, a1, a2) in enumerate(f.risers):
            c.riser[i][0], c.riser[i][1], c.riser[i][2] = a0, a1, a2
        for i, (b0, b1) in enumerate(f.nosings):
            c.nose[i][0], c.nose[i][1] = b0, b1
        fp = self.friction
        c.mu_s, c.mu_k, c.v_s, c.v_k = fp.mu_s, fp.mu_k, fp.v_s, fp.v_k
        c.k_c, c.n_exp, c.c_max, c.d_max = self._law
        c.max_iter, c.tol = self._iter
        stop = self._stop_config()
        if stop is None:
            c.stop_act = -1
        else:
            (c.stop_act, c.stop_qadr, c.stop_dof, c.stop_lo, c.stop_hi, c.stop_k,
             c.stop_c) = stop
        pairs = _collision_pairs(self.model)
        c.npair = -1 if pairs is None or len(pairs) > fast.MAXP else len(pairs)
        for i, (ga, gb) in enumerate(pairs if pairs is not None and c.npair > 0 else []):
            c.pair[i][0], c.pair[i][1] = ga, gb
        c.pad = COLLISION_PAD
        c.primed = 0
        self._ctx = c
        self._taus = (ctypes.c_double * c.nw)()
        self._fast = lib.stairs_step
        self._fast_settle = lib.stairs_settle
        self._mptr = ctypes.c_void_p(self.model._address)
        self._dptr = ctypes.c_void_p(self.data._address)
        self._cref = ctypes.byref(c)
        self._tref = self._taus
        # the context's results read in one go from its memory (struct, native doubles: the
        # same values as reading the ctypes fields one by one, at a fraction of the cost)
        self._cbuf = (ctypes.c_char * ctypes.sizeof(c)).from_buffer(c)
        nrow = len(c.w[0])
        self._w_read = (struct.Struct(f"{c.nw * nrow}d").unpack_from, fast.Ctx.w.offset, nrow)
        self._acc_read = (struct.Struct(f"{len(c.acc)}d").unpack_from, fast.Ctx.acc.offset)
        self._redo_read = (struct.Struct(f"{len(c.redo)}d").unpack_from, fast.Ctx.redo.offset)

    @property
    def redone(self) -> tuple[int, int]:
        """Since :meth:`reset_accounts`: (steps redone because a contact's friction ended off
        the law at its end slip speed by more than ``law.tol`` N, steps still off it after
        ``law.max_iter`` solves)."""
        return int(self._redo[0]), int(self._redo[1])

    @property
    def compiled(self) -> bool:
        """True when the compiled step loop runs."""
        return self._fast is not None

    def _run_fast(self, taus: Sequence[float], n: int) -> bool:
        """``n`` compiled steps; True if the state went unstable (see :meth:`_step_n`)."""
        t = self._taus
        for i, x in enumerate(taus):
            t[i] = x
        return self._fast_done(self._fast(self._mptr, self._dptr, self._cref, t, n))

    def _step_braked(self, gain: float, n: int) -> None:
        """``n`` steps, each with every wheel's torque ``gain`` [Nm s/rad] times its joint
        velocity at the step's start (``_step_planar([gain * qvel[dof], ...])`` each step;
        compiled in one call when available)."""
        if self._fast is not None:
            self._fast_done(self._fast_settle(self._mptr, self._dptr, self._cref, gain, n))
            return
        qv = self.data.qvel
        dofs = [w.dof for w in self._wheels]
        for _ in range(n):
            self._step_planar([gain * float(qv[k]) for k in dofs])

    def _fast_done(self, rc: int) -> bool:
        """After compiled steps: their results into the wheels and accounts; True if the
        state went unstable."""
        if rc < 0:
            raise RuntimeError("compiled step failed (model too large)")
        buf = self._cbuf
        read, off, nrow = self._w_read
        vals = read(buf, off)
        for i, w in enumerate(self._wheels):
            (w.slip, w.slip_sliding, w.contact_work, w.work_in, w.motor_energy, w.main_v,
             w.main_n, w.n_sum, w.t_sum, in_contact, w.slip_min, w.pen_cx, w.pen_cz,
             w.pen_c) = vals[i * nrow:(i + 1) * nrow]
            w.in_contact = in_contact != 0.0
        e = self._e
        read, off = self._acc_read
        e["motor"], e["damping"], e["tang"], e["normal"], e["constraint"] = read(buf, off)
        read, off = self._redo_read
        self._redo[0], self._redo[1] = read(buf, off)
        return bool(rc != 0)

    def _step_n(self, taus: Sequence[float], n: int) -> None:
        """``n`` steps with the same wheel torques [Nm]; SimulationUnstableError if MuJoCo found the
        state diverging (its bad qacc/qpos/qvel warnings) or the state is not finite."""
        if self._fast is not None:
            # the compiled loop judges the state itself, as below (its return value)
            if self._run_fast(taus, n):
                self._unstable()
            return
        for _ in range(n):
            self._step_python(taus)
        d = self.data
        w = d.warning
        if (w[_BADQACC].number or w[_BADQPOS].number or w[_BADQVEL].number
                or not math.isfinite(d.qpos[0] + d.qvel[0] + d.time)):
            self._unstable()

    def _unstable(self) -> None:
        d = self.data
        what = [name for name, i in (("bad acceleration", _BADQACC), ("bad position", _BADQPOS),
                                     ("bad velocity", _BADQVEL)) if d.warning[i].number]
        bad = not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
        raise SimulationUnstableError(
            f"the simulation went unstable at t = {d.time:.3f} s "
            f"({', '.join(what + (['non-finite state'] if bad else []))}); the model's values "
            "are implausible (check the geometry and the parameters)")

    def reset_accounts(self) -> None:
        """Zero every accumulator and the clock; energies are measured from here."""
        m, d = self.model, self.data
        for w in self._wheels:
            w.__init__()  # type: ignore[misc]
        for k in self._e:
            self._e[k] = 0.0
        self._redo[0] = self._redo[1] = 0.0
        if self._fast is not None:
            c = self._ctx
            c.redo[0] = c.redo[1] = 0.0
            for i in range(5):
                c.acc[i] = 0.0
            for i in range(c.nw):
                for j in range(14):
                    c.w[i][j] = 0.0
                c.w[i][13] = -1.0
        d.time = 0.0
        mujoco.mj_forward(m, d)
        self._e0 = (float(d.energy[1]), float(d.energy[0]))
        self._stored0 = self._stored()
        for w in self._wheels:
            w.pen0 = self._wheel_penetration_energy(w)

    def energy(self) -> EnergyTerms:
        """Energy terms since :meth:`reset_accounts` [J] (state now)."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)  # everything at the current state (the next step redoes it)
        pen, stop, strut = self._stored()
        pen0, stop0, strut0 = self._stored0
        e = self._e
        return EnergyTerms(
            motor_work=e["motor"], kinetic=float(d.energy[1]) - self._e0[0],
            potential=float(d.energy[0]) - self._e0[1],
            damping=e["damping"] - (strut - strut0),
            contact_tangential=e["tang"],
            contact_normal=e["normal"] - (pen - pen0),
            constraint=e["constraint"] - (stop - stop0),
            elastic=(pen - pen0) + (stop - stop0),
        )

    def _step_planar(self, taus: Sequence[float]) -> None:
        """One step with wheel torques [Nm] (compiled loop when available)."""
        if self._fast is not None:
            self._run_fast(taus, 1)
        else:
            self._step_python(taus)

    #: a model whose wheels sit at y != 0 and whose body rolls and yaws (the 3-D model):
    #: contact-point velocities with the lateral lever arms, the sites at the wheel's y
    _lateral = False

    def _wheel_contacts(self) -> list[Any]:
        """Per wheel, its features' ``contacts(cx, cz, r)`` (one stairs for every wheel)."""
        return [self.features.contacts] * len(self._wheels)

    def _wheel_friction(self) -> list[FrictionParams]:
        """Per wheel, its friction law (one for every wheel)."""
        return [self.friction] * len(self._wheels)

    def _yaw_step(self, yaw: float) -> None:
        """The step's yaw moment of the wheel forces [N m] (lateral models keep it)."""

    def _cheap_trn(self, on: bool) -> None:
        """The contact actuators' transmission while ``mj_step1`` runs (as the compiled
        loop's ``cheap_trn``): on, a joint transmission on the wheel's hinge; off, back to the
        contact site. ``mj_step1``'s site Jacobians with the last step's gears would be
        replaced before the step's own ``mj_transmission``: the same step, cheaper."""
        m = self.model
        tt, ti = m.actuator_trntype, m.actuator_trnid
        joint, site = int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_SITE)
        for w in self._wheels:
            j = int(m.dof_jntid[w.dof])
            for k, (ta, na) in enumerate(w.slots):
                for a in (ta, na):
                    tt[a] = joint if on else site
                    ti[a, 0] = j if on else w.sites[k]

    def _step_python(self, taus: Sequence[float]) -> None:
        """The reference step loop (the compiled one does the same arithmetic)."""
        m, d = self.model, self.data
        dt = self.dt
        lat = self._lateral
        self._cheap_trn(True)
        mujoco.mj_step1(m, d)
        self._cheap_trn(False)
        qv = d.qvel.tolist()
        xposl = d.xpos.tolist()
        xmats = d.xmat.tolist()
        cvel = d.cvel.tolist()
        ox, oy, oz = d.subtree_com[self._root].tolist()
        r = self.r
        fps = self._wheel_friction()
        k_c, n_exp, c_max, d_max = self._law
        feats = self._wheel_contacts()
        bflat, cflat, gflat, vflat, sflat = self._flat
        recs: list[list[Any]] = []  # per contact, see the layout where it is appended
        used: set[int] = set()
        for wi, w in enumerate(self._wheels):
            b = w.body
            fp = fps[wi]
            cx, cy, cz = xposl[b]
            cv = cvel[b]
            om = cv[1]
            if lat:  # the roll and yaw rates times the wheel's lateral arm
                wx, wz = cv[0], cv[2]
                vcx = cv[3] + om * (cz - oz) - wz * (cy - oy)
                vcz = cv[5] + wx * (cy - oy) - om * (cx - ox)
            else:
                vcx = cv[3] + om * (cz - oz)
                vcz = cv[5] - om * (cx - ox)
            cons = feats[wi](cx, cz, r)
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
                gn = g**n_exp
                n0 = k_c * gn - coeff * vn
                if n0 <= 0.0:
                    n0, coeff = 0.0, 0.0
                ta, na = w.slots[k]
                used.add(ta)
                used.add(na)
                # tangential actuator: force ft0 + b2 (v - vl) along t, linearised at vl = vt
                ft0, b2 = _linearise(bflat, cflat, ta, vt, n0, fp)
                vflat[ta] = vt
                o = ta * 6  # gear in the site (= wheel body) frame: R^T t
                gflat[o] = R[0] * tx + R[6] * tz
                gflat[o + 1] = R[1] * tx + R[7] * tz
                gflat[o + 2] = R[2] * tx + R[8] * tz
                # normal actuator: n0 - coeff (v - vn) along n
                bflat[na * 10 + 2] = -coeff
                cflat[na] = n0 + coeff * vn
                vflat[na] = vn
                o = na * 6
                gflat[o] = R[0] * nx + R[6] * nz
                gflat[o + 1] = R[1] * nx + R[7] * nz
                gflat[o + 2] = R[2] * nx + R[8] * nz
                o = w.sites[k] * 3
                sflat[o] = px
                sflat[o + 1] = cy if lat else 0.0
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
            # velocities after the step on the step's own geometry: what the implicit update
            # used for every linear velocity term (contacts, passive damping)
            mujoco.mj_fwdVelocity(m, d)
            cvel1 = d.cvel.tolist()
            worst = 0.0
            for rec in recs:  # slip and normal speeds at the end; friction against the law
                wi, tx, tz, nx, nz, ex, ez = rec[0:7]
                cx, cy, cz = xposl[self._wheels[wi].body]
                cv = cvel1[self._wheels[wi].body]
                om = cv[1]
                if lat:
                    wx, wz = cv[0], cv[2]
                    vpx = cv[3] + om * (cz - oz) - wz * (cy - oy) + om * ex
                    vpz = cv[5] + wx * (cy - oy) - om * (cx - ox) + om * ez
                else:
                    vpx = cv[3] + om * (cz - oz) + om * ex
                    vpz = cv[5] - om * (cx - ox) + om * ez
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
            # redo the step from its start, each contact linearised at its end slip speed (at 0
            # if the slip reversed, half-way from the last point from the fourth solve on); the
            # last solve allowed with the friction at that point alone (bounded by mu_s N)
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
                if rec[13] * rec[16] < 0.0:  # the slip reversed: try sticking
                    vl = 0.0
                elif it >= 4:  # slow or circling: relax
                    vl = 0.5 * (rec[13] + rec[16])
                rec[13] = vl
                rec[14], rec[15] = _linearise(bflat, cflat, ta, vl, rec[9], rec[18], stiff)
                vflat[ta] = rec[7]
                vflat[rec[12]] = rec[8]
        # ---------------------------------------------------------- bookkeeping
        qv1 = d.qvel.tolist()
        hdt = 0.5 * dt
        motor = 0.0
        # passive forces (wheel damping B, the strut's spring and damping) at the end velocity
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
            if lat:  # about the vertical through the centre of mass
                yaw -= (xposl[w.body][1] - oy) * (ft * rec[1] + fn * rec[3])
            w.contact_work += dt_ + dn_
            w.n_sum += n0  # the N the friction law used
            w.t_sum += ft
            if n0 > 0.0:  # the smallest slip speed over the wheel's pushing contacts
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
                if speed > fps[wi].v_s:
                    w.slip_sliding += speed * dt
            else:
                w.main_v = 0.0
        qc = d.qfrc_constraint.tolist()
        e = self._e
        e["motor"] += motor
        e["damping"] -= passive
        e["constraint"] += self._post_step(qv, qv1, hdt)
        e["tang"] += tang
        e["normal"] += normal
        e["constraint"] -= hdt * sum(f * (a + b) for f, a, b in zip(qc, qv, qv1, strict=True))
        if lat:
            self._yaw_step(yaw)

    # hooks for plants with extra penalty actuators
    def _pre_step(self, qv: list[float]) -> None:
        """Set extra actuators before the step (qv: velocities at the step's start)."""

    def _post_step(self, qv: list[float], qv1: list[float], hdt: float) -> float:
        """Energy [J] the extra actuators dissipated over the step."""
        return 0.0

    def _stop_energy(self) -> float:
        """Energy [J] stored in extra penalty springs (state now)."""
        return 0.0

    def _wheel_penetration_energy(self, w: _Wheel) -> float:
        """Energy [J] stored in one wheel's penetrations (state now)."""
        law = self.law
        c = self.data.xpos[w.body]
        return sum(law.elastic_energy(con[0])
                   for con in self.features.contacts(float(c[0]), float(c[2]), self.r))

    def _penetration_energy(self) -> float:
        """Energy [J] stored in the wheels' penetrations (state now, after mj_forward)."""
        return sum(self._wheel_penetration_energy(w) for w in self._wheels)

    def _dissipated(self, w: _Wheel) -> float:
        """[J] dissipated at one wheel's contacts since reset_accounts (tangential friction and
        eq. 17's damping): the contact forces' work less the change of the energy stored in
        its penetrations, so it never decreases; the wheels' sum is the energy balance's
        contact_tangential + contact_normal."""
        return w.contact_work - (self._penetration_now(w) - w.pen0)

    def _penetration_now(self, w: _Wheel) -> float:
        """:meth:`_wheel_penetration_energy`, taken from the compiled step when the axle is
        where that step found the wheel's contacts (the same sum, bit for bit: the trace
        samples it every period), else computed."""
        if w.pen_c >= 0.0:
            x = self._xflat
            b = 3 * w.body
            if x.item(b) == w.pen_cx and x.item(b + 2) == w.pen_cz:
                return w.pen_c
        return self._wheel_penetration_energy(w)

    def _strut_energy(self) -> float:
        """Energy [J] in tendon springs (part of MuJoCo's potential energy)."""
        m, d = self.model, self.data
        total = 0.0
        for i in range(m.ntendon):
            k = float(m.tendon_stiffness[i])
            L0 = float(m.tendon_lengthspring[i][0])
            total += 0.5 * k * (float(d.ten_length[i]) - L0) ** 2
        return total

    def _stored(self) -> tuple[float, float, float]:
        return self._penetration_energy(), self._stop_energy(), self._strut_energy()
