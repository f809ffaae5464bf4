"""The robot's install: `pip install stickslip` without the `sim` extra (issue 25, item 1).

In a fresh venv (python -m venv, a real `pip install <checkout>`, no extras): no MuJoCo there,
`stickslip --help` works, a simulation command says in one line to install `stickslip[sim]`,
and `stickslip run` against `stickslip emulate --plant wheel` (the numpy plant) runs and stops
cleanly over udp_multicast in a private network namespace. Marked hil: the install takes a
minute or more.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from stickslip_fw.runtime.netns import can_make_netns, enter_private_netns_cmd
from stickslip_sim.harness.launch import UDP_CHANNEL

ROOT = Path(__file__).resolve().parents[1]
HINT = "pip install 'stickslip[sim]'"

pytestmark = pytest.mark.hil


@pytest.fixture(scope="module")
def base_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bin/ of a fresh venv with the checkout installed without extras."""
    tmp = tmp_path_factory.mktemp("lean")
    src = tmp / "src"  # a copy: an in-tree build would leave build/ and egg-info behind
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".venv*", ".git", "__pycache__", "build", "*.egg-info", "demo-out", ".pytest_cache",
        ".mypy_cache", ".ruff_cache"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    r = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet",
                        str(src)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return venv / "bin"


def test_no_simulation_packages_in_the_base(base_venv: Path) -> None:
    for mod in ("mujoco", "matplotlib", "scipy", "cma"):
        r = subprocess.run([str(base_venv / "python"), "-c", f"import {mod}"],
                           capture_output=True, text=True)
        assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr, mod


def test_help_and_the_install_hint(base_venv: Path, tmp_path: Path) -> None:
    exe = str(base_venv / "stickslip")
    r = subprocess.run([exe, "--help"], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0 and "run" in r.stdout and "emulate" in r.stdout, r.stderr
    for argv in (["sim", "stairs"], ["compare", "stairs"], ["sim", "fig7"],
                 ["demo", "--out", "d"]):
        r = subprocess.run([exe, *argv], capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == 1, (argv, r.stdout, r.stderr)
        assert "Traceback" not in r.stderr, (argv, r.stderr)
        errors = [ln for ln in r.stderr.splitlines() if ln.startswith("Error")]
        assert len(errors) == 1 and HINT in errors[0], (argv, r.stderr)
        assert r.stderr.rstrip().splitlines()[-1] == errors[0]
    assert list(tmp_path.iterdir()) == []  # nothing half-written (demo refused before --out)


def test_daemon_against_the_wheel_emulator(base_venv: Path, tmp_path: Path) -> None:
    if not can_make_netns():
        pytest.skip("no private network namespace possible (not root, no user namespaces)")
    exe = str(base_venv / "stickslip")
    bus = f"-i udp_multicast -c {UDP_CHANNEL}"
    script = (f"{exe} emulate --plant wheel {bus} --duration 5 > {tmp_path}/emu.json "
              f"2> {tmp_path}/emu.err & "
              f"sleep 1; {exe} run {bus} --duration 2 > {tmp_path}/run.json "
              f"2> {tmp_path}/run.err; rc=$?; wait $!; erc=$?; echo $rc $erc")
    r = subprocess.run(enter_private_netns_cmd(["sh", "-c", script]), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    run_rc, emu_rc = r.stdout.split()
    assert run_rc == "0", (tmp_path / "run.err").read_text()[-2000:]
    assert emu_rc == "0", (tmp_path / "emu.err").read_text()[-2000:]
    s = json.loads((tmp_path / "run.json").read_text())
    assert s["ticks"] == 200 and s["stop_reason"] == "duration"  # 2 s at [loop] period 10 ms
    assert s["profile"] == "native" and s["problems"] == []
    assert s["send_errors"] == 0 and s["recv_errors"] == 0
    assert s["shutdown"]["disabled_confirmed"] == [1, 2, 3, 4, 5, 6]
    # the drives answered: a wheel stale every tick would mean the emulator was not there
    assert sum(s["stale_ticks"].values()) < 6 * s["ticks"] // 2
    emu = json.loads((tmp_path / "emu.json").read_text())
    assert "bus" in emu
