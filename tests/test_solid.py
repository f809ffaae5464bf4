"""Every rigid part is solid (issue 22): each body's colliders hold the joints it carries and
its centre of mass, on the compiled MuJoCo model of both shipped robots, planar and 3-D; the
checker (:mod:`stickslip_sim.stairs.mjcheck`) that knows only MuJoCo finds a part that does
not."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from stickslip_sim.stairs import mjcheck
from stickslip_sim.stairs.catalog import resolve_stairs
from stickslip_sim.stairs.geometry import DATA, GeometryError, RobotGeometry, load_robot
from stickslip_sim.stairs.mjcf import build_mjcf, build_mjcf3d

ROBOTS = ("reference", "building")


def _model(name: str, model: str, g: RobotGeometry | None = None) -> mujoco.MjModel:
    ns = resolve_stairs(name)
    g = g if g is not None else ns.robot()
    xml = (build_mjcf(g, ns.stairs) if model == "planar"
           else build_mjcf3d(g, ns.stairs, ns.stairs))
    return mujoco.MjModel.from_xml_string(xml)


def _poses(m: mujoco.MjModel, n: int, seed: int = 1) -> np.ndarray:
    """``n`` random poses lifted 1 m clear of the stairs: every hinge at a random angle
    (rockers and bogie within +-0.6 rad, the wheels anywhere), the chassis pitched and
    rolled."""
    rng = np.random.default_rng(seed)
    q = np.tile(m.qpos0, (n, 1))
    for j in range(m.njnt):
        name = m.joint(j).name
        a = int(m.jnt_qposadr[j])
        if name == "z":
            q[:, a] += 1.0
        elif name == "x":
            q[:, a] += rng.uniform(-0.5, 0.5, n)
        elif name.startswith("w"):
            q[:, a] = rng.uniform(-math.pi, math.pi, n)
        else:
            q[:, a] = rng.uniform(-0.6, 0.6, n)
    return q


@pytest.mark.parametrize("model", ["planar", "3d"])
@pytest.mark.parametrize("name", ROBOTS)
def test_every_body_holds_its_joints_and_centre_of_mass(name: str, model: str) -> None:
    m = _model(name, model)
    rep = mjcheck.check(m, np.vstack([m.qpos0, _poses(m, 40)]))
    assert rep.passed, rep.problems[:5]
    assert rep.worst_outside <= mjcheck.INSIDE_TOL
    assert rep.worst_penetration == 0.0  # lifted clear
    # what was checked: the chassis holds the rear axle, both pivots and its own joints
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    labels = [lab for lab, _ in mjcheck.held_points(m, d, m.body("chassis").id)]
    assert {"joint pitch", "centre of mass"} <= set(labels)
    assert any("w3" in lab for lab in labels) and any("rocker_a" in lab for lab in labels)
    assert any("pivot_B" in lab for lab in labels)
    bogie = "bogie" if model == "planar" else "bogie_L"
    labels = [lab for lab, _ in mjcheck.held_points(m, d, m.body(bogie).id)]
    assert any("(of w2)" in lab for lab in labels) and any("(of w1)" in lab for lab in labels)
    assert any("pin_D" in lab for lab in labels) and "centre of mass" in labels


def _without_geom(xml: str, name: str) -> str:
    out, n = re.subn(rf'<geom name="{name}" [^>]*/>', "", xml)
    assert n == 1, name
    return out


@pytest.mark.parametrize(("geom", "what"), [
    ("bogie_arm2", "joint w2 (of w2)"),  # the arm to the middle axle
    ("bogie_arm1", "joint w1 (of w1)"),  # the arm to the front axle
    ("rocker_a", "body rocker_a carries joint rocker_a but has no geometry"),
])
def test_the_checker_finds_a_joint_outside_its_bodys_colliders(geom: str, what: str) -> None:
    ns = resolve_stairs("building")
    m = mujoco.MjModel.from_xml_string(_without_geom(build_mjcf(ns.robot(), ns.stairs), geom))
    rep = mjcheck.check(m, m.qpos0[None, :])
    assert not rep.passed
    assert any(what in p for p in rep.problems), rep.problems


def test_the_checker_finds_a_centre_of_mass_outside_and_a_part_in_the_stairs() -> None:
    ns = resolve_stairs("building")
    # the building robot with its chassis underside 5 mm above the bogie arms' lowest point
    g0 = ns.robot()
    g = replace(g0, ground_clearance=g0.r - g0.link_radius + 0.005)
    xml = build_mjcf(g, ns.stairs)
    cx, cz = g.chassis_com
    moved = xml.replace(f'<inertial pos="{cx:.9g} 0 {cz:.9g}"',
                        f'<inertial pos="{cx:.9g} 0 {g.chassis_top + 0.05:.9g}"')
    assert moved != xml
    m = mujoco.MjModel.from_xml_string(moved)
    rep = mjcheck.check(m, m.qpos0[None, :])
    assert any("chassis: centre of mass" in p for p in rep.problems), rep.problems
    # the robot sunk into the floor: the lowest parts are the bogie arms' ends round the
    # axles (r - link_radius above the floor), then the chassis's underside (ground_clearance,
    # 5 mm higher); 7 mm into the floor the arms, 2 mm the chassis
    m = mujoco.MjModel.from_xml_string(xml)
    assert g.r - g.link_radius + 0.005 == pytest.approx(g.ground_clearance)
    q = m.qpos0.copy()
    q[m.jnt_qposadr[m.joint("z").id]] -= g.r - g.link_radius + 0.007
    rep = mjcheck.check(m, q[None, :])
    assert rep.worst_penetration == pytest.approx(0.007, abs=3e-4)
    assert "bogie_arm" in rep.worst_pair and "floor" in rep.worst_pair
    inside = [p for p in rep.problems if "inside floor" in p]
    assert len(inside) == 2 and all("bogie_arm" in p for p in inside), rep.problems
    assert mjcheck.check(m, q[None, :], depth=0.008).passed
    rep = mjcheck.check(m, q[None, :], depth=0.0015)
    assert any("collider chassis is 2.0" in p for p in rep.problems), rep.problems


@pytest.mark.parametrize("model", ["planar", "3d"])
def test_robot_parts_collide_with_the_stairs_only_with_the_files_friction(model: str) -> None:
    g = replace(resolve_stairs("building").robot(), body_mu=0.37)
    m = _model("building", model, g)
    robot = [i for i in range(m.ngeom) if m.geom_bodyid[i] != 0]
    stairs = [i for i in range(m.ngeom) if m.geom_bodyid[i] == 0]

    def collide(a: int, b: int) -> bool:
        return bool(m.geom_contype[a] & m.geom_conaffinity[b]
                    or m.geom_contype[b] & m.geom_conaffinity[a])

    coll = [i for i in robot if m.geom_contype[i] or m.geom_conaffinity[i]]
    assert len(coll) <= 12 if model == "planar" else len(coll) <= 20  # few, simple
    assert {int(m.geom_type[i]) for i in coll} <= {int(mujoco.mjtGeom.mjGEOM_BOX),
                                                   int(mujoco.mjtGeom.mjGEOM_CAPSULE)}
    for a in robot:
        for b in robot:
            assert not collide(a, b)  # never each other, nor the wheels anything
    wheels = [i for i in robot if m.body(int(m.geom_bodyid[i])).name.startswith("w")]
    assert wheels and not any(collide(w, s) for w in wheels for s in stairs)
    assert all(collide(a, s) for a in coll for s in stairs)
    for a in coll:  # the file's material wins the contact's friction
        assert m.geom_friction[a][0] == pytest.approx(0.37)
        assert all(m.geom_priority[a] > m.geom_priority[s] for s in stairs)


def test_the_chassis_is_a_box_from_the_files_ground_clearance() -> None:
    ns = resolve_stairs("reference")
    g = ns.robot()
    for gc in (0.03, 0.05):
        m = _model("reference", "planar", replace(g, ground_clearance=gc))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        box = m.geom("chassis").id
        assert m.geom_type[box] == mujoco.mjtGeom.mjGEOM_BOX
        underside = d.geom_xpos[box][2] - m.geom_size[box][2]
        axle = d.xpos[m.body("chassis").id][2]  # the rear axle, r above the floor (z = 0)
        assert underside - (axle - g.r) == pytest.approx(gc, abs=1e-9)
    # raised above the axle the box no longer holds it: a bracket joins the axle to it
    m = _model("reference", "planar", replace(g, ground_clearance=0.075))
    assert m.geom("chassis_w3").type == mujoco.mjtGeom.mjGEOM_CAPSULE
    assert mjcheck.check(m, m.qpos0[None, :]).passed
    m = _model("reference", "3d", replace(g, ground_clearance=0.075))
    assert m.geom("chassis_axle").type == mujoco.mjtGeom.mjGEOM_CAPSULE
    assert mjcheck.check(m, m.qpos0[None, :]).passed


def test_a_centre_of_mass_outside_the_chassis_body_is_refused(tmp_path: Path) -> None:
    g = load_robot(DATA / "robot.toml")
    with pytest.raises(GeometryError, match=r"chassis_com: .* outside the chassis body"):
        replace(g, ground_clearance=0.1)  # underside above the centre of mass
    text = (DATA / "robot.toml").read_text()
    p = tmp_path / "r.toml"
    p.write_text(re.sub(r"chassis_x = .*\n", 'chassis_outline = [[0, 0], [0.5, 0.1]]\n', text))
    with pytest.raises(GeometryError, match="chassis_outline: no longer read"):
        load_robot(p)
