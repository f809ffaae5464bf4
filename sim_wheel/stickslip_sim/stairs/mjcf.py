"""The MJCF of the planar robot on the stairs, generated from the geometry (the model is data).

Bodies: chassis (slide x, slide z, hinge pitch at the rear axle) carrying the rear wheel w3,
rocker a (hinge at pivot A, with limit stops) carrying the bogie (hinge at pin C) with the
middle and front wheels, and rocker b from pivot B on the chassis to pin D on the bogie as a
stiff strut (a spatial tendon of rest length |BD|, 2e6 N/m, 3e3 N s/m; its 0.5 kg is lumped
into the bogie): the four-bar's closed loop. Why not MuJoCo's ``connect`` equality: the
constraint solver does not see the contact's implicit damping, and the mismatch injected
energy (measured: +209 J in 3 s at rest with eq. 17's damping, instability at high loads);
a passive strut is integrated with the rest (its damping implicitly) and stores its energy
visibly. The stops are a penalty torque (2e3 Nm/rad, 20 Nm s/rad) on a joint actuator for
the same reason. Wheels are hinges with the reflected rotor
inertia J as armature and the module's damping B.

Every rigid part is solid in the shape that is drawn (issue 22): the chassis is a box (its
underside ``ground_clearance`` above the floor, from ``chassis_x`` and up to
``chassis_top``) holding its centre of mass, with a bracket (a capsule) from the box to any
of the rear axle and pivots A and B outside it; rocker a is a capsule from A to C; the bogie
is its arms C-w2, C-D and D-w1 (capsules), with a web from the arms to its centre of mass
where they do not hold it. Rocker b, a tendon, has no collider. MuJoCo's own collisions are
used only for these colliders against the stair boxes (``contype``/``conaffinity``: robot
parts test against the stairs only, never each other), frictional with the robot file's
``body_mu`` (the robot's geoms have the higher ``priority``, so theirs is used), soft. Wheels
have no MuJoCo geoms that
collide: their contact with the stairs is ours (:mod:`.contact`), applied through two site
actuators per contact slot (tangential and normal) whose sites and directions are moved
to the contact point every step, so the stiff velocity terms (the friction slope in the
stick region and eq. 17's damping) are integrated implicitly by ``implicitfast``.

Conventions: MuJoCo hinges about +y turn +x towards -z, so a positive wheel angle rolls the
robot forward (+x) and a positive chassis pitch joint is nose down.
"""

from __future__ import annotations

import math

from stickslip_sim.stairs.geometry import RobotGeometry, Stairs

__all__ = ["SIDES3D", "SLOTS", "STOP_C", "STOP_K", "STRUT_C", "STRUT_K", "WHEELS", "WHEELS3D",
           "bogie_com", "bogie_geoms", "build_mjcf", "build_mjcf3d", "build_rig_mjcf",
           "chassis_geoms"]

WHEELS = ("w1", "w2", "w3")  # front, middle, rear (drive nodes 1, 2, 3 and 4, 5, 6)
SLOTS = 2  # contacts per wheel handled at once (a concave corner gives two)
STRUT_K = 2.0e6  # [N/m] axial stiffness of rocker b, the four-bar's strut
STRUT_C = 3.0e3  # [N s/m] its damping (about critical for the bogie's mass)
STOP_K = 2.0e3  # [Nm/rad] stiffness of rocker a's limit stops
STOP_C = 20.0  # [Nm s/rad] their damping
#: Chassis/link-stair contacts: MuJoCo's soft contact, stiffened from its default
#: (timeconst 0.02 s let a chassis sink 8 mm into a nosing on 140 mm risers) to a 4 ms
#: timeconst (>= 2 steps at the 1 ms step) and a harder impedance; see docs/robot.md.
BODY_SOLREF = "0.004 1"
BODY_SOLIMP = "0.95 0.99 0.001"
_SOL = f'solref="{BODY_SOLREF}" solimp="{BODY_SOLIMP}"'
ROBOT_COLLIDE = f'contype="2" conaffinity="1" priority="1" {_SOL}'
STAIR_COLLIDE = f'contype="1" conaffinity="2" {_SOL}'
Vec3 = tuple[float, float, float]


def _f(*v: float) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _friction(g: RobotGeometry) -> str:
    return f'friction="{g.body_mu:.9g} 0.005 0.0001"'


