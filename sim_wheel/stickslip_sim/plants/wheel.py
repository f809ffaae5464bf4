"""Single-wheel plant (Choi et al. 2007, eq. 1) with a velocity-based friction contact.

    J dw/dt = tau - B w - r T,      T = mu(v_slip) N(t),      v_slip = r w - v

``w`` [rad/s] wheel speed, ``tau`` [Nm] torque at the wheel, ``v`` [m/s] body speed
(0 for a :class:`BlockedWheel`; for a :class:`QuarterVehicle` ``m dv/dt = T - F_load - c v``).

Integration: 2-stage, 2nd-order, L-stable SDIRK (Alexander 1977, gamma = 1 - 1/sqrt 2),
stiffly accurate. Each stage is implicit in the friction; the linear terms are solved in
closed form, which leaves one scalar equation in the stage slip velocity,
``s + c mu(s) = s_free``, solved per branch of the friction law (closed form when sliding,
monotone Newton on the stick cubic, safeguarded Newton on the transition cubic). Why this
scheme, and what it costs, is in ``docs/plant.md``.

Energy bookkeeping uses the same RK quadrature on the stage values, so every term is
a sum of non-negative pieces where the physics says so (contact dissipation
``T v_slip >= 0`` at every stage because ``mu`` is odd).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from stickslip_fw.core.numbers import NumberError, non_negative_float, positive_float

from stickslip_sim.plants.friction import FrictionParams, _check_finite, mu

__all__ = [
    "GAMMA",
    "BlockedWheel",
    "Body",
    "NormalForce",
    "QuarterVehicle",
    "WheelParams",
    "WheelPlant",
    "WheelState",
    "make_stage_solver",
]

GAMMA = 1.0 - 1.0 / math.sqrt(2.0)  # SDIRK2 diagonal coefficient (and stage-1 time fraction)


_finite = _check_finite  # validation shared with the friction parameters


def _positive(name: str, value: float) -> float:
    try:
        return positive_float(value)
    except NumberError as exc:
        raise ValueError(f"{name}: {exc}") from None


def _non_negative(name: str, value: float) -> float:
    try:
        return non_negative_float(value)
    except NumberError as exc:
        raise ValueError(f"{name}: {exc}") from None


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True, slots=True)
class WheelParams:
    """Wheel module parameters (Sect. 4.1; J is ours, the paper's value was lost).

    ``J`` default 0.06 kg m^2: Maxon EC 45 flat 50 W rotor, ~92.5 g cm^2 = 9.25e-6 kg m^2,
    reflected through the 80:1 harmonic drive: 9.25e-6 * 80^2 = 0.059 kg m^2, plus the
    wheel and the wave generator. The reflected rotor dominates.
    """

    J: float = 0.06  # [kg m^2] wheel inertia about its axle, rotor reflected
    B: float = 0.01  # [N m s] internal viscous damping of the wheel module
    r: float = 0.06  # [m] wheel radius

    def __post_init__(self) -> None:
        object.__setattr__(self, "J", _positive("J", self.J))
        object.__setattr__(self, "B", _non_negative("B", self.B))
        object.__setattr__(self, "r", _positive("r", self.r))


@dataclass(frozen=True, slots=True)
class NormalForce:
    """``N(t) = N0 + amplitude * sin(2 pi f t + phase)`` [N]; amplitude 0 gives a constant.

    ``N0`` = 100 N is **reconstructed** (the paper keeps only "max - min = 100 N").
    """

    N0: float = 100.0  # [N] mean normal force
    amplitude: float = 50.0  # [N] sine amplitude, 0 <= amplitude <= N0 (N never negative)
    f: float = 0.2  # [Hz] frequency
    phase: float = 0.0  # [rad]

    def __post_init__(self) -> None:
        object.__setattr__(self, "N0", _non_negative("N0", self.N0))
        object.__setattr__(self, "amplitude", _non_negative("amplitude", self.amplitude))
        object.__setattr__(self, "f", _non_negative("f", self.f))
        object.__setattr__(self, "phase", _finite("phase", self.phase))
        if self.amplitude > self.N0:
            raise ValueError(
                f"amplitude: must be <= N0 ({self.N0!r}) so N stays >= 0, got {self.amplitude!r}"
            )

    def __call__(self, t: float) -> float:
        """Normal force [N] at time ``t`` [s]."""
        return self.N0 + self.amplitude * math.sin(2.0 * math.pi * self.f * t + self.phase)

    def n(self, t: float) -> float:
        """Normal force [N] at time ``t`` [s] (same as calling the object)."""
        return self(t)


@dataclass(frozen=True, slots=True)
class QuarterVehicle:
    """One sixth of the robot's mass riding on the wheel, against a resisting load.

    ``m dv/dt = T - f_load - c_load * v``. The load is a constant force plus a viscous term
    and acts the same way whatever the direction of motion (like a slope), so the body may
    roll backwards when the traction cannot hold it; no one-way clutch, so the energy
    accounting stays exact: ``load_work = integral (f_load + c_load v) v dt``.
    """

    mass: float = 5.5  # [kg] 33 kg robot / 6 wheels
    f_load: float = 20.0  # [N] constant resisting force (positive opposes forward motion)
    c_load: float = 400.0  # [N s/m] viscous resisting coefficient

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", _positive("mass", self.mass))
        object.__setattr__(self, "f_load", _finite("f_load", self.f_load))
        object.__setattr__(self, "c_load", _non_negative("c_load", self.c_load))


@dataclass(frozen=True, slots=True)
class BlockedWheel:
    """The wheel pressed against an obstacle: the body does not move (v = 0 always)."""


Body = QuarterVehicle | BlockedWheel


# --------------------------------------------------------------------------- state


@dataclass(frozen=True, slots=True)
class WheelState:
    """Plant state after a step, plus energy bookkeeping and the latest contact values.

    Not validated on construction (it is the plant's output, built once per call).
    Energy identity: ``work_in = dKE + damping_loss + contact_loss + load_work``.
    """

    t: float  # [s] plant time
    theta: float  # [rad] wheel angle
    omega: float  # [rad/s] wheel angular velocity
    x: float  # [m] body position (0 for a blocked wheel)
    v: float  # [m/s] body velocity (0 for a blocked wheel)
    work_in: float = 0.0  # [J] integral tau * omega dt, work done by the drive
    damping_loss: float = 0.0  # [J] integral B omega^2 dt
    contact_loss: float = 0.0  # [J] integral T * v_slip dt, dissipated at the contact (>= 0)
    load_work: float = 0.0  # [J] integral F_load * v dt, work done against the load
    slip_distance: float = 0.0  # [m] integral |v_slip| dt
    traction: float = 0.0  # [N] latest traction force T = mu(v_slip) N
    normal_force: float = 0.0  # [N] latest N(t)
    slip_velocity: float = 0.0  # [m/s] latest v_slip = r omega - v
    mu_s_n: float = 0.0  # [N] latest maximum static friction force mu_s N
    mu_k_n: float = 0.0  # [N] latest kinetic friction force mu_k N
    torque: float = 0.0  # [Nm] torque applied during the last step


# --------------------------------------------------------------------------- stage solver

_SolveFn = Callable[[float, float, float], tuple[float, float]]


def make_stage_solver(p: FrictionParams) -> _SolveFn:
    """Build ``solve(a, c, prev) -> (s, mu(s))`` for ``s + c * mu(s) = a``, ``c >= 0``.

    ``a`` [m/s] is the slip velocity the stage would reach without friction, ``c`` [m/s]
    the friction's weight (stage step x inverse effective mass x N). ``G(s) = s + c mu(s)``
    is odd and, on the stick branch and when sliding, strictly increasing. On the
    transition branch (|s| in (v_s, v_k)) a falling ``mu`` with ``c * max|mu'| > 1`` makes
    ``G`` fold; there the root continuing the previous stage's branch is taken (``prev``,
    [m/s]): a sticking wheel stays stuck until the stick root disappears, a sliding one
    keeps sliding until the slide root disappears.
    """
    mus = p.mu_s
    muk = p.mu_k
    vs = p.v_s
    vk = p.v_k
    span = vk - vs
    dmu = muk - mus
    fold_slope = 1.5 * (-dmu) / span if dmu < 0.0 else 0.0  # max |mu'| on a falling branch
    sqrt = math.sqrt

    def transition(x: float, c: float, lo: float, hi: float) -> tuple[float, float]:
        # Solve G(s) = x on [lo, hi] within (v_s, v_k), where G is increasing.
        glo = lo + c * (mus + dmu * _cub((lo - vs) / span))
        ghi = hi + c * (mus + dmu * _cub((hi - vs) / span))
        if ghi <= glo:
            s = 0.5 * (lo + hi)
        else:
            s = lo + (hi - lo) * (x - glo) / (ghi - glo)
        for _ in range(60):
            d = (s - vs) / span
            m = mus + dmu * d * d * (3.0 - 2.0 * d)
            g = s + c * m - x
            if g > 0.0:
                hi = s
            else:
                lo = s
            dg = 1.0 + c * dmu * 6.0 * d * (1.0 - d) / span
            sn = s - g / dg if dg > 0.0 else 0.5 * (lo + hi)
            if not lo <= sn <= hi:
                sn = 0.5 * (lo + hi)
            if abs(sn - s) <= 1e-16 + 1e-14 * s:
                s = sn
                break
            s = sn
        d = (s - vs) / span
        return s, mus + dmu * d * d * (3.0 - 2.0 * d)

    def solve(a: float, c: float, prev: float) -> tuple[float, float]:
        if a == 0.0:
            return 0.0, 0.0
        neg = a < 0.0
        x = -a if neg else a
        g_vk = vk + c * muk
        if fold_slope * c > 1.0:
            # G folds on the transition branch: local max at s_a, local min at s_b.
            q = span / (6.0 * c * (-dmu))
            root = sqrt(1.0 - 4.0 * q)
            da = 0.5 * (1.0 - root)
            db = 0.5 * (1.0 + root)
            s_a = vs + span * da
            s_b = vs + span * db
            g_a = s_a + c * (mus + dmu * da * da * (3.0 - 2.0 * da))
            g_b = s_b + c * (mus + dmu * db * db * (3.0 - 2.0 * db))
            if x > g_a:
                upper = True
            elif x < g_b:
                upper = False
            else:
                # three roots: keep the branch the previous stage was on (nearest side of
                # the fold, which moves a little with c from stage to stage)
                pr = -prev if neg else prev
                upper = pr > 0.5 * (s_a + s_b)
            if upper:
                if x >= g_vk:
                    s, m = x - c * muk, muk
                else:
                    s, m = transition(x, c, s_b, vk)
            elif x <= vs + c * mus:
                s, m = _stick(x, c, mus, vs, -prev if neg else prev)
            else:
                s, m = transition(x, c, vs, s_a)
        elif x >= g_vk:
            s, m = x - c * muk, muk
        elif x <= vs + c * mus:
            s, m = _stick(x, c, mus, vs, -prev if neg else prev)
        else:
            s, m = transition(x, c, vs, vk)
        if neg:
            return -s, -m
        return s, m

    return solve


def _cub(d: float) -> float:
    return d * d * (3.0 - 2.0 * d)


def _stick(x: float, c: float, mus: float, vs: float, prev: float) -> tuple[float, float]:
    """Solve ``s + c mu_s u (3 - u^2) / 2 = x`` for ``u = s / v_s`` in [0, 1], ``x >= 0``.

    ``f(u) = (v_s + 3A) u - A u^3 - x`` (``A = c mu_s / 2``) is increasing and concave on
    [0, 1], so Newton converges from either side (from the right the first step lands
    left of the root, from the left it rises monotonically). Start: the previous stage's
    slip ``prev`` [m/s, same direction as x] when it is on this branch, else the
    linearised root. Stop at ``|du| < 1e-9``: the quadratic step leaves an error below
    ``max|f''/2f'| du^2 < 1e-16``.
    """
    a3 = 0.5 * c * mus
    lin = vs + 3.0 * a3
    u = prev / vs if 0.0 < prev < vs else x / lin
    for _ in range(40):
        uu = u * u
        du = (lin * u - a3 * uu * u - x) / (lin - 3.0 * a3 * uu)
        u -= du
        if u < 0.0:
            u = 0.0
        if -1e-9 < du < 1e-9:
            break
    if u > 1.0:
        u = 1.0
    return u * vs, 0.5 * mus * u * (3.0 - u * u)


# --------------------------------------------------------------------------- plant


class WheelPlant:
    """Pure single-wheel plant: ``step(state, tau, dt) -> state``; no clock, no I/O.

    ``normal_force`` is a :class:`NormalForce` (fast path) or any callable ``N(t)`` [N].
    """

    __slots__ = ("_m_ke", "_nf", "_nsine", "_solve", "body", "friction", "normal_force", "params")

    def __init__(
        self,
        params: WheelParams | None = None,
        friction: FrictionParams | None = None,
        normal_force: NormalForce | Callable[[float], float] | None = None,
        body: Body | None = None,
    ) -> None:
        self.params = params if params is not None else WheelParams()
        self.friction = friction if friction is not None else FrictionParams()
        self.normal_force = normal_force if normal_force is not None else NormalForce()
        self.body: Body = body if body is not None else BlockedWheel()
        if not isinstance(self.params, WheelParams):
            raise TypeError(f"params: expected WheelParams, got {type(self.params).__name__}")
        if not isinstance(self.friction, FrictionParams):
            raise TypeError(
                f"friction: expected FrictionParams, got {type(self.friction).__name__}"
            )
        if not isinstance(self.body, QuarterVehicle | BlockedWheel):
            raise TypeError(
                f"body: expected QuarterVehicle or BlockedWheel, got {type(self.body).__name__}"
            )
        if not callable(self.normal_force):
            raise TypeError("normal_force: must be a NormalForce or a callable N(t) [N]")
        self._solve = make_stage_solver(self.friction)
        nf = self.normal_force
        if isinstance(nf, NormalForce):
            self._nsine: tuple[float, float, float, float] | None = (
                nf.N0,
                nf.amplitude,
                2.0 * math.pi * nf.f,
                nf.phase,
            )
            self._nf: Callable[[float], float] | None = None
        else:
            self._nsine = None
            self._nf = nf
        self._m_ke = self.body.mass if isinstance(self.body, QuarterVehicle) else 0.0

    # ------------------------------------------------------------------ helpers

    def n(self, t: float) -> float:
        """Normal force [N] at time ``t`` [s]."""
        return float(self.normal_force(t))

    def mu_s_n(self, t: float) -> float:
        """Maximum static friction force mu_s N(t) [N]."""
        return self.friction.mu_s * self.n(t)

    def mu_k_n(self, t: float) -> float:
        """Kinetic friction force mu_k N(t) [N]."""
        return self.friction.mu_k * self.n(t)

    def kinetic_energy(self, state: WheelState) -> float:
        """Kinetic energy of wheel and body [J]."""
        return 0.5 * self.params.J * state.omega**2 + 0.5 * self._m_ke * state.v**2

    def energy_residual(self, start: WheelState, end: WheelState) -> float:
        """``work_in - (dKE + losses + load work)`` between two states [J] (ideally 0)."""
        return (end.work_in - start.work_in) - (
            self.kinetic_energy(end)
            - self.kinetic_energy(start)
            + (end.damping_loss - start.damping_loss)
            + (end.contact_loss - start.contact_loss)
            + (end.load_work - start.load_work)
        )

    def initial_state(
        self, omega: float = 0.0, v: float = 0.0, theta: float = 0.0, x: float = 0.0, t: float = 0.0
    ) -> WheelState:
        """State at rest (or at the given speeds [rad/s], [m/s]) with zeroed accumulators."""
        omega = _finite("omega", omega)
        v = _finite("v", v)
        theta = _finite("theta", theta)
        x = _finite("x", x)
        t = _finite("t", t)
        if isinstance(self.body, BlockedWheel) and (v != 0.0 or x != 0.0):
            raise ValueError(f"v: a BlockedWheel body cannot move, got v={v!r}, x={x!r}")
        n = self.n(t)
        s = self.params.r * omega - v
        f = self.friction
        return WheelState(
            t=t,
            theta=theta,
            omega=omega,
            x=x,
            v=v,
            traction=mu(s, f) * n,
            normal_force=n,
            slip_velocity=s,
            mu_s_n=f.mu_s * n,
            mu_k_n=f.mu_k * n,
        )

    # ------------------------------------------------------------------ stepping

    def step(self, state: WheelState, tau: float, dt: float = 1e-3) -> WheelState:
        """One integration step of ``dt`` [s] with constant wheel torque ``tau`` [Nm]."""
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f"dt: must be finite and > 0, got {dt!r}")
        if not math.isfinite(tau):
            raise ValueError(f"tau: must be finite, got {tau!r}")
        return self._run(state, float(tau), 1, float(dt))

    def steps(self, state: WheelState, tau: float, n: int, dt: float = 1e-3) -> WheelState:
        """``n`` steps of ``dt`` [s] with ``tau`` [Nm] held: bit for bit ``n`` :meth:`step`
        calls."""
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f"dt: must be finite and > 0, got {dt!r}")
        if not math.isfinite(tau):
            raise ValueError(f"tau: must be finite, got {tau!r}")
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f"n: must be an integer >= 0, got {n!r}")
        if n == 0:
            return state
        return self._run(state, float(tau), n, float(dt))

    def advance(
        self, state: WheelState, tau: float, duration: float, dt: float = 1e-3
    ) -> WheelState:
        """Hold ``tau`` [Nm] for ``duration`` [s] in equal steps of at most ``dt`` [s].

        ``duration / dt`` is rounded up to whole steps (10 ms at 1 ms = 10 steps);
        ``duration == 0`` returns ``state`` unchanged.
        """
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f"dt: must be finite and > 0, got {dt!r}")
        if not duration >= 0.0 or not math.isfinite(duration):
            raise ValueError(f"duration: must be finite and >= 0, got {duration!r}")
        if not math.isfinite(tau):
            raise ValueError(f"tau: must be finite, got {tau!r}")
        if duration == 0.0:
            return state
        n = max(1, math.ceil(duration / dt - 1e-9))
        return self._run(state, float(tau), n, duration / n)

    def _run(self, st: WheelState, tau: float, n: int, h: float) -> WheelState:
        """``n`` SDIRK2 steps of ``h`` [s]; all hot state in locals (no validation)."""
        p = self.params
        J = p.J
        B = p.B
        r = p.r
        body = self.body
        hs = GAMMA * h  # stage step
        iw = 1.0 / (1.0 + hs * B / J)
        bw = hs * r / J * iw
        ctw = hs * tau / J * iw
        if isinstance(body, QuarterVehicle):
            m = body.mass
            fl = body.f_load
            cl = body.c_load
            iv = 1.0 / (1.0 + hs * cl / m)
            bv = hs / m * iv
            cfv = hs * fl / m * iv
        else:
            fl = cl = iv = bv = cfv = 0.0
        kk = r * bw + bv  # slip compliance of one stage [m/s per N]
        rho = (1.0 - GAMMA) / GAMMA
        b1 = (1.0 - GAMMA) * h
        b2 = GAMMA * h
        solve = self._solve
        nsine = self._nsine
        nf = self._nf
        if nsine is not None:
            n0, amp, om, ph = nsine
        else:
            n0 = amp = om = ph = 0.0
        sin = math.sin

        t0 = st.t
        th = st.theta
        w = st.omega
        xb = st.x
        v = st.v
        e_in = st.work_in
        e_b = st.damping_loss
        e_c = st.contact_loss
        e_l = st.load_work
        sd = st.slip_distance
        s_prev = st.slip_velocity
        n2 = st.normal_force
        t2 = t0
        tr2 = s2 = 0.0
        for _ in range(n):
            # time accumulates step by step, so n steps in one call are bit for bit n calls
            # of one step (the drive/plant seam steps one dt at a time)
            t1 = t2 + GAMMA * h
            t2 = t2 + h
            if nf is None:
                n1 = n0 + amp * sin(om * t1 + ph)
                n2 = n0 + amp * sin(om * t2 + ph)
            else:
                n1 = nf(t1)
                n2 = nf(t2)
                if not (n1 >= 0.0 and n2 >= 0.0):  # also catches NaN
                    raise ValueError(f"normal_force: N(t) must be >= 0, got {n1!r}, {n2!r}")
            # stage 1: Y1 = y0 + hs f(Y1)
            aw = w * iw + ctw
            av = v * iv - cfv
            s1, m1 = solve(r * aw - av, kk * n1, s_prev)
            tr1 = n1 * m1
            w1 = aw - bw * tr1
            v1 = av + bv * tr1
            # stage 2: Y2 = y0 + (1 - g) h f(Y1) + hs f(Y2)
            aw = (w + rho * (w1 - w)) * iw + ctw
            av = (v + rho * (v1 - v)) * iv - cfv
            s2, m2 = solve(r * aw - av, kk * n2, s1)
            tr2 = n2 * m2
            w2 = aw - bw * tr2
            v2 = av + bv * tr2
            # RK quadrature of positions and energy terms with weights (1 - g, g)
            dth = b1 * w1 + b2 * w2
            th += dth
            xb += b1 * v1 + b2 * v2
            e_in += tau * dth
            e_b += B * (b1 * w1 * w1 + b2 * w2 * w2)
            e_c += b1 * tr1 * s1 + b2 * tr2 * s2
            e_l += b1 * (fl + cl * v1) * v1 + b2 * (fl + cl * v2) * v2
            sd += b1 * (s1 if s1 >= 0.0 else -s1) + b2 * (s2 if s2 >= 0.0 else -s2)
            w = w2
            v = v2
            s_prev = s2
        f = self.friction
        return WheelState(
            t2,
            th,
            w,
            xb,
            v,
            e_in,
            e_b,
            e_c,
            e_l,
            sd,
            tr2,
            n2,
            s2,
            f.mu_s * n2,
            f.mu_k * n2,
            tau,
        )
