"""docs/api.md runs, and the packages export their public names."""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
API = ROOT / "docs" / "api.md"
PACKAGES = ("stickslip_fw", "stickslip_fw.core", "stickslip_fw.wire", "stickslip_fw.node",
            "stickslip_fw.profiles", "stickslip_fw.runtime", "stickslip_sim")


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", API.read_text(), flags=re.S)


def test_api_doc_examples_run() -> None:
    blocks = _blocks()
    assert len(blocks) >= 2
    code = "\n\n".join(blocks)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=300, env={**os.environ, "MPLBACKEND": "Agg"})
    assert r.returncode == 0, r.stderr
    assert "traction:" in r.stdout and "lockstep: 50 trace rows" in r.stdout
    assert "no divergence" in r.stdout


@pytest.mark.parametrize("pkg", PACKAGES)
def test_packages_export_their_public_names(pkg: str) -> None:
    mod = importlib.import_module(pkg)
    names = getattr(mod, "__all__", None)
    assert names, f"{pkg} has no __all__"
    for n in names:
        assert getattr(mod, n) is not None, (pkg, n)
    text = API.read_text()
    for n in ("TractionController", "ControllerNode", "Codec", "run_wheel", "WheelScenario"):
        assert f"`{n}`" in text


def test_core_package_stays_pure() -> None:
    code = ("import sys, stickslip_fw.core as c\n"
            "[getattr(c, n) for n in c.__all__]\n"
            "assert 'can' not in sys.modules and 'stickslip_sim' not in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