def _capsule(name: str, p0: tuple[float, float], p1: tuple[float, float], radius: float,
             y: float = 0, g: RobotGeometry | None = None) -> str:
    mu = _friction(g) if g is not None else 'friction="0.5 0.005 0.0001"'
    return (f'<geom name="{name}" type="capsule" fromto="{_f(p0[0], y, p0[1], p1[0], y, p1[1])}" '
            f'size="{radius:.9g}" mass="0" {ROBOT_COLLIDE} {mu} '
            f'rgba="0.3 0.3 0.35 1"/>')


def _capsule3(name: str, p0: Vec3, p1: Vec3, g: RobotGeometry) -> str:
    return (f'<geom name="{name}" type="capsule" fromto="{_f(*p0, *p1)}" '
            f'size="{g.link_radius:.9g}" mass="0" {ROBOT_COLLIDE} {_friction(g)} '
            f'rgba="0.3 0.3 0.35 1"/>')


def _seg_dist(p: tuple[float, float], a: tuple[float, float],
              b: tuple[float, float]) -> tuple[float, tuple[float, float]]:
    """Distance [m] from ``p`` to the segment ``a``-``b`` and the nearest point on it."""
    dx, dz = b[0] - a[0], b[1] - a[1]
    L2 = dx * dx + dz * dz
    t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dz) / L2))
    q = (a[0] + t * dx, a[1] + t * dz)
    return math.dist(p, q), q


def chassis_geoms(g: RobotGeometry, half: float = 0.0, tag: str = "") -> str:
    """The chassis body's colliders [chassis frame]: the box (``half`` = 0: the planar model,
    a plate of 2 ``link_radius`` at y = 0; else the whole robot's, across the track of
    2 ``half`` [m] and ``link_radius`` past each wheel plane) and a bracket (a capsule of
    ``link_radius``) from the box to each of the chassis origin (its joints), the rear axle
    and pivots A and B that it does not hold. The centre of mass is inside the box (the
    geometry checks it)."""
    x0, x1, z0, z1 = g.chassis_box
    rad = g.link_radius
    hy = half + rad
    out = [f'<geom name="chassis{tag}" type="box" pos="{_f((x0 + x1) / 2, 0, (z0 + z1) / 2)}" '
           f'size="{_f((x1 - x0) / 2, hy, (z1 - z0) / 2)}" mass="0" {ROBOT_COLLIDE} '
           f'{_friction(g)} rgba="0.3 0.3 0.35 1"/>']
    tol = 1e-9

    def bracket(name: str, p: tuple[float, float], y: float) -> None:
        q = (min(max(p[0], x0), x1), min(max(p[1], z0), z1))
        if math.dist(p, q) > tol:
            out.append(_capsule3(name, (p[0], y, p[1]), (q[0], y, q[1]), g))

    origin = (0.0, 0.0)
    ys = (0.0,) if half == 0.0 else (half, -half)
    sides = ("",) if half == 0.0 else ("_L", "_R")
    if half != 0.0 and g.w3 == origin and math.dist(
            origin, (min(max(0.0, x0), x1), min(max(0.0, z0), z1))) > tol:
        # the rear axle below (or behind) the box: a tube across the track holds it
        out.append(_capsule3(f"chassis_axle{tag}", (0.0, -half, 0.0), (0.0, half, 0.0), g))
    elif g.w3 != origin or half != 0.0:
        bracket(f"chassis_origin{tag}", origin, 0.0)
    for y, side in zip(ys, sides, strict=True):
        bracket(f"chassis_w3{side}{tag}", g.w3, y)
        bracket(f"chassis_A{side}{tag}", g.A, y)
        bracket(f"chassis_B{side}{tag}", g.B_pivot, y)
    return "".join(out)


def bogie_com(g: RobotGeometry) -> tuple[float, float]:
    """The bogie body's centre of mass [m] from pin C (chassis axes, start pose): the mean of
    pins C, D and the two axles (the bogie frame with rocker b's mass lumped)."""
    C, D = g.start_pose()
    w = g.wheels()
    return ((C[0] + D[0] + w["w1"][0] + w["w2"][0]) / 4 - C[0],
            (C[1] + D[1] + w["w1"][1] + w["w2"][1]) / 4 - C[1])


