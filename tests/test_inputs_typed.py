"""Issue 24: every file input goes through one bounded, typed loader
(:mod:`stickslip_fw.tomlfile`): no traceback for any input, one line naming the file and the
key. The issue's originals (``--tuned`` with a list value, ``contender = {p = 5}``, a string
where a number is expected, ``--suite-file /dev/zero``) and the others found the same way
(a scenario's ``stairs = 5``, a bad config through any bus command)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.tomlfile import number, numbers, read_toml, table, text
from stickslip_sim.stairs import generalize as gz

SCENARIO = '[scenario]\nstairs = "reference"\nseeds = 1\n'


def _one_error(r: object) -> str:
    out = r.output  # type: ignore[attr-defined]
    assert "Traceback" not in out, out
    assert r.exception is None or isinstance(r.exception, SystemExit), \
        repr(r.exception)  # type: ignore[attr-defined]
    lines = [ln for ln in out.splitlines() if ln.startswith("Error:")]
    assert len(lines) == 1, out
    return lines[0]


@pytest.mark.parametrize("body, msg", [
    ("contender = [1, 2]\n", "tuned.toml: contender: must be a table, got [1, 2]"),
    ("contender = {p = 5}\n", "tuned.toml: [contender.p]: must be a table, got 5"),
    ('[contender.x]\nfamily = "velocity_pid"\nvalues = [1]\n',
     "tuned.toml: [contender.x] values: must be a table, got [1]"),
    ('[contender.x]\nfamily = ["velocity_pid"]\nvalues = {}\n',
     "tuned.toml: [contender.x] family: must be one of"),
    ('[contender.x]\nfamily = "velocity_pid"\n'
     'values = {kp1 = "a", ki1 = 1, kp2 = 1, ki2 = 1, kp3 = 1, ki3 = 1}\n',
     "tuned.toml: [contender.x] values.kp1: must be a number, got 'a'"),
    ('[contender.x]\nfamily = "velocity_pid"\n'
     'values = {kp1 = true, ki1 = 1, kp2 = 1, ki2 = 1, kp3 = 1, ki3 = 1}\n',
     "tuned.toml: [contender.x] values.kp1: must be a number, got True"),
    ('[contender.x]\nfamily = "velocity_pid"\n'
     'values = {kp1 = 1, ki1 = inf, kp2 = 1, ki2 = 1, kp3 = 1, ki3 = 1}\n',
     "tuned.toml: [contender.x] values.ki1: must be a finite number, got inf"),
    ('[contender.x]\nfamily = "velocity_pid"\n'
     'values = {kp1 = 1, ki1 = 1, kp2 = 1, ki2 = 1, kp3 = 1, ki3 = 1}\nfront = [1, "x"]\n',
     "tuned.toml: [contender.x] front[1]: must be a number, got 'x'"),
])
def test_bad_tuned_files_name_the_file_and_key(tmp_path: Path, body: str, msg: str) -> None:
    p = tmp_path / "tuned.toml"
    p.write_text(body)
    with pytest.raises(ValueError) as exc:
        gz.load_tuned(p)
    assert msg in str(exc.value) and "\n" not in str(exc.value)
    sc = tmp_path / "s.toml"
    sc.write_text(SCENARIO)
    r = CliRunner().invoke(cli, ["compare", "stairs", "--scenario", str(sc), "--tuned", str(p)])
    assert r.exit_code == 1
    assert msg in _one_error(r)


@pytest.mark.parametrize("argv", [
    ["compare", "stairs", "--suite", "training", "--suite-file", "/dev/zero"],
    ["design", "suite-tune", "--suite-file", "/dev/zero"],
    ["compare", "stairs", "--tuned", "/dev/zero"],
    ["compare", "stairs", "--scenario", "/dev/zero"],
    ["sim", "stairs", "--geometry", "/dev/zero"],
    ["drives", "get", "2", "0x6041", "-i", "virtual", "--config", "/dev/zero"],
    ["run", "--config", "/dev/zero", "-i", "virtual"],
])
def test_a_device_is_refused_unread(argv: list[str]) -> None:
    r = CliRunner().invoke(cli, argv)
    assert r.exit_code in (1, 2)
    assert "/dev/zero: a device, not a regular file" in _one_error(r)


@pytest.mark.parametrize("body, msg", [
    ('[scenario]\nstairs = 5\n', "s.toml: [scenario]: stairs: must be a string, got 5"),
    ('[scenario]\nstairs = "reference"\nrobot = 3\n',
     "s.toml: [scenario]: robot: must be a string, got 3"),
    ('[scenario]\nstairs = "reference"\nmu_s = [1]\n', "mu_s: must be a number, got [1]"),
    ('scenario = "x"\n', "s.toml: [scenario]: must be a table"),
])
def test_bad_scenario_files_name_the_file_and_key(tmp_path: Path, body: str, msg: str) -> None:
    sc = tmp_path / "s.toml"
    sc.write_text(body)
    r = CliRunner().invoke(cli, ["compare", "stairs", "--scenario", str(sc)])
    assert r.exit_code == 1
    assert msg in _one_error(r)


def test_a_suite_file_with_a_string_for_a_number(tmp_path: Path) -> None:
    s = tmp_path / "suite.toml"
    s.write_text('[[scenario]]\nname = "a"\nstairs = "building"\nsplit = "training"\n'
                 'mu_s = "high"\n')
    r = CliRunner().invoke(cli, ["compare", "stairs", "--suite", "training", "--suite-file",
                                 str(s)])
    assert r.exit_code == 1
    assert "suite.toml: scenario 1: a: mu_s: must be a number, got 'high'" in _one_error(r)


@pytest.mark.parametrize("argv", [
    ["drives", "get", "2", "0x6041", "-i", "virtual"],
    ["log", "{tmp}/x.log", "-i", "virtual", "--duration", "0.1"],
    ["monitor", "-i", "virtual", "--once", "--duration", "0.1"],
])
def test_a_bad_config_through_a_bus_command_is_one_line(tmp_path: Path,
                                                        argv: list[str]) -> None:
    c = tmp_path / "c.toml"
    c.write_text('[drives]\nheartbeat_ms = "x"\n')
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    r = CliRunner().invoke(cli, [*argv, "--config", str(c)])
    assert r.exit_code == 1
    assert _one_error(r) == (f"Error: {c}: [drives] heartbeat_ms: must be an integer, "
                             "got 'x'")


def test_the_loader(tmp_path: Path) -> None:
    big = tmp_path / "big.toml"
    big.write_bytes(b"# " + b"x" * (2 << 20) + b"\n")
    with pytest.raises(ValueError, match="bytes"):
        read_toml(big)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="a FIFO, not a regular file"):
        read_toml(fifo)  # opened without blocking: no writer needed
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe = 1\n")
    with pytest.raises(ValueError, match="not UTF-8"):
        read_toml(bad)
    with pytest.raises(KeyError):  # the caller's error class
        read_toml(tmp_path / "missing.toml", KeyError)
    assert read_toml(_ok(tmp_path)) == {"a": {"b": 1}}
    assert table({"b": 1}, "f: a") == {"b": 1}
    for f, v, msg in ((table, 5, "f: k: must be a table, got 5"),
                      (number, "1", "f: k: must be a number, got '1'"),
                      (number, False, "f: k: must be a number, got False"),
                      (number, float("nan"), "f: k: must be a finite number, got nan"),
                      (text, 1, "f: k: must be a string, got 1")):
        with pytest.raises(ValueError) as exc:
            f(v, "f: k")
        assert str(exc.value) == msg
    assert numbers([1, 2.5], 2, "f: k") == [1.0, 2.5]
    with pytest.raises(ValueError, match=r"f: k\[1\]: must be > 0"):
        numbers([1, 0], 2, "f: k", positive=True)


def _ok(tmp: Path) -> Path:
    p = tmp / "ok.toml"
    p.write_text("[a]\nb = 1\n")
    return p
