"""The model as run, for anyone to check (issue 22, item 2): ``sim stairs --mjcf --qpos``
writes the MJCF the plant ran and the trajectory, one qpos row per tick; the checker
(``python -m stickslip_sim.stairs.mjcheck``), knowing only MuJoCo, finds every part solid
and nothing sunk into the stairs, for today's robot on the reference stairs (planar and 3-D)
and the building robot on its flight."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_sim.stairs import mjcheck
from stickslip_sim.stairs.catalog import resolve_stairs
from stickslip_sim.stairs.contact import PLANT_DT
from stickslip_sim.stairs.mjcf import build_mjcf, build_mjcf3d


def _run(*args: object) -> Any:
    return CliRunner().invoke(cli, [str(a) for a in args])


def _summary(r: Any) -> dict[str, Any]:
    assert r.exit_code == 0, r.output
    out: dict[str, Any] = json.loads(r.output[r.output.index("{"):])
    return out


@pytest.mark.parametrize(("stairs", "model"), [("reference", "planar"), ("reference", "3d"),
                                               ("building", "planar")])
def test_sim_stairs_writes_the_model_as_run_and_its_trajectory(
        tmp_path: Path, stairs: str, model: str) -> None:
    xml, q, trace = tmp_path / "M.xml", tmp_path / "Q.npy", tmp_path / "t.csv"
    d = _summary(_run("sim", "stairs", "--stairs", stairs, "--controller", "velocity",
                      "--model", model, "--mjcf", xml, "--qpos", q, "--out", trace, "--json"))
    ns = resolve_stairs(stairs)
    want = (build_mjcf(ns.robot(), ns.stairs, PLANT_DT) if model == "planar"
            else build_mjcf3d(ns.robot(), ns.stairs, ns.stairs, PLANT_DT))
    assert xml.read_text() == want  # exactly the model simulated
    m = mujoco.MjModel.from_xml_path(str(xml))
    traj = np.load(q, allow_pickle=False)
    assert traj.shape == (d["ticks"], m.nq)
    # one row per tick, in the model's qpos order, at the tick's end: the chassis x joint
    # (the chassis starts at x = 0) is the next tick's trace body_x, which MuJoCo's body
    # position gives as of one plant step (1 ms) before (xpos lags qpos by the last step)
    with trace.open() as f:
        rows = list(csv.DictReader(f))
    body_x = np.array([float(r["body_x"]) for r in rows if r["wheel"] == "1"])
    assert len(body_x) == len(traj)
    xa = m.jnt_qposadr[m.joint("x").id]
    lag = np.abs(traj[:-1, xa] - body_x[1:])
    assert lag.max() < 5e-4  # 1 ms at < 0.5 m/s
    assert lag.mean() < 0.5 * np.abs(traj[:-1, xa] - body_x[:-1]).mean()
    # the checker, on the files alone
    rep = mjcheck.check(m, traj)
    assert rep.passed, rep.problems[:5]
    assert rep.rows == d["ticks"]
    assert d["outcome"] == "top"  # the building flight: the solid re-design (issue 22)
    if stairs == "building":
        # its bogie touches the nosings on the way up without sinking in
        assert 0.0 < rep.worst_penetration < mjcheck.PENETRATION


def test_outputs_are_not_overwritten_without_force(tmp_path: Path) -> None:
    xml, q = tmp_path / "M.xml", tmp_path / "Q.npy"
    xml.write_text("mine")
    args = ["sim", "stairs", "--max-time", "0.5", "--mjcf", xml, "--qpos", q]
    r = _run(*args)
    assert r.exit_code != 0
    assert "M.xml exists; refusing to overwrite it (use --force)" in r.output.strip()
    assert xml.read_text() == "mine" and not q.exists()  # nothing written, nothing run
    r = _run(*args, "--force")
    assert r.exit_code == 0, r.output
    assert xml.read_text().startswith('<mujoco model="stickslip-robot">')
    assert np.load(q).shape == (50, mujoco.MjModel.from_xml_path(str(xml)).nq)
    r = _run("sim", "stairs", "--max-time", "0.5", "--mjcf", xml, "--qpos", xml, "--force")
    assert r.exit_code != 0 and "same file" in r.output


def test_the_checker_runs_as_a_module_on_the_files(tmp_path: Path) -> None:
    xml, q = tmp_path / "M.xml", tmp_path / "Q.npy"
    assert _run("sim", "stairs", "--max-time", "0.3", "--mjcf", xml, "--qpos", q).exit_code == 0
    mod = [sys.executable, "-m", "stickslip_sim.stairs.mjcheck"]
    p = subprocess.run([*mod, str(xml), str(q)], capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["passed"] and out["rows"] == 30
    # a trajectory that sinks the robot 20 mm: exit 1, the problem named
    traj = np.load(q)
    traj[:, 1] -= 0.07  # joint z: the arms' ends 25 mm into the floor
    bad = tmp_path / "bad.npy"
    np.save(bad, traj)
    p = subprocess.run([*mod, str(xml), str(bad)], capture_output=True, text=True, check=False)
    assert p.returncode == 1 and "inside floor" in p.stdout
    # bad input: one line, exit 2
    np.save(bad, traj[:, :3])
    p = subprocess.run([*mod, str(xml), str(bad)], capture_output=True, text=True, check=False)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "qpos: must be rows x 8" in p.stderr