def bogie_geoms(g: RobotGeometry, tag: str = "") -> str:
    """The bogie's colliders [from pin C]: its arms C-w2, C-D and D-w1 as drawn, and a web
    from the nearest arm to the centre of mass where the arms do not hold it."""
    C, D = g.start_pose()
    w = g.wheels()
    rad = g.link_radius
    Dc = (D[0] - C[0], D[1] - C[1])
    w2 = (w["w2"][0] - C[0], w["w2"][1] - C[1])
    w1 = (w["w1"][0] - C[0], w["w1"][1] - C[1])
    arms = [("bogie_arm2", (0.0, 0.0), w2), ("bogie", (0.0, 0.0), Dc), ("bogie_arm1", Dc, w1)]
    out = [_capsule(f"{n}{tag}", a, b, rad, g=g) for n, a, b in arms]
    com = bogie_com(g)
    dist, q = min((_seg_dist(com, a, b) for _, a, b in arms), key=lambda t: t[0])
    if dist > rad:
        out.append(_capsule(f"bogie_web{tag}", q, com, rad, g=g))
    return "".join(out)


def _wheel(name: str, pos: tuple[float, float], g: RobotGeometry, y: float = 0) -> str:
    sites = "".join(f'<site name="{name}_s{k}" size="0.004"/>' for k in range(SLOTS))
    return (
        f'<body name="{name}" pos="{_f(pos[0], y, pos[1])}">'
        f'<joint name="{name}" type="hinge" axis="0 1 0" armature="{g.J:.9g}" '
        f'damping="{g.B:.9g}"/>'
        f'<inertial pos="0 0 0" mass="{g.wheel_mass:.9g}" diaginertia="1e-5 1e-5 1e-5"/>'
        f'<geom type="cylinder" size="{g.r:.9g} 0.02" euler="1.5707963 0 0" contype="0" '
        f'conaffinity="0" mass="0" rgba="0.1 0.1 0.1 1"/>'
        f"{sites}</body>"
    )


def _contact_actuators(names: tuple[str, ...]) -> str:
    out = [f'<motor name="{n}_motor" joint="{n}" gear="1"/>' for n in names]
    for n in names:
        for k in range(SLOTS):
            for axis in ("t", "n"):
                out.append(f'<general name="{n}_{axis}{k}" site="{n}_s{k}" gear="0 0 0 0 0 0" '
                           'gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 0 0"/>')
    return "\n".join(out)


def build_rig_mjcf(g: RobotGeometry, load_mass: float, blocked: bool, dt: float = 1e-3) -> str:
    """One wheel under a cart of ``load_mass`` [kg] on a floor; ``blocked``: the cart cannot
    move in x (the wheel spins in place, eq. 1's blocked wheel)."""
    xj = "" if blocked else '<joint name="x" type="slide" axis="1 0 0"/>'
    return f"""<mujoco model="stickslip-wheel-rig">
<compiler angle="radian" autolimits="true"/>
<option timestep="{dt:.9g}" integrator="implicitfast" gravity="0 0 -9.81">
  <flag energy="enable"/>
</option>
<worldbody>
<body name="cart" pos="0 0 {g.r:.9g}">
  {xj}<joint name="z" type="slide" axis="0 0 1"/>
  <inertial pos="0 0 0" mass="{load_mass:.9g}" diaginertia="0.01 0.01 0.01"/>
  {_wheel("w", (0.0, 0.0), g)}
</body>
</worldbody>
<actuator>
{_contact_actuators(("w",))}
</actuator>
</mujoco>
"""


