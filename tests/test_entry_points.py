"""The library entry points of the processes (issue 25, item 3): the daemon
(``stickslip_fw.runtime.entry``), the emulator (``stickslip_sim.emulate``) and the logger
(``stickslip_fw.buslog.record.logger_main``) that the harnesses start as
``python -m MODULE OPTIONS_JSON`` and that ``stickslip run`` / ``emulate`` / ``log`` call."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import uuid
from pathlib import Path
from typing import Any

import pytest
from stickslip_fw.runtime.entry import daemon_main
from stickslip_sim.emulate import prepare_emulator, run_emulator


def _child(module: str, opts: Any, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", module, json.dumps(opts)], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


@pytest.mark.parametrize(("module", "opts", "says"), [
    ("stickslip_fw.runtime", {"config": "missing.toml"}, "missing.toml"),
    ("stickslip_fw.runtime", {"durations": 1}, "durations"),
    ("stickslip_fw.runtime", {"no_rt": True, "require_rt": True}, "exclude each other"),
    ("stickslip_fw.runtime", [1, 2], "JSON object"),
    ("stickslip_sim.emulate", {"plant": "nonsense"}, "nonsense"),
    ("stickslip_sim.emulate", {"plant": "wheel", "until_finish": True}, "with a body"),
    ("stickslip_fw.buslog", {"file": "bus.nosuchformat"}, "nosuchformat"),
])
def test_a_refused_child_says_why_in_one_line(tmp_path: Path, module: str, opts: Any,
                                               says: str) -> None:
    r = _child(module, opts, tmp_path)
    assert r.returncode == 1, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ") and says in lines[0], r.stderr
    assert r.stdout == "" and list(tmp_path.iterdir()) == []  # nothing written


def test_a_child_takes_one_json_argument(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "stickslip_fw.runtime", "{}", "{}"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "one JSON object" in r.stderr


class _Catch:
    """Stands in for EarlySignals: keeps the emulator so the test can stop it."""

    target: Any = None

    def forward_to(self, target: Any) -> None:
        self.target = target


def test_the_daemon_entry_against_the_emulator_entry(tmp_path: Path) -> None:
    """daemon_main (main thread, its bus from the config) against run_emulator (a thread)
    on one in-process virtual channel: the daemon's summary, also in its stats file, with
    every deadline a tick or a counted skip; the emulator took the daemon's commands (the two
    share the GIL, so how many of the last ones it read before its stop is the host's
    timing, not judged here: tests/test_emulate_rt.py judges the loop)."""
    from stickslip_fw.config import load_config
    from stickslip_fw.runtime.entry import open_bus_of

    cfgp = tmp_path / "robot.toml"
    cfgp.write_text(f'[bus]\ninterface = "virtual"\nchannel = "entry-{uuid.uuid4().hex}"\n'
                    "[rt]\npriority = 0\ncpus = []\nmlockall = false\ngc_freeze = false\n")
    cfg = load_config(cfgp)
    setup = prepare_emulator(cfg, plant="wheel")
    ebus = open_bus_of(cfg)
    catch = _Catch()
    out: dict[str, Any] = {}
    th = threading.Thread(target=lambda: out.update(run_emulator(
        setup, ebus, early=catch)))  # type: ignore[arg-type]
    th.start()
    try:
        while catch.target is None and th.is_alive():
            th.join(0.01)
        stats = tmp_path / "run.json"
        s = daemon_main(config=str(cfgp), duration=0.5, no_rt=True, stats_json=str(stats))
    finally:
        if catch.target is not None:
            catch.target.request_stop("test")
        th.join(5)
        ebus.shutdown()
    assert json.loads(stats.read_text()) == s
    assert s["ticks"] + s["skipped"] == 50 and s["ticks"] > 0
    assert 0 < out["commands_taken"] <= 6 * s["ticks"] + 12  # + the two shutdown rounds
    assert out["syncs_answered"] > 0
