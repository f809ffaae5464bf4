"""Issue 24: every output option refuses to replace an existing file unless ``--force`` (as
docs/reliability.md says), a symlink always, in one line before any work; ``--force``
replaces it atomically.

The original inputs: ``sim wheel --out/--plot``, ``sim stairs --out/--snapshots/--animate``,
``plot --out``, ``plot-stairs --fig15``, ``replay --plot``, ``design suite-generate --out``,
and the other writers found (``sim fig7/fig8/jsweep --plot``, ``design stairs --plot``,
``design suite-tune --write/--out``, ``design baseline --write``, ``design reach --out``,
``design linkage --out``).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli

SENTINEL = "an existing file: must survive\n"
ROOT = Path(__file__).resolve().parents[1]


def _cases(tmp: Path) -> list[tuple[list[str], str]]:
    trace = tmp / "in.csv"
    trace.write_text("t,wheel\n")
    log = tmp / "in.log"
    log.write_text("")
    return [
        (["sim", "wheel", "--duration", "0.1", "--out", "{f}"], "--out"),
        (["sim", "wheel", "--duration", "0.1", "--plot", "{f}.png"], "--plot"),
        (["sim", "stairs", "--out", "{f}"], "--out"),
        (["sim", "stairs", "--snapshots", "{f}.png"], "--snapshots"),
        (["sim", "stairs", "--animate", "{f}.gif"], "--animate"),
        (["sim", "stairs", "--plot", "{f}.png"], "--plot"),
        (["plot", str(trace), "--out", "{f}.png"], "--out"),
        (["plot-stairs", str(trace), "--fig15", "{f}.png"], "--fig15"),
        (["plot-stairs", str(trace), "--fig13", "{f}.png"], "--fig13"),
        (["replay", str(log), "--plot", "{f}.png"], "--plot"),
        (["design", "suite-generate", "--out", "{f}"], "--out"),
        (["design", "suite-tune", "--write", "{f}"], "--write"),
        (["design", "suite-tune", "--out", "{f}"], "--out"),
        (["design", "baseline", "--write", "{f}"], "--write"),
        (["sim", "fig7", "--plot", "{f}.png"], "--plot"),
        (["sim", "fig8", "--plot", "{f}.png"], "--plot"),
        (["sim", "jsweep", "--plot", "{f}.png"], "--plot"),
        (["design", "stairs", "--plot", "{f}.png"], "--plot"),
        (["design", "reach", "--out", "{f}"], "--out"),
        (["design", "linkage", "--out", "{f}"], "--out"),
        (["decode", str(log), "--out", "{f}.csv"], "--out"),
        (["design", "draw", "--plot", "{f}.png"], "--plot"),
        (["design", "history", str(ROOT / "docs/bench/linkage-search-seed1.jsonl"),
          "--history", "{f}.png"], "--history"),
        (["plot-suite", str(ROOT / "docs/bench/presolid/suite-heldout.json"),
          "--plot", "{f}.png"], "--plot"),
    ]


def _argv(argv: list[str], f: Path) -> tuple[list[str], Path]:
    out = None
    res = []
    for a in argv:
        if "{f}" in a:
            a = a.replace("{f}", str(f))
            out = Path(a)
        res.append(a)
    assert out is not None
    return res, out


@pytest.mark.parametrize("k", range(24))
def test_an_existing_output_is_refused_without_force(tmp_path: Path, k: int) -> None:
    argv, opt = _cases(tmp_path)[k]
    argv, out = _argv(argv, tmp_path / "existing")
    out.write_text(SENTINEL)
    r = CliRunner().invoke(cli, argv)
    assert r.exit_code == 1, (argv, r.output)
    lines = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
    assert lines == [f"Error: Invalid value for '{opt}': {out} exists; refusing to overwrite "
                     "it (use --force)"], r.output
    assert "Traceback" not in r.output
    assert out.read_text() == SENTINEL
    # the flag position does not matter (an eager --force), and a symlink is refused even so
    link = tmp_path / ("link" + out.suffix)
    link.symlink_to(out)
    argv2 = [a if a != str(out) else str(link) for a in argv] + ["--force"]
    r = CliRunner().invoke(cli, argv2)
    assert r.exit_code == 1, r.output
    assert "is a symlink; refusing to follow it" in r.output
    assert out.read_text() == SENTINEL


def test_force_replaces_it(tmp_path: Path) -> None:
    out = tmp_path / "trace.csv"
    out.write_text(SENTINEL)
    r = CliRunner().invoke(cli, ["sim", "wheel", "--force", "--duration", "0.05", "--out",
                                 str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_text().startswith("t,") and out.read_text() != SENTINEL
    assert [p.name for p in tmp_path.iterdir()] == ["trace.csv"]  # no temporary file left


def test_force_after_the_output_option_also_counts(tmp_path: Path) -> None:
    out = tmp_path / "trace.csv"
    out.write_text(SENTINEL)
    r = CliRunner().invoke(cli, ["sim", "wheel", "--duration", "0.05", "--out", str(out),
                                 "--force"])
    assert r.exit_code == 0, r.output
    assert out.read_text() != SENTINEL