def build_mjcf(g: RobotGeometry, s: Stairs, dt: float = 1e-3) -> str:
    """MJCF text of the robot (start pose: rear axle at x = 0, z = lift) on the stairs."""
    C, D = g.start_pose()
    w = g.wheels()
    A, B = g.A, g.B_pivot
    lift = g.r - min(p[1] for p in w.values())  # chassis origin height: lowest wheel on the floor
    rad = g.link_radius
    # stair boxes: floor, then one box per step reaching the end of the landing
    end = s.last_riser + s.landing
    boxes = [f'<geom name="floor" type="box" pos="{_f((end - s.approach) / 2, 0, -0.05)}" '
             f'size="{_f((end + s.approach) / 2, 0.3, 0.05)}" {STAIR_COLLIDE} '
             f'friction="0.5 0.005 0.0001" rgba="0.8 0.75 0.6 1"/>']
    for i, xr in enumerate(s.risers()):
        boxes.append(
            f'<geom name="step{i + 1}" type="box" '
            f'pos="{_f((xr + end) / 2, 0, (i + 0.5) * s.rise)}" '
            f'size="{_f((end - xr) / 2, 0.3, s.rise / 2)}" {STAIR_COLLIDE} '
            f'friction="0.5 0.005 0.0001" rgba="0.8 0.75 0.6 1"/>')
    cx, cz = g.chassis_com
    bog_com = bogie_com(g)
    Ca = (C[0] - A[0], C[1] - A[1])
    Dc = (D[0] - C[0], D[1] - C[1])
    return f"""<mujoco model="stickslip-robot">
<compiler angle="radian" autolimits="true"/>
<option timestep="{dt:.9g}" integrator="implicitfast" gravity="0 0 -9.81">
  <flag energy="enable"/>
</option>
<worldbody>
{''.join(boxes)}
<body name="chassis" pos="{_f(0, 0, lift)}">
  <joint name="x" type="slide" axis="1 0 0"/>
  <joint name="z" type="slide" axis="0 0 1"/>
  <joint name="pitch" type="hinge" axis="0 1 0"/>
  <inertial pos="{_f(cx, 0, cz)}" mass="{g.chassis_mass:.9g}"
    diaginertia="{_f(g.chassis_inertia, g.chassis_inertia, g.chassis_inertia)}"/>
  {chassis_geoms(g)}
  {_wheel("w3", g.w3, g)}
  <body name="rocker_a" pos="{_f(A[0], 0, A[1])}">
    <joint name="rocker_a" type="hinge" axis="0 1 0"/>
    <inertial pos="{_f(Ca[0] / 2, 0, Ca[1] / 2)}" mass="{g.rocker_mass:.9g}"
      diaginertia="1e-3 1e-3 1e-3"/>
    {_capsule("rocker_a", (0.0, 0.0), Ca, rad, g=g)}
    <body name="bogie" pos="{_f(*Ca[:1], 0, Ca[1])}">
      <joint name="bogie" type="hinge" axis="0 1 0"/>
      <inertial pos="{_f(bog_com[0], 0, bog_com[1])}" mass="{g.bogie_mass + g.rocker_mass:.9g}"
        diaginertia="0.01 0.01 0.01"/>
      {bogie_geoms(g)}
      <site name="pin_D" pos="{_f(Dc[0], 0, Dc[1])}" size="0.005"/>
      {_wheel("w2", (w["w2"][0] - C[0], w["w2"][1] - C[1]), g)}
      {_wheel("w1", (w["w1"][0] - C[0], w["w1"][1] - C[1]), g)}
    </body>
  </body>
  <site name="pivot_B" pos="{_f(B[0], 0, B[1])}" size="0.005"/>
</body>
</worldbody>
<tendon>
  <spatial name="rocker_b" stiffness="{STRUT_K:.9g}" damping="{STRUT_C:.9g}"
    springlength="{g.rocker_b:.9g}">
    <site site="pivot_B"/><site site="pin_D"/>
  </spatial>
</tendon>
<actuator>
{_contact_actuators(WHEELS)}
<general name="stops" joint="rocker_a" gaintype="fixed" gainprm="0" biastype="affine"
  biasprm="0 0 0"/>
</actuator>
</mujoco>
"""


#: The 3-D model's wheels, drive nodes 1..6: left front, middle, rear; right front, middle,
#: rear (left: y = +track/2, y pointing left of the climbing direction)
WHEELS3D = ("w1", "w2", "w3", "w4", "w5", "w6")
#: (suffix, sign of y, (front, middle, rear) wheel names) of each side
SIDES3D = (("L", 1.0, ("w1", "w2", "w3")), ("R", -1.0, ("w4", "w5", "w6")))


def _stair_boxes(s: Stairs, y: float, half: float, tag: str) -> str:
    """One side's floor and step boxes, centred at ``y`` [m], ``half`` [m] wide each way."""
    end = s.last_riser + s.landing
    boxes = [f'<geom name="floor{tag}" type="box" pos="{_f((end - s.approach) / 2, y, -0.05)}" '
             f'size="{_f((end + s.approach) / 2, half, 0.05)}" {STAIR_COLLIDE} '
             f'friction="0.5 0.005 0.0001" rgba="0.8 0.75 0.6 1"/>']
    for i, xr in enumerate(s.risers()):
        boxes.append(
            f'<geom name="step{i + 1}{tag}" type="box" '
            f'pos="{_f((xr + end) / 2, y, (i + 0.5) * s.rise)}" '
            f'size="{_f((end - xr) / 2, half, s.rise / 2)}" {STAIR_COLLIDE} '
            f'friction="0.5 0.005 0.0001" rgba="0.8 0.75 0.6 1"/>')
    return "".join(boxes)


