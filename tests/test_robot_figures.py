"""Robot figures: the pose against the plant, snapshots / animation / climb / Fig. 11 files of
the right format from one short stairs run, and ``stickslip plot`` on a stairs trace."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import click
import mujoco
import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image
from stickslip_cli import cmd_log
from stickslip_cli.common import Ctx
from stickslip_fw.runtime.trace import write_trace
from stickslip_sim.figures import robot as rf
from stickslip_sim.stairs.design import kinematic_incompatibility
from stickslip_sim.stairs.drawing import outline
from stickslip_sim.stairs.geometry import default_robot, default_stairs
from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

PNG = b"\x89PNG"
PDF = b"%PDF"


@pytest.fixture(scope="module")
def run() -> Any:
    return run_stairs("traction", StairsScenario(max_time=3))


@pytest.fixture(scope="module")
def trace(run: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("stairs") / "stairs.csv"
    write_trace(p, run.columns, run.rows)
    return p


def _magic(p: Path, m: bytes) -> None:
    assert p.stat().st_size > 2000
    assert p.read_bytes()[: len(m)] == m


# ------------------------------------------------------------------------------ pose


def test_pose_matches_plant() -> None:
    scn = StairsScenario()
    plant = scn.plant()
    g = scn.geometry
    worst = worst_part = 0.0
    seen_pitch = seen_link = 0.0
    every = round(0.05 / plant.dt)
    for k in range(round(1.5 / plant.dt)):  # 1.5 s at 1.2 Nm: the front wheel on the first riser
        plant.step({n: 1.2 for n in plant.nodes})
        if k % every == 0:
            x, z, pitch = plant.body()
            lk = plant.linkage_angle()
            pose = rf.robot_pose(g, x, z, pitch, lk)
            for name, q in zip(("w1", "w2", "w3"), plant.wheel_positions(), strict=True):
                worst = max(worst, math.dist(pose["wheels"][name], q))
            # the drawn colliders are the plant's own, where the plant has them
            m, d = plant.model, plant.data
            mujoco.mj_kinematics(m, d)
            for _body, name, poly in pose["colliders"]:
                gid = m.geom(name).id
                ref = outline(m, d, gid)
                worst_part = max(worst_part, float(np.abs(poly - ref).max()))
            seen_pitch = max(seen_pitch, abs(pitch))
            seen_link = max(seen_link, abs(lk))
    assert worst < 1e-3 and worst_part < 1e-3
    assert seen_pitch > 0.05 and seen_link > 0.02  # the test exercised pitch and linkage
    # rear axle = chassis origin; rocker/bogie polylines share their pins
    pose = rf.robot_pose(g, 1.0, 0.5, 0.3, 0.1)
    assert pose["wheels"]["w3"] == pytest.approx((1.0, 0.5))
    assert pose["rocker_a"][1] == pose["bogie"][0] and pose["rocker_b"][1] == pose["bogie"][1]
    assert math.dist(*pose["rocker_a"]) == pytest.approx(g.rocker_a)
    assert math.dist(*pose["bogie"]) == pytest.approx(g.coupler)
    assert pose["r"] == g.r
    names = [name for _b, name, _p in pose["colliders"]]
    assert {"chassis", "rocker_a", "bogie_arm2", "bogie", "bogie_arm1"} <= set(names)
    box = next(poly for _b, name, poly in pose["colliders"] if name == "chassis")
    x0, x1, z0, z1 = g.chassis_box  # the box, pitched about the rear axle
    c, s_ = math.cos(0.3), math.sin(0.3)
    corners = {(round(1.0 + c * x - s_ * z, 9), round(0.5 + s_ * x + c * z, 9))
               for x in (x0, x1) for z in (z0, z1)}
    assert {(round(float(a), 9), round(float(b), 9)) for a, b in box} == corners


# ------------------------------------------------------------------------------ files


@pytest.mark.parametrize("sfx,magic", [(".png", PNG), (".pdf", PDF), (".svg", b"<?xml")])
def test_snapshots(run: Any, tmp_path: Path, sfx: str, magic: bytes) -> None:
    p = tmp_path / f"snap{sfx}"
    ts = rf.snapshots(run.columns, run.rows, default_robot(), default_stairs(), p, n=6)
    _magic(p, magic)
    assert len(ts) == 6 and ts[0] == 0.0 and ts[-1] == pytest.approx(run.rows[-1][0])
    assert ts == sorted(ts)


def test_animate_gif(run: Any, tmp_path: Path) -> None:
    p = tmp_path / "a.gif"
    n = rf.animate(run.columns, run.rows, default_robot(), default_stairs(), p, fps=10,
                   speed=2.0)
    t_end = run.rows[-1][0]
    assert n == math.floor(t_end / 0.2 + 1e-9) + 1  # sub-sampled to 10 fps at 2x
    with Image.open(p) as im:
        assert im.format == "GIF" and im.n_frames == n


def test_animate_refusals(run: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib import animation

    monkeypatch.setattr(animation.FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    with pytest.raises(rf.FigureError, match="MP4 needs ffmpeg"):
        rf.animate(run.columns, run.rows, default_robot(), default_stairs(),
                   tmp_path / "a.mp4")
    with pytest.raises(rf.FigureError, match=r"name it \.gif or \.mp4"):
        rf.animate(run.columns, run.rows, default_robot(), default_stairs(),
                   tmp_path / "a.avi")
    with pytest.raises(rf.FigureError, match="lacks columns"):
        rf.animate(run.columns[:-1], [r[:-1] for r in run.rows], default_robot(),
                   default_stairs(), tmp_path / "a.gif")
    assert list(tmp_path.iterdir()) == []


def test_plot_climb(run: Any, tmp_path: Path) -> None:
    p = tmp_path / "climb.pdf"
    panels = rf.plot_climb(run.columns, run.rows, p, title="traction")
    _magic(p, PDF)
    assert "state" in panels and {"traction1", "traction2", "traction3"} <= set(panels)
    assert {"torque", "omega", "alpha_hat", "slip_velocity", "normal_force", "body_z",
            "body_pitch"} <= set(panels)
    # every wheel PID (velocity layout): no state panel
    si = run.columns.index("state")
    pid_rows = [(*r[:si], 0, *r[si + 1:]) for r in run.rows]
    panels = rf.plot_climb(run.columns, pid_rows, tmp_path / "pid.png")
    assert "state" not in panels
    _magic(tmp_path / "pid.png", PNG)
    with pytest.raises(rf.FigureError, match="name it"):
        rf.plot_climb(run.columns, run.rows, tmp_path / "c.jpg")
    wi = run.columns.index("wheel")
    other = [(*r[:wi], 4, *r[wi + 1:]) for r in run.rows]  # only the other side's node
    with pytest.raises(rf.FigureError, match="planar wheels 1, 2, 3"):
        rf.plot_climb(run.columns, other, tmp_path / "c.png")


def test_plot_fig11(tmp_path: Path) -> None:
    inc = kinematic_incompatibility(default_robot(), default_stairs(), max_time=3)
    p = tmp_path / "fig11.png"
    wins = rf.plot_fig11(inc, p)
    _magic(p, PNG)
    assert any(inc.singular) and wins >= 1
    with Image.open(p) as im:
        assert im.size[0] > 600


# ------------------------------------------------------------------------------ CLI


@click.group()
@click.pass_context
def root(ctx: click.Context) -> None:
    ctx.obj = Ctx()


root.add_command(cmd_log.plot)


def _run(*args: object) -> Any:
    return CliRunner().invoke(root, [str(a) for a in args])


def test_cli_robot_trace(trace: Path, tmp_path: Path) -> None:
    r = _run("plot", trace, "--out", tmp_path / "c.svg", "--snapshots", tmp_path / "s.pdf",
             "--animate", tmp_path / "a.gif", "--t1", "0.5")
    assert r.exit_code == 0, r.output
    _magic(tmp_path / "c.svg", b"<?xml")
    _magic(tmp_path / "s.pdf", PDF)
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == 11  # 0..0.5 s at 20 fps
    assert "6 snapshots" in r.output and "11 frames" in r.output
    # only --snapshots: no climb plot by default
    r = _run("plot", trace, "--snapshots", tmp_path / "only.png")
    assert r.exit_code == 0, r.output
    assert not trace.with_suffix(".png").exists()
    # default --out: the climb panels next to the trace
    r = _run("plot", trace, "--geometry", _data("robot.toml"), "--stairs", _data("stairs.toml"))
    assert r.exit_code == 0, r.output
    _magic(trace.with_suffix(".png"), PNG)
    trace.with_suffix(".png").unlink()


def _data(name: str) -> Path:
    from stickslip_sim.stairs import geometry

    return geometry.DATA / name


def test_cli_robot_errors(trace: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nr = -1\n")
    cases = [
        (["--animate", tmp_path / "a.avi"], 2, "name it .gif, .mp4"),
        (["--snapshots", tmp_path / "s.jpg"], 2, "name it .png, .svg, .pdf"),
        (["--out", tmp_path / "c.jpg"], 2, "name it .png, .svg, .pdf"),
        (["--geometry", bad, "--snapshots", tmp_path / "s.png"], 1, "r: must be > 0"),
        (["--t0", "50", "--snapshots", tmp_path / "s.png"], 1, "no samples"),
        (["--wheels", "9", "--out", tmp_path / "c.png"], 1, "no samples"),
    ]
    for args, code, msg in cases:
        r = _run("plot", trace, *args)
        assert r.exit_code == code, (args, r.output)
        assert msg in r.output, (args, r.output)
        lines = r.output.strip().splitlines()
        assert lines[-1].startswith("Error:") and "Traceback" not in r.output, r.output
        assert sum(ln.startswith("Error:") for ln in lines) == 1, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_cli_single_wheel_trace_refuses_robot_options(tmp_path: Path) -> None:
    tr = tmp_path / "w.csv"
    write_trace(tr, ("t", "wheel", "omega", "alpha_hat", "state", "torque"),
                [(0.01 * k, 2, 0.1 * k, 1.0, 3, 0.5) for k in range(20)])
    r = _run("plot", tr)
    assert r.exit_code == 0, r.output
    _magic(tmp_path / "w.png", PNG)
    r = _run("plot", tr, "--snapshots", tmp_path / "s.png")
    assert r.exit_code == 2 and "needs a stairs trace" in r.output
