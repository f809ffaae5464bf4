"""Nothing lost: bad input gives a clear error and loses nothing.

Each test feeds the input the issue measured on main (a full disk under an output, SIGHUP,
1e308 durations, /dev/zero and a FIFO as inputs, J = 1e-300, a file of zeros, ...). A full
disk is a real one where root can mount a 4 KiB tmpfs in a private mount namespace (as
``tests/test_reliability.py::test_6_real_enospc_on_a_full_tmpfs``); elsewhere the same path
is taken through an injected writer that raises ENOSPC.
"""

from __future__ import annotations

import errno
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.files import AtomicFile, OutputFileError

ROOT = Path(__file__).resolve().parents[1]
STICKSLIP = [sys.executable, "-c", "from stickslip_cli.main import cli; cli()"]

needs_tmpfs = pytest.mark.skipif(
    os.geteuid() != 0 or not shutil.which("unshare"),
    reason="needs root to mount a tiny tmpfs in a private mount namespace")


def _full_disk(limit: int) -> Any:
    """An ``os.write`` that fills the disk after ``limit`` bytes (short write, then ENOSPC)."""
    state = {"n": 0}

    def write(fd: int, data: Any) -> int:
        room = limit - state["n"]
        if room <= 0:
            raise OSError(errno.ENOSPC, "No space left on device (injected)")
        n = os.write(fd, data[:room])
        state["n"] += n
        return n

    return write


def _in_tiny_tmpfs(tmp_path: Path, argv: list[str], *, size: str = "4k", fill: int = 0,
                   timeout: float = 60) -> tuple[subprocess.CompletedProcess[str], Path]:
    """Run ``argv`` (MNT in it is the mount point) with a ``size`` tmpfs at MNT, ``fill``
    bytes of it taken by a file ``fill`` first; returns the result and a copy of what the
    tmpfs held afterwards (hidden files too)."""
    mnt, after = tmp_path / "mnt", tmp_path / "after"
    mnt.mkdir()
    after.mkdir()
    cmd = shlex.join(a.replace("MNT", str(mnt)) for a in argv)
    pre = f"head -c {fill} /dev/zero > {mnt}/fill; " if fill else ""
    script = (f"mount -t tmpfs -o size={size} tmpfs {mnt} || exit 99; {pre}{cmd}; rc=$?; "
              f"cp -a {mnt}/. {after}/; exit $rc")
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True,
                       timeout=timeout, cwd=tmp_path)
    assert r.returncode != 99, r.stderr
    return r, after


def _errors(stderr: str) -> list[str]:
    """The error lines of a CLI run (not the daemon's log warnings)."""
    return [ln for ln in stderr.splitlines() if ln.startswith("Error")]


# ------------------------------------------------------------------ the one atomic writer


def test_writer_keeps_the_whole_records_that_landed_and_leaves_no_temporary(
        tmp_path: Path) -> None:
    out = tmp_path / "trace.csv"
    f = AtomicFile(out, partial=True, buffering=64)
    f.raw_write = _full_disk(100)
    f.write("t,wheel\n", 0)
    with pytest.raises(OutputFileError, match="No space left"):
        for i in range(100):
            f.write(f"{i},1\n{i},2\n", 2)  # one record: two rows
    with pytest.raises(OutputFileError):
        f.write("more\n")  # after a failure every write says so
    f.commit()
    text = out.read_text()
    assert text.endswith("\n") and len(text) <= 100
    rows = text.splitlines()[1:]
    assert len(rows) == f.records and f.records % 2 == 0 and f.records > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace.csv"]


