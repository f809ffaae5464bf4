"""docs/bring-up.md matches the tools: its step-10 commands run against the emulator in the
guide's order and print what the guide shows; every ``stickslip drives`` command the guide
writes parses."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import click
import pytest
from stickslip_cli import cmd_drives
from test_drives_cli import Slaves, run

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "bring-up.md"
_BUS = {"-i", "-c", "-b", "--interface", "--channel", "--bitrate"}


def _blocks(text: str, lang: str) -> list[list[str]]:
    """The fenced ``lang`` blocks of ``text``, each as its lines (indent removed)."""
    out: list[list[str]] = []
    cur: list[str] | None = None
    kind, ind = "", 0
    for ln in text.splitlines():
        st = ln.strip()
        if cur is None and st.startswith("```"):
            cur, kind, ind = [], st[3:], len(ln) - len(ln.lstrip())
        elif cur is not None and st == "```":
            if kind == lang:
                out.append(cur)
            cur = None
        elif cur is not None:
            cur.append(ln[ind:])
    return out


def _step10() -> str:
    text = GUIDE.read_text()
    a = text.index("\n10. Identity, parameters and NMT")
    return text[a:text.index("\n### The commands at a glance", a)]


def _args(line: str) -> tuple[list[str], str | None]:
    """``$ stickslip drives ARGS [bus options] [> FILE]`` -> (ARGS without the bus options,
    FILE or None)."""
    words = shlex.split(line[2:].split("  #")[0])
    assert words[:2] == ["stickslip", "drives"], line
    words, out = words[2:], None
    if ">" in words:
        k = words.index(">")
        words, out = words[:k], words[k + 1]
    args, skip = [], False
    for w in words:
        if skip:
            skip = False
        elif w in _BUS:
            skip = True
        else:
            args.append(w)
    return args, out


def _matches(expected: list[str], got: list[str]) -> bool:
    """``got`` is ``expected`` where a ``...`` line stands for any lines."""
    pat = "\n".join(".*" if ln.strip() == "..." else re.escape(ln) for ln in expected)
    return re.fullmatch(pat, "\n".join(got), re.S) is not None


def test_the_guide_step_10_commands_print_what_it_shows(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    step = _step10()
    consoles = _blocks(step, "console")
    assert len(consoles) == 2
    s = Slaves((1, 2), heartbeat_ms=100)  # the emulator's default heartbeat, as `emulate`
    ran = 0
    try:
        for block in consoles:
            k = 0
            while k < len(block):
                line = block[k]
                assert line.startswith("$ stickslip drives "), line
                expected = []
                k += 1
                while k < len(block) and not block[k].startswith("$ "):
                    expected.append(block[k])
                    k += 1
                args, out_file = _args(line)
                code, out = run(s, *args)
                ran += 1
                assert (code == 1) == any(e.startswith("Error:") for e in expected), \
                    (line, out)
                if out_file is not None:
                    Path(out_file).write_text(out)
                    assert not expected
                else:
                    assert _matches(expected, out.splitlines()), (line, out)
        # the TOML excerpt is the head of the dump file the guide's command wrote
        (toml,) = _blocks(step, "toml")
        dumped = Path("node2.toml").read_text().splitlines()
        assert _matches(toml, dumped), dumped[:8]
    finally:
        s.close()
    assert ran == 12


def test_every_drives_command_in_the_guide_parses(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    for name in ("node2.toml", "robot.toml"):
        (tmp_path / name).write_text("")
    text = GUIDE.read_text()
    lines = [ln.strip() for b in _blocks(text, "console") for ln in b
             if ln.strip().startswith("$ stickslip drives ")]
    assert len(lines) >= 20
    for line in lines:
        args, _ = _args(line.replace("$ n ", "$ 1 ").replace("$n", "1"))
        sub = cmd_drives.drives.get_command(click.Context(cmd_drives.drives), args[0])
        assert sub is not None, line
        try:
            sub.make_context(args[0], args[1:])
        except click.ClickException as exc:  # pragma: no cover - the failure message
            pytest.fail(f"{line}: {exc.format_message()}")
    # the at-a-glance list names every command there is, and only those
    (glance,) = [b for b in _blocks(text, "") if b and b[0].startswith("stickslip drives")]
    named = {ln.split()[2] for ln in glance}
    assert named == set(cmd_drives.drives.commands)
