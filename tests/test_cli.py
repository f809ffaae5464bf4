"""CLI: the contract command names, --help everywhere, one clear error per bad input."""

from __future__ import annotations

import json
from pathlib import Path

import click
import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli

CONTRACT = ("demo", "run", "emulate", "sim", "compare", "log", "decode", "monitor", "tune",
            "plot", "bench")


def _all_commands(group: click.Group, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for name, cmd in group.commands.items():
        path = (*prefix, name)
        out.append(path)
        if isinstance(cmd, click.Group):
            out += _all_commands(cmd, path)
    return out


def test_every_contract_command_exists() -> None:
    missing = [c for c in CONTRACT if c not in cli.commands]
    assert not missing, f"missing commands: {missing}"


@pytest.mark.parametrize("path", [(), *_all_commands(cli)], ids=lambda p: " ".join(p) or "root")
def test_help(path: tuple[str, ...]) -> None:
    r = CliRunner().invoke(cli, [*path, "--help"])
    assert r.exit_code == 0, r.output
    assert "Usage:" in r.output
    cmd: click.Command = cli
    for p in path:
        cmd = cmd.commands[p]  # type: ignore[attr-defined]
    assert cmd.help, f"{' '.join(path)} has no help text"


def _one_line_error(r: object) -> str:
    out = r.output.strip().splitlines()  # type: ignore[attr-defined]
    assert r.exit_code != 0  # type: ignore[attr-defined]
    errs = [line for line in out if line.startswith("Error")]
    assert len(errs) == 1, r.output  # type: ignore[attr-defined]
    return errs[0]


def test_sim_wheel_writes_trace_and_json(tmp_path: Path) -> None:
    out = tmp_path / "t.csv"
    r = CliRunner().invoke(cli, ["sim", "wheel", "--duration", "0.5", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["ticks"] == 50 and d["controller"] == "traction"
    assert out.read_text().splitlines()[0].startswith("t,wheel,omega,alpha_hat,state,torque")


def test_sim_out_in_missing_folder_is_one_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "nope" / "t.csv"
    r = CliRunner().invoke(cli, ["sim", "wheel", "--duration", "0.1", "--out", str(bad)])
    assert "does not exist" in _one_line_error(r)
    assert not bad.parent.exists()


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[traction]\nalpha_max = -1.0\n", "alpha_max"),
        ("[traction]\nk_i = 0\n", "k_i"),
        ("[traction]\nsigma = nan\n", "sigma"),
        ("[traction]\nbogus = 1\n", "bogus"),
        ("[nonsense]\nx = 1\n", "unknown table"),
        ("[traction\n", "not valid TOML"),
    ],
)
def test_bad_parameter_file_is_one_clear_error(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "p.toml"
    p.write_text(text)
    out = tmp_path / "t.csv"
    r = CliRunner().invoke(cli, ["sim", "wheel", "--duration", "0.1", "--params", str(p),
                                 "--out", str(out)])
    assert needle in _one_line_error(r)
    assert not out.exists()


def test_bad_plant_value_is_one_clear_error() -> None:
    r = CliRunner().invoke(cli, ["sim", "wheel", "--duration", "0.1", "-J", "-1"])
    assert "J" in _one_line_error(r)


def test_compare_json_has_both_controllers() -> None:
    r = CliRunner().invoke(cli, ["compare", "wheel", "--duration", "1", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert set(d) == {"velocity", "traction", "note"}
    for c in ("velocity", "traction"):
        assert {"slip_distance", "contact_work", "distance", "time_in_band"} <= set(d[c])


@pytest.mark.parametrize("cmd", [["compare", "wheel"], ["sim", "wheel"]])
def test_wheel_case_says_what_it_runs(cmd: list[str]) -> None:
    """A new user reading "+1198 % slip" learns it is the literal algorithm on a blocked
    wheel, and where that is explained (text and JSON)."""
    for extra in ([], ["--json"]):
        r = CliRunner().invoke(cli, [*cmd, "--duration", "0.2", *extra])
        assert r.exit_code == 0, r.output
        if extra:
            note = json.loads(r.output)["note"]
        else:
            notes = [ln for ln in r.output.splitlines() if ln.startswith("note: ")]
            assert len(notes) == 1, r.output
            note = notes[0]
        assert "literal algorithm" in note and "blocked wheel" in note, note
        assert "docs/paper-results.md" in note
    assert (Path(__file__).resolve().parents[1] / "docs" / "paper-results.md").is_file()
    r = CliRunner().invoke(cli, [*cmd, "--duration", "0.2", "--body", "vehicle", "--switch",
                                 "immediate", "--json"])
    note = json.loads(r.output)["note"]
    assert "quarter-vehicle" in note and "no-delay" in note and "blocked" not in note


def test_bench_bus_json() -> None:
    r = CliRunner().invoke(cli, ["bench", "bus"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert 0.1 < d["load_worst_case_stuffing"] < 0.5
    assert d["load_worst_case_stuffing"] > d["load_no_stuffing"]


def test_bench_controller_json() -> None:
    r = CliRunner().invoke(cli, ["bench", "controller", "--ticks", "300", "--lockstep-runs", "1"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["tick_us"]["median"] > 0
    assert d["tick_us"]["p99"] >= d["tick_us"]["median"]
    assert d["lockstep"]["x_real_time_median"] > 1


def test_frame_bits_worst_case() -> None:
    from stickslip_sim.harness.benchmarks import can_frame_bits

    # 8-byte standard frame: 98 stuffable bits, 24 stuff bits, 13 trailer bits
    assert can_frame_bits(8) == 135
    assert can_frame_bits(8, worst_case_stuffing=False) == 111
    assert can_frame_bits(0) == 8 + 34 + 13


def test_demo_lockstep_fallback_writes_table_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    r = CliRunner().invoke(cli, ["demo", "--plant", "wheel", "--interface", "lockstep",
                                 "--duration", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "bus: lockstep" in r.output
    assert "slip distance, middle+rear [m]" in r.output
    for name in ("velocity.png", "traction.png", "comparison.png", "summary.json"):
        assert (out / name).stat().st_size > 0
    s = json.loads((out / "summary.json").read_text())
    assert set(s["comparison"]) == {"velocity", "traction"}
    assert s["comparison"]["traction"]["ticks"] == 100


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["demo", "--plant", "wheel", "--duration", "0"], "--duration"),
        (["demo", "--interface", "can9"], "--interface"),
        (["bench", "loop", "--duration", "0.1"], "--duration"),
        (["bench", "loop", "--load", "-1"], "--load"),
        (["bench", "bus", "--bitrate", "5"], "--bitrate"),
        (["bench", "controller", "--ticks", "3"], "--ticks"),
        (["compare", "wheel", "--mu-k", "nan"], "mu_k"),
        (["sim", "jsweep", "--values", "0.1,abc"], "--values"),
        (["sim", "fig8", "--grid", "1"], "--grid"),
    ],
)
def test_bad_option_is_one_clear_error(args: list[str], needle: str) -> None:
    r = CliRunner().invoke(cli, args)
    assert needle in _one_line_error(r)
