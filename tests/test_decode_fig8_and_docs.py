"""The rough edges a new user hits: decode (value-table labels, stdin, a closed pipe, a file
that is not a bus log), ``sim fig8 --duration``, and the docs' facts (every project file the
docs and the README cite exists)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import can
from click.testing import CliRunner
from repro import across_machines
from stickslip_cli.main import cli
from stickslip_fw.buslog import logio, record
from stickslip_fw.wire.frames import CanAdapter, Command, Sync

ROOT = Path(__file__).resolve().parents[1]
ADAPTER = CanAdapter()
STICKSLIP = [sys.executable, "-m", "stickslip_cli"]


def _run(*args: object, input: bytes | None = None) -> object:
    return CliRunner().invoke(cli, [str(a) for a in args], input=input)


def _command_log(path: Path, ticks: int = 50) -> None:
    """SYNC + one DRIVE_COMMAND per tick (mode TORQUE, then HOLD)."""
    with record.Recorder(path) as rec:
        for k in range(ticks):
            t = 1.0 + 0.01 * k
            rec.on_message_received(ADAPTER.to_message(Sync(k % 256), t))
            mode = 0 if k < ticks - 1 else 1
            rec.on_message_received(ADAPTER.to_message(
                Command(3, 0.5, True, mode, k % 256), t + 0.001))


# ------------------------------------------------------------------------------ decode


def test_decode_value_table_labels(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    _command_log(log, ticks=3)
    r = _run("decode", log)
    assert r.exit_code == 0, r.output
    rows = [ln.split(",") for ln in r.stdout.splitlines()]
    head = rows[0]
    cmds = [row for row in rows[1:] if row[2] == "DRIVE_COMMAND_3"]
    mode = head.index("mode")
    assert [c[mode] for c in cmds] == ["TORQUE", "TORQUE", "HOLD"]
    r = _run("decode", log, "--raw")
    cmds = [ln.split(",") for ln in r.stdout.splitlines() if "DRIVE_COMMAND_3" in ln]
    assert [c[mode] for c in cmds] == ["0", "0", "1"]
    r = _run("decode", log, "--format", "json")
    doc = json.loads(r.stdout)
    assert doc["frames"][1]["signals"]["mode"] == "TORQUE"


def test_decode_stdin(tmp_path: Path) -> None:
    for sfx in (".log", ".blf", ".asc", ".csv"):
        log = tmp_path / f"run{sfx}"
        _command_log(log, ticks=4)
        r = _run("decode", "-", input=log.read_bytes())
        assert r.exit_code == 0, (sfx, r.output)
        assert r.stdout.splitlines()[1].startswith("0,0x080,SYNC,0"), sfx
        assert "<stdin>: 8 frames; 8 decoded" in r.stderr, sfx
    r = _run("decode", "-", "--trace", "--format", "json",
             input=(tmp_path / "run.blf").read_bytes())
    assert r.exit_code == 0 and json.loads(r.stdout)["file"] == "<stdin>"
    r = _run("decode", "-", input=b"hello world\n")
    assert r.exit_code == 1 and r.stdout == ""
    assert "standard input: not a bus log" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_decode_closed_pipe_is_quiet(tmp_path: Path) -> None:
    log = tmp_path / "big.blf"
    _command_log(log, ticks=4000)  # far more than a pipe buffer of CSV
    p = subprocess.Popen([*STICKSLIP, "decode", str(log)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    assert p.stdout is not None and p.stderr is not None
    first = p.stdout.readline()
    p.stdout.close()  # like `| head -1`
    err = p.stderr.read().decode()
    rc = p.wait(timeout=60)
    assert first.startswith(b"t,id,name,")
    assert "Broken pipe" not in err and "Error" not in err and "Traceback" not in err, err
    assert rc == 0


def test_decode_not_a_bus_log_one_line_no_output(tmp_path: Path) -> None:
    trace = tmp_path / "trace.csv"
    trace.write_text("t,wheel,omega,alpha_hat,state,torque\n0,2,0,0,3,0.04\n")
    r = _run("decode", trace)
    assert r.exit_code == 1
    assert r.stdout == ""  # no header before the error
    assert "not a bus log but a trace CSV" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    other = tmp_path / "numbers.csv"
    other.write_text("a,b\n1,2\n")
    r = _run("decode", other)
    assert r.exit_code == 1 and r.stdout == "" and "not a bus log" in r.stderr
    asc = tmp_path / "junk.log"
    asc.write_text("this is no candump log\n")
    r = _run("decode", asc)
    assert r.exit_code == 1 and r.stdout == "" and "junk.log" in r.stderr


def test_sniff_log_suffix() -> None:
    assert logio.sniff_log_suffix(b"LOGG\x00") == ".blf"
    assert logio.sniff_log_suffix(b"(1.0) vcan0 080#00\n") == ".log"
    assert logio.sniff_log_suffix(b"date Sun Dec 13\nbase hex\n") == ".asc"
    assert logio.sniff_log_suffix(b"hello") is None


# ------------------------------------------------------------------------------ sim fig8


def test_fig8_duration_is_honoured(tmp_path: Path) -> None:
    r = _run("sim", "fig8", "--grid", "2", "--duration", "20", "--plot", tmp_path / "f.png",
             "--json-out", tmp_path / "f.json")
    assert r.exit_code == 0, r.output
    assert "runs of 20 s" in r.stdout
    r = _run("sim", "fig8", "--grid", "2", "--plot", tmp_path / "g.png")
    assert r.exit_code == 0 and "runs of 10 s" in r.stdout  # the documented default
    r = _run("sim", "fig8", "--help")
    assert re.search(r"--duration.*default: 10", " ".join(r.stdout.split()))


# ------------------------------------------------------------------------------ docs


def test_docs_no_local_paths_or_outside_files() -> None:
    plant = (ROOT / "docs" / "plant.md").read_text()
    assert "/work/" not in plant and not re.search(r"/\S*\.venv/bin/python", plant)
    # every project path cited in backquotes (its first folder is one of the project's) in
    # the README and every doc exists in the repository
    tops = {p.name for p in ROOT.iterdir() if p.is_dir() and not p.name.startswith(".")}
    missing = []
    for doc in (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))):
        for m in re.finditer(r"`([^`\s]+)`", doc.read_text()):
            cited = m.group(1).split(":")[0].rstrip("/")
            if ("/" not in cited or cited.split("/")[0] not in tops
                    or any(ch in cited for ch in "*{}<>$")):
                continue  # not a project path, or a pattern
            if not (ROOT / cited).exists():
                missing.append(f"{doc.name}: {cited}")
    assert missing == []


def test_readme_encode_count_matches_benchmark() -> None:
    readme = (ROOT / "README.md").read_text()
    line = next(ln for ln in readme.splitlines() if ln.startswith("- Controller tick"))
    n = int(re.search(r"(\d+) encodes", line).group(1))  # type: ignore[union-attr]
    bench = json.loads((ROOT / "docs" / "bench" / "controller.json").read_text())
    # across machines (tests/repro.py): a count, equal
    across_machines(n, _find(bench, "frames_per_tick")["encoded"], "README encodes per tick")


def _find(obj: object, key: str) -> dict:  # type: ignore[type-arg]
    if isinstance(obj, dict):
        if key in obj:
            return obj[key]  # type: ignore[no-any-return]
        for v in obj.values():
            r = _find(v, key)
            if r:
                return r
    return {}


def test_can_message_roundtrip_sanity() -> None:
    m = ADAPTER.to_message(Sync(1), 0.0)
    assert isinstance(m, can.Message)
