"""The robot on the stairs as a coupled plant: MuJoCo multibody + our stick-slip wheel contact.

``RobotPlant.step(torques)`` advances every wheel together by one ``dt`` (default
:data:`.contact.PLANT_DT`, 0.5 ms: the converged step at eq. 17's damping; the paper's is
1 ms). Per step: MuJoCo's position/velocity stage (``mj_step1``); the wheel
circles against the stair polyline (:mod:`.contact`); per contact, eq. 17's normal force and
the Fig. 6 friction at the slip velocity of the wheel's surface point, applied by two site
actuators at the contact point whose velocity-dependent parts (the friction slope where it is
positive, eq. 17's damping) MuJoCo's ``implicitfast`` integrates implicitly; then
``mj_step2``. The rest of each force is explicit. Why: the stick region's slope and eq. 17's
damping make an explicit step unstable above ~0.2 ms; implicit they are stable at 1 ms.

Energy bookkeeping (trapezoidal velocities over each step, consistent with the implicit update):
``motor work = dKE + dPE + damping + contact dissipation (tangential + normal) + constraint
dissipation (joint stops, four-bar closure, chassis/link-stair contacts) + elastic energy
stored in the penetrations``; :meth:`RobotPlant.energy` reports each term.

Nodes: with ``sides = 2`` (default) drive nodes 1, 2, 3 (left front, middle, rear) and
4, 5, 6 (right) both act on the planar model, which is one side with half the robot's mass;
the torque applied to a planar wheel is the mean of its two drives' torques, and both drives
read the same wheel. With identical controllers and feedback the two torques are identical.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import mujoco

from stickslip_sim.plants.base import WheelTruth
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.contact import PLANT_DT, ContactLaw, StairFeatures
from stickslip_sim.stairs.geometry import GeometryError, RobotGeometry, Stairs
from stickslip_sim.stairs.mjcf import STOP_C, STOP_K, WHEELS, build_mjcf
from stickslip_sim.stairs.multibody import EnergyTerms, MultibodyWheels

__all__ = ["EnergyTerms", "RobotPlant", "RobotWheelTruth"]


@dataclass(frozen=True, slots=True)
class RobotWheelTruth(WheelTruth):
    """Plant truth of one wheel: :class:`WheelTruth` (sums over its contacts, slip at its main
    contact; slip_velocity + = spinning forward, traction along the climbing tangent) plus:"""

    slip_distance_sliding: float = 0.0  # [m] the part of slip_distance with |v| > v_s
    motor_energy: float = 0.0  # [J] integral |tau omega| dt
    z: float = 0.0  # [m] axle z
    in_contact: bool = False
    #: [m/s] the smallest |slip speed| over the wheel's contacts in the last step (>= v_k:
    #: every contact slides; with one contact |slip_velocity|)
    slip_min: float = 0.0


class RobotPlant(MultibodyWheels):
    """Coupled plant: all wheels of the robot on the stairs (implements the Plant protocol)."""

    def __init__(
        self,
        geometry: RobotGeometry,
        stairs: Stairs,
        friction: FrictionParams | None = None,
        law: ContactLaw | None = None,
        dt: float = PLANT_DT,
        sides: int = 2,
        settle: float = 0.5,
        compiled: bool | None = None,
    ) -> None:
        """``compiled``: None uses the compiled step loop if it builds, False never."""
        if isinstance(dt, bool) or not isinstance(dt, float | int) or not 0.0 < dt <= 0.005:
            raise GeometryError(f"dt: must be in (0, 0.005] s, got {dt!r}")
        if sides not in (1, 2):
            raise GeometryError(f"sides: must be 1 or 2, got {sides!r}")
        self.geometry = geometry
        self.stairs = stairs
        self.sides = sides
        self.nodes: tuple[int, ...] = (1, 2, 3, 4, 5, 6) if sides == 2 else (1, 2, 3)
        super().__init__(build_mjcf(geometry, stairs, float(dt)), WHEELS, "chassis",
                         StairFeatures(stairs), geometry.r, geometry.B,
                         friction if friction is not None else FrictionParams(),
                         law if law is not None else ContactLaw())
        m = self.model
        self._check_start()
        self._node_wheel = {1: 0, 2: 1, 3: 2, 4: 0, 5: 1, 6: 2}
        self._chassis = m.body("chassis").id
        self._p_dof = int(m.jnt_dofadr[m.joint("pitch").id])
        self._p_q = int(m.jnt_qposadr[m.joint("pitch").id])
        self._ra_q = int(m.jnt_qposadr[m.joint("rocker_a").id])
        self._ra_dof = int(m.jnt_dofadr[m.joint("rocker_a").id])
        self._stop_act = m.actuator("stops").id
        lo, hi = geometry.stops
        self._qlim = (-hi, -lo)  # MuJoCo's hinge sign is opposite to the x-z angle
        self._stop = (0.0, 0.0, 0.0)  # (b0, b1, b2) in force this step
        #: when a list: (node, slip_min [m/s]) of every :meth:`truth` call is appended (the
        #: lockstep climb's extra trace column, sampled with the row's truth)
        self.sampled: list[tuple[int, float]] | None = None
        self._setup_fast(compiled)
        self._settle(settle)
        self.reset_accounts()

    # ------------------------------------------------------------------ set-up

    def _check_start(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        r = self.geometry.r
        for name in WHEELS:
            c = d.xpos[m.body(name).id]
            g = self.features.min_clearance(float(c[0]), float(c[2]), r)
            if g > 1e-3:
                raise GeometryError(
                    f"[stairs] first_riser: wheel {name} starts inside a step"
                    f" (penetration {g * 1e3:.1f} mm at x = {c[0]:.3f} m)")
        if d.ncon:
            raise GeometryError(
                "[stairs] first_riser: the chassis or the linkage starts inside the stairs")

    def _settle(self, duration: float) -> None:
        """Let the robot come to rest on its wheels, wheels braked (before the clock starts)."""
        self._step_braked(-5.0, round(duration / self.dt))

    # ------------------------------------------------------------------ the stops

    def _stop_config(self) -> tuple[int, int, int, float, float, float, float]:
        lo, hi = self._qlim
        return (self._stop_act, self._ra_q, self._ra_dof, lo, hi, STOP_K, STOP_C)

    def _pre_step(self, qv: list[float]) -> None:
        q = float(self.data.qpos[self._ra_q])
        lo, hi = self._qlim
        if q > hi:
            b = (STOP_K * hi, -STOP_K, -STOP_C)
        elif q < lo:
            b = (STOP_K * lo, -STOP_K, -STOP_C)
        else:
            b = (0.0, 0.0, 0.0)
        if b != self._stop:
            self.model.actuator_biasprm[self._stop_act, :3] = b
            self._stop = b
        self._stop_q = q

    def _post_step(self, qv: list[float], qv1: list[float], hdt: float) -> float:
        b0, b1, b2 = self._stop
        if b1 == 0.0:
            return 0.0
        i = self._ra_dof
        f = b0 + b1 * self._stop_q + b2 * qv1[i]
        return -f * (qv[i] + qv1[i]) * hdt

    def _stop_energy(self) -> float:
        q = float(self.data.qpos[self._ra_q])
        lo, hi = self._qlim
        over = q - hi if q > hi else (q - lo if q < lo else 0.0)
        return 0.5 * STOP_K * over * over

    # ------------------------------------------------------------------ Plant protocol

    @property
    def t(self) -> float:
        """[s] plant time (0 after settling)."""
        return float(self.data.time)

    def theta(self, node: int) -> float:
        """[rad] wheel angle relative to its mount (hub encoder)."""
        v: float = self._qpos.item(self._wheels[self._node_wheel[node]].qadr)
        return v

    def omega(self, node: int) -> float:
        """[rad/s] wheel rate relative to its mount."""
        v: float = self._qvel.item(self._wheels[self._node_wheel[node]].dof)
        return v

    def step(self, torques: Mapping[int, float]) -> None:
        """Advance one ``dt`` with wheel torques [Nm] per drive node (missing nodes: 0)."""
        self._step_n(self._planar_torques(torques), 1)

    def step_held(self, torques: Mapping[int, float], n: int) -> None:
        """``n`` steps with the same torques (the drive bank's fast path)."""
        self._step_n(self._planar_torques(torques), n)

    def _planar_torques(self, torques: Mapping[int, float]) -> list[float]:
        """Per planar wheel [Nm]: the mean of its drives' torques (a missing node: 0)."""
        acc = [0.0, 0.0, 0.0]
        nw = self._node_wheel
        for node, tau in torques.items():
            acc[nw[node]] += tau
        s = float(self.sides)
        return [acc[0] / s, acc[1] / s, acc[2] / s]

    def body(self) -> tuple[float, float, float]:
        """(x [m], z [m], pitch [rad], nose up positive) of the chassis at the rear axle."""
        x, b = self._xflat, 3 * self._chassis
        return (x.item(b), x.item(b + 2), -self._qpos.item(self._p_q))

    def linkage_angle(self) -> float:
        """[rad] rocker a relative to its start angle, in the x-z plane (counter-clockwise +)."""
        v: float = -self._qpos.item(self._ra_q)
        return v

    def truth(self, node: int) -> RobotWheelTruth:
        """Plant truth of the wheel driven by ``node``."""
        sv, traction, n, mu_s_n, mu_k_n, slip, work = self.trace_truth(node)
        w = self._wheels[self._node_wheel[node]]
        d = self.data
        c = d.xpos[w.body]
        return RobotWheelTruth(
            slip_velocity=sv, traction=traction, normal_force=n, mu_s_n=mu_s_n,
            mu_k_n=mu_k_n, slip_distance=slip, slip_distance_sliding=w.slip_sliding,
            contact_work=work, work_in=w.work_in, motor_energy=w.motor_energy,
            x=float(c[0]), arc=w.arc_r * float(d.qpos[w.qadr]), z=float(c[2]),
            in_contact=w.in_contact, slip_min=w.slip_min,
        )

    def trace_truth(self, node: int) -> tuple[float, float, float, float, float, float, float]:
        """The lockstep trace's truth columns of :meth:`truth` (its one definition), as a
        tuple: (slip_velocity, traction, normal_force, mu_s_n, mu_k_n, slip_distance,
        contact_work); appends to :attr:`sampled` as :meth:`truth` does."""
        w = self._wheels[self._node_wheel[node]]
        if self.sampled is not None:
            self.sampled.append((node, w.slip_min))
        fp = self.friction
        n = w.n_sum
        return (w.main_v, w.t_sum, n, fp.mu_s * n, fp.mu_k * n, w.slip, self._dissipated(w))

    # ------------------------------------------------------------------ extras

    def main_normal(self, node: int) -> float:
        """[N] the normal force of the wheel's largest contact (``truth(node).normal_force``
        sums them): equal to it when the wheel is on one contact."""
        return float(self._wheels[self._node_wheel[node]].main_n)

    def wheel_heights(self) -> list[float]:
        """Axle z [m] of every simulated wheel (the stuck rule's "no wheel gaining height")."""
        x = self._xflat
        return [x.item(3 * w.body + 2) for w in self._wheels]

    def wheel_positions(self) -> list[tuple[float, float]]:
        """Axle (x, z) [m] of w1, w2, w3."""
        return [(float(self.data.xpos[w.body][0]), float(self.data.xpos[w.body][2]))
                for w in self._wheels]
