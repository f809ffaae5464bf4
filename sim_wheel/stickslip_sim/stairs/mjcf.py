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

MuJoCo's own collisions are used only for the chassis outline, the rockers and the bogie
against the stair boxes (capsules, frictional, soft). Wheels have no MuJoCo geoms that
collide: their contact with the stairs is ours (:mod:`.contact`), applied through two site
actuators per contact slot (tangential and normal) whose sites and directions are moved
to the contact point every step, so the stiff velocity terms (the friction slope in the
stick region and eq. 17's damping) are integrated implicitly by ``implicitfast``.

Conventions: MuJoCo hinges about +y turn +x towards -z, so a positive wheel angle rolls the
robot forward (+x) and a positive chassis pitch joint is nose down.
"""

from __future__ import annotations

from stickslip_sim.stairs.geometry import RobotGeometry, Stairs

__all__ = ["SIDES3D", "SLOTS", "STOP_C", "STOP_K", "STRUT_C", "STRUT_K", "WHEELS", "WHEELS3D",
           "build_mjcf", "build_mjcf3d",
           "build_rig_mjcf"]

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
ROBOT_COLLIDE = f'contype="2" conaffinity="1" {_SOL}'
STAIR_COLLIDE = f'contype="1" conaffinity="2" {_SOL}'


def _f(*v: float) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _capsule(name: str, p0: tuple[float, float], p1: tuple[float, float], radius: float,
             y: float = 0) -> str:
    return (f'<geom name="{name}" type="capsule" fromto="{_f(p0[0], y, p0[1], p1[0], y, p1[1])}" '
            f'size="{radius:.9g}" mass="0" {ROBOT_COLLIDE} friction="0.5 0.005 0.0001" '
            f'rgba="0.3 0.3 0.35 1"/>')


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
    outline = "".join(_capsule(f"chassis{i}", a, b, rad)
                      for i, (a, b) in enumerate(zip(g.chassis_outline, g.chassis_outline[1:],
                                                      strict=False)))
    cx, cz = g.chassis_com
    bog_com = ((C[0] + D[0] + w["w1"][0] + w["w2"][0]) / 4 - C[0],
               (C[1] + D[1] + w["w1"][1] + w["w2"][1]) / 4 - C[1])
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
  {outline}
  {_wheel("w3", g.w3, g)}
  <body name="rocker_a" pos="{_f(A[0], 0, A[1])}">
    <joint name="rocker_a" type="hinge" axis="0 1 0"/>
    <inertial pos="{_f(Ca[0] / 2, 0, Ca[1] / 2)}" mass="{g.rocker_mass:.9g}"
      diaginertia="1e-3 1e-3 1e-3"/>
    {_capsule("rocker_a", (0.0, 0.0), Ca, rad)}
    <body name="bogie" pos="{_f(*Ca[:1], 0, Ca[1])}">
      <joint name="bogie" type="hinge" axis="0 1 0"/>
      <inertial pos="{_f(bog_com[0], 0, bog_com[1])}" mass="{g.bogie_mass + g.rocker_mass:.9g}"
        diaginertia="0.01 0.01 0.01"/>
      {_capsule("bogie", (0.0, 0.0), Dc, rad)}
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
    boxes span track/2 either side of its wheel plane; the chassis outline is drawn on both
    sides (its side plates) for the chassis-stair collisions.
    """
    C, D = g.start_pose()
    w = g.wheels()
    A, B = g.A, g.B_pivot
    lift = g.r - min(p[1] for p in w.values())
    rad = g.link_radius
    half = g.track / 2.0
    cx, cz = g.chassis_com
    bog_com = ((C[0] + D[0] + w["w1"][0] + w["w2"][0]) / 4 - C[0],
               (C[1] + D[1] + w["w1"][1] + w["w2"][1]) / 4 - C[1])
    Ca = (C[0] - A[0], C[1] - A[1])
    Dc = (D[0] - C[0], D[1] - C[1])
    boxes, sides, tendons, stops = [], [], [], []
    for (tag, sign, (front, middle, rear)), s in zip(SIDES3D, (left, right), strict=True):
        y = sign * half
        boxes.append(_stair_boxes(s, y, half, f"_{tag}"))
        outline = "".join(_capsule(f"chassis{i}_{tag}", a, b, rad, y)
                          for i, (a, b) in enumerate(zip(g.chassis_outline,
                                                          g.chassis_outline[1:], strict=False)))
        sides.append(f"""{outline}
  {_wheel(rear, g.w3, g, y)}
  <body name="rocker_a_{tag}" pos="{_f(A[0], y, A[1])}">
    <joint name="rocker_a_{tag}" type="hinge" axis="0 1 0"/>
    <inertial pos="{_f(Ca[0] / 2, 0, Ca[1] / 2)}" mass="{g.rocker_mass:.9g}"
      diaginertia="1e-3 1e-3 1e-3"/>
    {_capsule(f"rocker_a_{tag}", (0.0, 0.0), Ca, rad)}
    <body name="bogie_{tag}" pos="{_f(Ca[0], 0, Ca[1])}">
      <joint name="bogie_{tag}" type="hinge" axis="0 1 0"/>
      <inertial pos="{_f(bog_com[0], 0, bog_com[1])}" mass="{g.bogie_mass + g.rocker_mass:.9g}"
        diaginertia="0.01 0.01 0.01"/>
      {_capsule(f"bogie_{tag}", (0.0, 0.0), Dc, rad)}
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
