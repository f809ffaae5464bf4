"""CLI of log / decode / monitor / plot (and tune --help): help, happy paths, one clear error
per bad input with a non-zero exit and no output file left behind."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import can
import click
import pytest
from click.testing import CliRunner
from stickslip_cli import cmd_log, cmd_tune
from stickslip_cli.common import Ctx
from stickslip_fw.buslog import record
from stickslip_fw.wire.frames import CanAdapter, CtrlStatus, Feedback, Sync
from virtual_sender import sending, sync_frames

ADAPTER = CanAdapter()
ROOT = Path(__file__).resolve().parents[1]


@click.group()
@click.pass_context
def root(ctx: click.Context) -> None:
    ctx.obj = Ctx()


for _c in [*cmd_log.COMMANDS, *cmd_tune.COMMANDS]:
    root.add_command(_c)


def _run(*args: str) -> object:
    return CliRunner().invoke(root, [str(a) for a in args])


def _channel() -> str:
    return f"test-cli-log-{uuid.uuid4().hex[:8]}"


def _files(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def small_log(path: Path, ticks: int = 20) -> None:
    """SYNC + telemetry for wheels 2 (traction) and 4 (PID) + status, per tick, plus one frame
    with an unknown id."""
    with record.Recorder(path) as rec:
        for k in range(ticks):
            t = 10.0 + 0.01 * k
            rec.on_message_received(ADAPTER.to_message(Sync(k), t))
            rec.on_message_received(ADAPTER.to_message(Feedback(2, 10 * k, k * 10_000, 1, k),
                                                       t + 0.0005))
            rec.on_message_received(ADAPTER.telemetry_message(
                2, 0.1 * k, 1.5 if k > 10 else 0.2, 0.04 * k, 2 if k > 10 else 3, 0,
                (False, False, k > 10, False, False), k, t + 0.002))
            rec.on_message_received(ADAPTER.telemetry_message(
                4, 1.0, 0.0, 0.5, 0, 1, (False,) * 5, k, t + 0.002))
            rec.on_message_received(ADAPTER.to_message(CtrlStatus(20, 80, 0, 0, k), t + 0.003))
        rec.on_message_received(can.Message(timestamp=11.0, arbitration_id=0x3FF, data=b"\x00",
                                            is_extended_id=False))


# ------------------------------------------------------------------------------ help


@pytest.mark.parametrize("cmd", [["log"], ["decode"], ["monitor"], ["plot"], ["tune"],
                                 ["tune", "get"], ["tune", "set"]])
def test_help(cmd: list[str]) -> None:
    r = _run(*cmd, "--help")
    assert r.exit_code == 0, r.output
    assert "Usage:" in r.output and len(r.output.splitlines()) > 5


# ------------------------------------------------------------------------------ log


def test_log_cli_max_frames(tmp_path: Path) -> None:
    ch = _channel()
    out = tmp_path / "bus.log"
    sent: list[can.Message] = []
    with sending(ch, sync_frames, 0.002, sent):
        r = _run("log", out, "-i", "virtual", "-c", ch, "--max-frames", "25")
    assert r.exit_code == 0, r.output
    assert re.search(r"^25 frames recorded to .*bus\.log$", r.stdout.strip())
    back = list(can.LogReader(out))
    assert len(back) == 25
    counters = [b[0] for b in (bytes(m.data) for m in back)]
    assert all((b - a) & 0xFF == 1 for a, b in itertools.pairwise(counters))


def test_log_cli_duration_zero_frames(tmp_path: Path) -> None:
    out = tmp_path / "quiet.blf"
    r = _run("log", out, "-i", "virtual", "-c", _channel(), "--duration", "0.2")
    assert r.exit_code == 0 and "0 frames recorded" in r.stdout
    assert list(can.LogReader(out)) == []


def test_log_cli_errors(tmp_path: Path) -> None:
    r = _run("log", tmp_path / "x.txt", "-i", "virtual", "-c", _channel())
    assert r.exit_code == 1 and "x.txt: cannot record this log format" in r.output
    assert len(r.output.strip().splitlines()) == 1
    r = _run("log", tmp_path / "nodir" / "x.log", "-i", "virtual")
    assert r.exit_code == 2 and "does not exist" in r.output
    r = _run("log", tmp_path / "x.log", "-i", "udp_multicast")  # refused outside a netns
    assert r.exit_code == 1 and "cannot open the bus" in r.output
    r = _run("log", tmp_path / "x.log", "-i", "virtual", "--max-frames", "0")
    assert r.exit_code == 2
    assert _files(tmp_path) == []


SIGTERM_SCRIPT = textwrap.dedent("""
    import os, sys, threading, time
    import can, click
    from stickslip_cli import cmd_log
    from stickslip_cli.common import Ctx

    path, ch, n = sys.argv[1], sys.argv[2], int(sys.argv[3])

    @click.group()
    @click.pass_context
    def root(ctx):
        ctx.obj = Ctx()

    root.add_command(cmd_log.log)

    def sender():
        d, base = os.path.dirname(path), os.path.basename(path)
        # the writer (a temporary file beside path, renamed at the end) is created after the bus
        while not any(f == base or f.startswith("." + base.split(".")[0] + ".")
                      for f in os.listdir(d)):
            time.sleep(0.005)
        tx = can.Bus(interface="virtual", channel=ch)
        for k in range(n):
            tx.send(can.Message(arbitration_id=0x100 + (k % 0x80), data=k.to_bytes(4, "little"),
                                is_extended_id=False))
            if k % 50 == 0:
                time.sleep(0.001)
        tx.shutdown()
        print("SENT", n, flush=True)

    threading.Thread(target=sender, daemon=True).start()
    root(["log", path, "-i", "virtual", "-c", ch])