def test_writer_without_partial_writes_nothing_on_a_full_disk(tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    f = AtomicFile(out)
    f.raw_write = _full_disk(10)
    f.write("x" * 100)
    with pytest.raises(OutputFileError, match="nothing was written") as ei:
        f.commit()
    assert "\n" not in str(ei.value) and "Errno" not in str(ei.value)
    assert list(tmp_path.iterdir()) == []


def test_no_hand_made_atomic_writes_are_left() -> None:
    """Every output goes through stickslip_fw.runtime.files (one writer)."""
    bad = []
    for pkg in ("firmware", "sim_wheel", "tools"):
        for p in (ROOT / pkg).rglob("*.py"):
            if p.name == "files.py":
                continue
            text = p.read_text()
            for needle in ("os.replace(", ".replace(path)", "tempfile.mkstemp",
                           "NamedTemporaryFile", "tmp_name(", ".tmp{"):
                if needle in text and "fast.py" not in p.name:  # fast.py: a build artefact
                    bad.append(f"{p.relative_to(ROOT)}: {needle}")
    assert bad == []


@needs_tmpfs
def test_full_disk_under_the_daemon_trace_keeps_the_rows_and_the_summary_counts_them(
        tmp_path: Path) -> None:
    # 0.6 s at 2 ms = 300 ticks x 6 rows (~25 KB; 4 KiB are 50 ticks, so it fills even if
    # most deadlines were skipped) into a 4 KiB tmpfs; the summary elsewhere
    stats = tmp_path / "stats.json"
    cfg = tmp_path / "fast.toml"
    cfg.write_text("[loop]\nperiod = 0.002\ncollect_deadline = 0.001\n")
    r, after = _in_tiny_tmpfs(tmp_path, [*STICKSLIP, "run", "--config", str(cfg), "-i",
                                         "virtual", "-c", "nl-trace", "--duration", "0.6",
                                         "--no-rt", "--trace", "MNT/trace.csv",
                                         "--stats-json", str(stats)])
    assert r.returncode == 1, r.stderr[-2000:]
    errs = _errors(r.stderr)
    assert len(errs) == 1 and "incomplete" in errs[0] and "rows" in errs[0], errs
    assert sorted(p.name for p in after.iterdir()) == ["trace.csv"]  # no .tmp left
    lines = (after / "trace.csv").read_text().splitlines()
    s = json.loads(stats.read_text())
    assert s["trace_complete"] is False and s["trace_errors"] >= 1
    assert s["trace_rows"] == len(lines) - 1 > 0  # what the summary says landed, landed
    assert lines[0].startswith("t,wheel") and len(lines[-1].split(",")) == 6


@needs_tmpfs
@pytest.mark.parametrize(("cmd", "key"), [(["run", "--no-rt"], "ticks"),
                                          (["emulate"], "syncs_answered")])
def test_stats_json_on_a_full_disk_prints_the_summary_and_leaves_nothing(
        tmp_path: Path, cmd: list[str], key: str) -> None:
    r, after = _in_tiny_tmpfs(tmp_path, [*STICKSLIP, *cmd, "-i", "virtual", "-c", "nl-stats",
                                         "--duration", "0.05", "--stats-json", "MNT/s.json"],
                              fill=4096)
    assert r.returncode == 1, r.stderr[-2000:]
    errs = _errors(r.stderr)
    assert len(errs) == 1 and "s.json" in errs[0] and "summary is on stdout" in errs[0]
    summary = json.loads(r.stdout)
    assert key in summary
    assert sorted(p.name for p in after.iterdir()) == ["fill"]


@needs_tmpfs
def test_sim_out_on_a_full_disk_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    r, after = _in_tiny_tmpfs(tmp_path, [*STICKSLIP, "sim", "wheel", "--duration", "0.5",
                                         "--out", "MNT/trace.csv"])
    assert r.returncode == 1
    assert len(_errors(r.stderr)) == 1 and "No space left" in r.stderr
    assert "Traceback" not in r.stderr
    assert list(after.iterdir()) == []


@needs_tmpfs
def test_log_blf_on_a_full_disk_keeps_what_landed_and_leaves_no_temporary(
        tmp_path: Path) -> None:
    code = (
        "import threading, os, can\n"
        "from stickslip_fw.buslog.record import record\n"
        "tx = can.Bus(interface='virtual', channel='nl-log')\n"
        "rx = can.Bus(interface='virtual', channel='nl-log')\n"
        "for i in range(3000):\n"
        "    tx.send(can.Message(arbitration_id=0x100 + i % 64, data=os.urandom(8)))\n"
        "try:\n"
        "    record(rx, 'MNT/run.blf', threading.Event(), max_frames=3000, force=False)\n"
        "except OSError as exc:\n"
        "    print('ERR', exc)\n"
    )
    script = tmp_path / "log.py"
    script.write_text(code.replace("MNT", str(tmp_path / "mnt")))
    r, after = _in_tiny_tmpfs(tmp_path, [sys.executable, str(script)])
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout.strip()
    assert out.startswith("ERR") and "No space left" in out and "\n" not in out, out
    assert [p.name for p in after.iterdir()] in ([], ["run.blf"])  # never a .tmp


# ------------------------------------------------------------------------------- SIGHUP


def test_sighup_stops_the_daemon_like_sigterm(tmp_path: Path) -> None:
    trace = tmp_path / "trace.csv"
    p = subprocess.Popen([*STICKSLIP, "run", "-i", "virtual", "-c", "nl-hup", "--no-rt",
                          "--trace", str(trace)], cwd=tmp_path, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not any(x.name.endswith(".tmp") for x in tmp_path.iterdir()):  # trace opened
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()
            time.sleep(0.02)
        p.send_signal(signal.SIGHUP)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err[-2000:]
    s = json.loads(out)
    assert s["stop_reason"] == "SIGHUP"
    assert s["shutdown"]["commands_sent"] >= 6  # zero torque + disable to every drive
    assert trace.exists() and s["trace_rows"] == len(trace.read_text().splitlines()) - 1
    assert sorted(x.name for x in tmp_path.iterdir()) == ["trace.csv"]


def test_sighup_stops_the_logger_with_its_file_committed(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    p = subprocess.Popen([*STICKSLIP, "log", str(log), "-i", "virtual", "-c", "nl-hup-log"],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not any(x.name.startswith(".run.log.") for x in tmp_path.iterdir()):
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()
            time.sleep(0.02)
        p.send_signal(signal.SIGHUP)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err[-2000:]
    assert "0 frames recorded" in out + err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run.log"]


def test_sighup_is_a_stop_signal_for_every_loop() -> None:
    from stickslip_fw.runtime.stop import STOP_SIGNALS

    assert signal.SIGHUP in STOP_SIGNALS  # daemon, emulator, log, monitor share it


# ------------------------------------------------------------ numbers and file inputs


def _cli(*args: str) -> Any:
    return CliRunner().invoke(cli, list(args), catch_exceptions=True)


def _one_line_usage_error(r: Any, option: str, code: int = 2) -> None:
    assert r.exit_code == code, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    errs = [ln for ln in r.output.splitlines() if ln.startswith("Error")]
    assert len(errs) == 1 and option in errs[0], r.output


@pytest.mark.parametrize(("args", "option"), [
    (["run", "-i", "virtual", "-c", "nl-x", "--duration", "1e308"], "--duration"),
    (["emulate", "-i", "virtual", "-c", "nl-x", "--duration", "1e308"], "--duration"),
    (["sim", "stairs", "--max-time", "1e308"], "--max-time"),
    (["tune", "get", "k_i", "-i", "virtual", "-c", "nl-x", "--timeout", "1e308"], "--timeout"),
    (["drives", "status", "-i", "virtual", "-c", "nl-x", "--timeout", "1e300"], "--timeout"),
    (["drives", "status", "-i", "virtual", "-c", "nl-x", "--listen", "1e300"], "--listen"),
    (["log", "x.log", "-i", "virtual", "-c", "nl-x", "--duration", "1e308"], "--duration"),
    (["monitor", "-i", "virtual", "-c", "nl-x", "--duration", "1e308"], "--duration"),
    (["sim", "wheel", "--duration", "1e308"], "--duration"),
    (["demo", "--max-time", "1e308"], "--max-time"),
    (["bench", "loop", "--duration", "1e308"], "--duration"),
    (["soak", "--duration", "1e308"], "--duration"),
    (["sim", "wheel", "-J", "1e300"], "J: must be in"),
    (["sim", "wheel", "--n0", "1e300"], "N0: must be in"),
    (["compare", "wheel", "--mu-s", "1e300"], "mu_s: must be in"),
    (["sim", "stairs", "--mu-k", "inf"], "mu_k: must be finite"),
    (["design", "traction", "--guard", "1e300"], "--guard"),
    (["compare", "stairs", "--workers", "1000000"], "--workers"),
    (["bench", "controller", "--ticks", "1e12"], "--ticks"),
])
def test_huge_numbers_are_a_one_line_range_error_not_an_overflow(
        args: list[str], option: str) -> None:
    _one_line_usage_error(_cli(*args), option)


@pytest.mark.parametrize(("args", "option"), [
    (["sim", "stairs", "--stairs", "/dev/zero"], "--stairs"),
    (["sim", "stairs", "--geometry", "/dev/zero"], "--geometry"),
    (["sim", "stairs", "--params", "/dev/zero"], "--params"),
    (["sim", "wheel", "--params", "/dev/zero"], "--params"),
    (["run", "--config", "/dev/zero"], "--config"),
    (["tune", "set", "k_i", "5", "--save", "/dev/zero"], "--save"),
    (["decode", "/dev/zero"], "FILE"),
])
def test_a_device_as_a_file_input_is_refused_unread(args: list[str], option: str) -> None:
    r = _cli(*args)
    _one_line_usage_error(r, option, 1)
    assert "a device, not a regular file" in r.output


def test_a_fifo_as_stairs_is_refused_without_hanging(tmp_path: Path) -> None:
    fifo = tmp_path / "stairs.toml"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    r = _cli("sim", "stairs", "--stairs", str(fifo))  # opening it for reading would block
    assert time.monotonic() - t0 < 60  # refused, not blocked in open() (bound: a loaded host)
    _one_line_usage_error(r, "--stairs", 1)
    assert "a FIFO" in r.output


def test_a_toml_input_over_1_mib_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "geometry.toml"
    big.write_bytes(b"#" * ((1 << 20) + 1))
    r = _cli("sim", "stairs", "--geometry", str(big))
    _one_line_usage_error(r, "--geometry", 1)
    assert "more than the 1048576 bytes" in r.output


@pytest.mark.parametrize("value", ["-inf", "inf", "nan", "-1"])
def test_tune_set_negative_or_infinite_value_is_a_value_error(value: str) -> None:
    r = _cli("tune", "set", "k_i", value, "-i", "virtual", "-c", "nl-tune", "--timeout", "0.1")
    _one_line_usage_error(r, "VALUE")
    assert "Missing argument" not in r.output
    assert ("must be finite" in r.output or "must be in" in r.output), r.output


# ------------------------------------------------------------------ implausible geometry


def _geometry(tmp_path: Path, key: str, value: str) -> Path:
    src = ROOT / "sim_wheel/stickslip_sim/stairs/data/robot.toml"
    lines = [f"{key} = {value}" if ln.split("=")[0].strip() == key else ln
             for ln in src.read_text().splitlines()]
    assert f"{key} = {value}" in lines
    out = tmp_path / "robot.toml"
    out.write_text("\n".join(lines) + "\n")
    return out


@pytest.mark.parametrize(("key", "value"), [("J", "1e-300"), ("chassis_mass", "1e300"),
                                            ("rocker_a", "1e6"), ("A", "[1e9, 0.1]")])
def test_implausible_geometry_is_refused_in_one_line(tmp_path: Path, key: str,
                                                     value: str) -> None:
    r = _cli("sim", "stairs", "--geometry", str(_geometry(tmp_path, key, value)))
    assert r.exit_code == 1, r.output
    errs = [ln for ln in r.output.splitlines() if ln.startswith("Error")]
    assert len(errs) == 1 and f"{key}:" in errs[0] and "implausible" in errs[0], r.output
    assert "slip distance" not in r.output  # no table


def test_a_simulation_that_goes_unstable_fails_in_one_line(tmp_path: Path) -> None:
    # J = 1e-4 kg m^2 passes the plausibility bounds, but MuJoCo diverges at once
    out = tmp_path / "trace.csv"
    r = _cli("sim", "stairs", "--geometry", str(_geometry(tmp_path, "J", "1e-4")),
             "--out", str(out))
    assert r.exit_code == 1, r.output
    errs = [ln for ln in r.output.splitlines() if ln.startswith("Error")]
    assert len(errs) == 1 and "went unstable" in errs[0], r.output
    assert "slip distance" not in r.output and not out.exists()


def test_an_unstable_simulation_prints_one_line_only(tmp_path: Path) -> None:
    """The whole output of the process (MuJoCo's own warning text and python-can's "bus was
    not properly shut down" included) is the one error line."""
    out = tmp_path / "trace.csv"
    r = subprocess.run([sys.executable, "-m", "stickslip_cli", "sim", "stairs", "--geometry",
                        str(_geometry(tmp_path, "J", "1e-4")), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    lines = (r.stdout + r.stderr).splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: the simulation went unstable"), lines


def test_the_plant_raises_when_mujoco_reports_divergence() -> None:
    from dataclasses import replace

    from stickslip_sim.stairs.geometry import default_robot, default_stairs
    from stickslip_sim.stairs.multibody import SimulationUnstableError
    from stickslip_sim.stairs.robot import RobotPlant

    geo = replace(default_robot(), J=1e-4)
    with pytest.raises(SimulationUnstableError, match="went unstable"):
        plant = RobotPlant(geo, default_stairs())
        for _ in range(50):
            plant.step({n: 5.0 for n in plant.nodes})
    ok = RobotPlant(default_robot(), default_stairs(), settle=0.0)
    for _ in range(50):
        ok.step({n: 1.0 for n in ok.nodes})  # the shipped robot never trips it


# ------------------------------------------------------------------------------- minor


def _error_lines(r: Any) -> list[str]:
    return [ln for ln in r.output.splitlines() if ln.startswith("Error")]


@pytest.mark.parametrize("suffix", [".asc", ".log", ".csv", ".trc"])
def test_a_file_of_zeros_is_not_an_empty_log(tmp_path: Path, suffix: str) -> None:
    z = tmp_path / f"zeros{suffix}"
    z.write_bytes(bytes(4096))
    out = tmp_path / "out.csv"
    r = _cli("decode", str(z), "--out", str(out))
    assert r.exit_code == 1, r.output
    errs = _error_lines(r)
    assert len(errs) == 1 and "NUL bytes" in errs[0] and "Traceback" not in r.output
    assert not out.exists()


ASC = """date Mon Jan 1 00:00:00.000 am 2024
base hex  timestamps absolute
internal events logged
Begin Triggerblock Mon Jan 1 00:00:00.000 am 2024
   0.000000 Start of measurement
   0.010000 1  100             Rx   d 8 01 02 03 04 05 06 07 08
   0.0200x0 1  101             Rx   d 8 01 02 03 04 05 06 07 08
   0.030000 1  102             Rx   d 8 01 02 03 04 05 06 07 08
End TriggerBlock
"""


def test_garbage_in_an_asc_line_is_counted_and_reported(tmp_path: Path) -> None:
    log = tmp_path / "run.asc"
    log.write_text(ASC)
    r = _cli("decode", str(log), "--out", str(tmp_path / "out.csv"))
    assert r.exit_code == 1, r.output
    errs = _error_lines(r)
    assert len(errs) == 1 and "1 frame line could not be read" in errs[0], r.output
    assert "line 7" in errs[0]
    ok = log.with_name("ok.asc")
    ok.write_text(ASC.replace("0.0200x0", "0.020000"))
    r = _cli("decode", str(ok), "--out", str(tmp_path / "ok.csv"))
    assert r.exit_code == 0, r.output


def test_a_nan_trace_to_plot_is_a_one_line_error(tmp_path: Path) -> None:
    tr = tmp_path / "nan.csv"
    tr.write_text("t,wheel,omega,alpha_hat,state,torque\nnan,1,0,0,,0\nnan,1,1,0,,1\n")
    r = _cli("plot", str(tr))
    assert r.exit_code == 1, r.output
    errs = _error_lines(r)
    assert len(errs) == 1 and "not a finite number" in errs[0] and "arange" not in r.output
    assert not tr.with_suffix(".png").exists()


def test_the_emulator_refuses_mu_k_above_mu_s(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[emulator]\nmu_s = 0.5\nmu_k = 0.7\n")
    r = _cli("emulate", "--config", str(cfg), "-i", "virtual", "-c", "nl-mu", "--duration",
             "0.05")
    assert r.exit_code == 1, r.output
    errs = _error_lines(r)
    assert len(errs) == 1 and "mu_k: must be <= mu_s" in errs[0], r.output


def test_plot_default_output_never_clobbers_silently(tmp_path: Path) -> None:
    tr = tmp_path / "run.csv"
    tr.write_text("t,wheel,omega,alpha_hat,state,torque\n0,2,0,0,2,0\n0.01,2,0.1,1,3,0.04\n")
    png = tmp_path / "run.png"
    png.write_bytes(b"precious")
    r = _cli("plot", str(tr))
    assert r.exit_code == 1, r.output
    errs = _error_lines(r)
    assert len(errs) == 1 and "--force" in errs[0] and "run.png" in errs[0]
    assert png.read_bytes() == b"precious"
    r = _cli("plot", str(tr), "--force")
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv", "run.png"]