def build_mjcf3d(g: RobotGeometry, left: Stairs, right: Stairs, dt: float = 1e-3) -> str:
    """MJCF text of the whole robot in 3-D: both sides, each on its own stairs.

    One chassis (2 ``chassis_mass``, pitch inertia 2 ``chassis_inertia``, roll inertia
    ``chassis_roll_inertia``) with joints slide x, slide z, hinge pitch (about y) and hinge roll
    (about the chassis's x), all at the rear axle's midpoint; yaw and the lateral slide are held
    (a guided climb). Each side is the planar model's linkage (rocker a with its stops, the
    bogie, the strut rocker b) and wheels, at y = +track/2 (left: w1, w2, w3; rocker_a_L,
    bogie_L, rocker_b_L, stops_L) and -track/2 (right: w4, w5, w6; ..._R). Each side's stair
    boxes span track/2 either side of its wheel plane; the chassis body is one box across the
    track (:func:`chassis_geoms`), so it meets both sides' stairs.
    """
    C, D = g.start_pose()
    w = g.wheels()
    A, B = g.A, g.B_pivot
    lift = g.r - min(p[1] for p in w.values())
    rad = g.link_radius
    half = g.track / 2.0
    cx, cz = g.chassis_com
    bog_com = bogie_com(g)
    Ca = (C[0] - A[0], C[1] - A[1])
    Dc = (D[0] - C[0], D[1] - C[1])
    boxes, sides, tendons, stops = [], [], [], []
    for (tag, sign, (front, middle, rear)), s in zip(SIDES3D, (left, right), strict=True):
        y = sign * half
        boxes.append(_stair_boxes(s, y, half, f"_{tag}"))
        sides.append(f"""  {_wheel(rear, g.w3, g, y)}
  <body name="rocker_a_{tag}" pos="{_f(A[0], y, A[1])}">
    <joint name="rocker_a_{tag}" type="hinge" axis="0 1 0"/>
    <inertial pos="{_f(Ca[0] / 2, 0, Ca[1] / 2)}" mass="{g.rocker_mass:.9g}"
      diaginertia="1e-3 1e-3 1e-3"/>
    {_capsule(f"rocker_a_{tag}", (0.0, 0.0), Ca, rad, g=g)}
    <body name="bogie_{tag}" pos="{_f(Ca[0], 0, Ca[1])}">
      <joint name="bogie_{tag}" type="hinge" axis="0 1 0"/>
      <inertial pos="{_f(bog_com[0], 0, bog_com[1])}" mass="{g.bogie_mass + g.rocker_mass:.9g}"
        diaginertia="0.01 0.01 0.01"/>
      {bogie_geoms(g, f"_{tag}")}
      <site name="pin_D_{tag}" pos="{_f(Dc[0], 0, Dc[1])}" size="0.005"/>
      {_wheel(middle, (w["w2"][0] - C[0], w["w2"][1] - C[1]), g)}
      {_wheel(front, (w["w1"][0] - C[0], w["w1"][1] - C[1]), g)}
    </body>
  </body>
  <site name="pivot_B_{tag}" pos="{_f(B[0], y, B[1])}" size="0.005"/>""")
        tendons.append(f"""  <spatial name="rocker_b_{tag}" stiffness="{STRUT_K:.9g}"
    damping="{STRUT_C:.9g}" springlength="{g.rocker_b:.9g}">
    <site site="pivot_B_{tag}"/><site site="pin_D_{tag}"/>
  </spatial>""")
        stops.append(f'<general name="stops_{tag}" joint="rocker_a_{tag}" gaintype="fixed" '
                     'gainprm="0" biastype="affine" biasprm="0 0 0"/>')
    ip = 2.0 * g.chassis_inertia
    ir = g.chassis_roll_inertia
    nl = "\n"
    return f"""<mujoco model="stickslip-robot-3d">
<compiler angle="radian" autolimits="true"/>
<option timestep="{dt:.9g}" integrator="implicitfast" gravity="0 0 -9.81">
  <flag energy="enable"/>
</option>
<worldbody>
{''.join(boxes)}
<body name="chassis" pos="{_f(0, 0, lift)}">
  <joint name="x" type="slide" axis="1 0 0"/>
  <joint name="z" type="slide" axis="0 0 1"/>
  <joint name="pitch" type="hinge" axis="0 1 0"/>
  <joint name="roll" type="hinge" axis="1 0 0"/>
  <inertial pos="{_f(cx, 0, cz)}" mass="{2.0 * g.chassis_mass:.9g}"
    diaginertia="{_f(ir, ip, ip + ir)}"/>
  {chassis_geoms(g, half)}
  {nl.join(sides)}
</body>
</worldbody>
<tendon>
{nl.join(tendons)}
</tendon>
<actuator>
{_contact_actuators(WHEELS3D)}
{nl.join(stops)}
</actuator>
</mujoco>
"""