""")


@pytest.mark.parametrize("suffix", [".blf", ".log"])
def test_log_sigterm_flushes_and_loses_nothing(tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"sig{suffix}"
    script = tmp_path / "run_log.py"
    script.write_text(SIGTERM_SCRIPT)
    n = 2000
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, str(script), str(out), _channel(), str(n)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         cwd=ROOT)
    try:
        assert p.stdout is not None
        line = p.stdout.readline()
        assert line.strip() == f"SENT {n}", p.stderr.read() if p.stderr else ""
        p.send_signal(signal.SIGTERM)
        rest, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    assert f"{n} frames recorded" in rest
    back = list(can.LogReader(out))
    assert [int.from_bytes(bytes(m.data), "little") for m in back] == list(range(n))


# ------------------------------------------------------------------------------ decode


def test_decode_cli_frames_trace_json(tmp_path: Path) -> None:
    log = tmp_path / "run.asc"
    small_log(log)
    r = _run("decode", log, "--out", tmp_path / "f.csv")
    assert r.exit_code == 0, r.output
    assert "1 unknown id (0x3FF x1)" in r.output
    lines = (tmp_path / "f.csv").read_text().splitlines()
    assert lines[0].startswith("t,id,name,sync_counter,encoder_count")
    assert len(lines) == 1 + 20 * 5
    r = _run("decode", log, "--trace", "--out", tmp_path / "t.csv")
    assert r.exit_code == 0, r.output
    tl = (tmp_path / "t.csv").read_text().splitlines()
    assert tl[0].startswith("t,wheel,omega,alpha_hat,state,torque")
    assert tl[1].split(",")[:6] == ["0", "2", "0", "0.2", "3", "0"]
    assert tl[2].split(",")[:6] == ["0", "4", "1", "0", "", "0.5"]
    assert len(tl) == 1 + 40
    r = _run("decode", log, "--trace", "--format", "json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["columns"][:6] == ["t", "wheel", "omega", "alpha_hat", "state", "torque"]
    assert len(doc["rows"]) == 40 and doc["rows"][1][4] is None
    r = _run("decode", log)  # CSV on stdout
    assert r.exit_code == 0 and r.stdout.splitlines()[1].startswith("0,0x080,SYNC,0")


def test_decode_cli_errors(tmp_path: Path) -> None:
    r = _run("decode", tmp_path / "missing.log")
    assert r.exit_code == 2 and "does not exist" in r.output
    bad = tmp_path / "notes.txt"
    bad.write_text("hello\n")
    r = _run("decode", bad, "--out", tmp_path / "o.csv")
    assert r.exit_code == 1 and "cannot read this log format" in r.output
    corrupt = tmp_path / "corrupt.blf"
    corrupt.write_bytes(b"LOGG" + b"\x01" * 40)
    r = _run("decode", corrupt, "--out", tmp_path / "o.csv")
    assert r.exit_code == 1 and "corrupt.blf" in r.output
    assert len(r.output.strip().splitlines()) == 1
    log = tmp_path / "ok.log"
    small_log(log, ticks=2)
    r = _run("decode", log, "--out", tmp_path / "o.xlsx")
    assert r.exit_code == 2 and "name it .csv or .json" in r.output
    pycsv = tmp_path / "ok.csv"
    small_log(pycsv, ticks=2)
    r = _run("decode", pycsv, "--out", pycsv)
    assert r.exit_code == 1 and "exists; refusing to overwrite it (use --force)" in r.output
    r = _run("decode", pycsv, "--out", pycsv, "--force")
    assert r.exit_code == 2 and "would overwrite the input log" in r.output
    pycsv.unlink()
    r = _run("decode", log, "--out", tmp_path / "nodir" / "o.csv")
    assert r.exit_code == 2 and "does not exist" in r.output
    assert _files(tmp_path) == ["corrupt.blf", "notes.txt", "ok.log"]


# ------------------------------------------------------------------------------ monitor


def test_monitor_once(tmp_path: Path) -> None:
    ch = _channel()

    def frames(k: int) -> list[can.Message]:
        return [ADAPTER.telemetry_message(5, 2.5, 0.25, 1.75, 3, 0, (False,) * 5, k & 255),
                ADAPTER.to_message(CtrlStatus(12, 34, 1, 0, k & 255))]

    with sending(ch, frames, 0.01):
        r = _run("monitor", "-i", "virtual", "-c", ch, "--once", "--duration", "0.3")
    assert r.exit_code == 0, r.output
    assert "\x1b" not in r.stdout
    lines = r.stdout.strip().splitlines()
    assert lines[0].split()[:6] == ["wheel", "kind", "omega", "alpha_hat", "state", "torque"]
    w5 = lines[5].split()
    assert w5[:6] == ["5", "traction", "2.500", "0.25", "INCREASING", "1.750"]
    assert "never" in lines[1]
    assert "lateness 12 us" in lines[-1] and "overruns 1" in lines[-1]


def test_monitor_bad_bus() -> None:
    r = _run("monitor", "-i", "socketcan_nonexistent_iface", "--once")
    assert r.exit_code == 1 and "cannot open the bus" in r.output
    r = _run("monitor", "-i", "virtual", "--refresh", "0")
    assert r.exit_code == 2


# ------------------------------------------------------------------------------ plot


def test_plot_cli(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    small_log(log)
    r = _run("plot", log)
    assert r.exit_code == 0, r.output
    png = tmp_path / "run.png"
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 5000
    assert "wheels 2, 4" in r.stdout
    tr = tmp_path / "t.csv"
    assert _run("decode", log, "--trace", "--out", tr).exit_code == 0
    r = _run("plot", tr, "--out", tmp_path / "w2.png", "--wheels", "2", "--t0", "0.05",
             "--t1", "0.15")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "w2.png").stat().st_size > 5000


def test_plot_cli_errors(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    small_log(log, ticks=3)
    cases = [
        (["plot", tmp_path / "missing.log"], 2, "does not exist"),
        (["plot", log, "--wheels", "9"], 2, "wheel 9: must be one of 1, 2, 3, 4, 5, 6"),
        (["plot", log, "--wheels", "two"], 2, "comma-separated list"),
        (["plot", log, "--wheels", "5"], 1, "no data for wheel(s) 5; present: 2, 4"),
        (["plot", log, "--t0", "2", "--t1", "1"], 2, "must be > --t0"),
        (["plot", log, "--t0", "50"], 1, "no samples in the time window"),
        (["plot", log, "--out", tmp_path / "p.jpg"], 2, "name it .png"),
        (["plot", log, "--t0", "abc"], 2, "not a valid float"),
    ]
    for args, code, msg in cases:
        r = _run(*args)
        assert r.exit_code == code, (args, r.output)
        assert msg in r.output, (args, r.output)
    assert _files(tmp_path) == ["run.log"]
