"""Every command's one-line summary in ``--help`` reads whole.

click cuts a docstring's summary at its first full stop ("design ... (eqs.", "Figs.") or at
the terminal width ("..."); each command and group states its own ``short_help``."""

from __future__ import annotations

import re
from collections.abc import Iterator

import click
import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli

#: abbreviations a cut-off summary ends with
_ABBREV = re.compile(r"(?:\b(?:eqs?|Eqs?|[Ff]igs?|e\.g|i\.e|vs|cf|approx|[Ss]ects?|no|No|Tab)"
                     r"|\bet al)\.$")


def _walk(group: click.Group, path: tuple[str, ...] = ()) -> Iterator[
        tuple[tuple[str, ...], click.Command]]:
    for name, cmd in sorted(group.commands.items()):
        yield (*path, name), cmd
        if isinstance(cmd, click.Group):
            yield from _walk(cmd, (*path, name))


COMMANDS = list(_walk(cli))


def _problem(summary: str) -> str | None:
    """Why ``summary`` does not read whole, or None."""
    if not summary.strip():
        return "empty"
    if summary.endswith("..."):
        return "cut with '...'"
    if not summary.endswith("."):
        return "no full stop at the end"
    if _ABBREV.search(summary):
        return "ends with an abbreviation"
    if summary.count("(") != summary.count(")") or summary.count("[") != summary.count("]"):
        return "unbalanced brackets"
    return None


def test_the_checker_catches_main_s_cut_summaries() -> None:
    for cut in ("Parameter design from the robot model (eqs.", "Figs.", "Kinematic "
                "incompatibility (Fig.", "Run the controller daemon: the SYNC-driven loop...",
                "for example, e.g.", ""):
        assert _problem(cut) is not None, cut
    assert _problem("Parameter design from the robot model (eqs. 6-8).") is None


def test_every_command_is_walked() -> None:
    names = {" ".join(p) for p, _ in COMMANDS}
    assert {"design baseline", "design stairs", "plot-stairs", "sim wheel", "tune set",
            "drives scan", "bench sim", "compare stairs", "faults"} <= names
    assert len(names) >= 30


@pytest.mark.parametrize("path,cmd", COMMANDS, ids=lambda v: " ".join(v)
                         if isinstance(v, tuple) else "")
def test_summary_reads_whole(path: tuple[str, ...], cmd: click.Command) -> None:
    assert cmd.help and cmd.help.strip(), f"{' '.join(path)} has no help"
    for limit in (20, 45, 80):  # whatever width the terminal leaves
        summary = cmd.get_short_help_str(limit)
        why = _problem(summary)
        assert why is None, f"{' '.join(path)}: {summary!r}: {why}"


@pytest.mark.parametrize("group", [()] + [p for p, c in COMMANDS if isinstance(c, click.Group)],
                         ids=lambda p: " ".join(p) or "stickslip")
@pytest.mark.parametrize("width", [60, 80, 120])
def test_listed_summaries_in_help_output(group: tuple[str, ...], width: int) -> None:
    """What ``--help`` prints: each listed command with its summary, none cut."""
    r = CliRunner().invoke(cli, [*group, "--help"], terminal_width=width)
    assert r.exit_code == 0, r.output
    listing = r.output.split("Commands:\n", 1)[1]
    entries: dict[str, str] = {}
    name = ""
    for line in listing.splitlines():
        m = re.match(r"^  (\S+)\s+(.*)$", line)
        if m:
            name = m.group(1)
            entries[name] = m.group(2).strip()
        elif line.strip() and name:
            entries[name] += " " + line.strip()  # a wrapped summary
    node: click.Command = cli
    for part in group:
        assert isinstance(node, click.Group)
        node = node.commands[part]
    assert isinstance(node, click.Group)
    assert set(entries) == set(node.commands)
    for n, summary in entries.items():
        assert _problem(summary) is None, (group, n, summary)
        # the whole summary is there (wrapping may break a line at a space or a hyphen)
        assert re.sub(r"\s", "", summary) == re.sub(r"\s", "", node.commands[n]
                                                     .get_short_help_str()), (group, n)
