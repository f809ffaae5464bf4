"""Progress through tqdm, never past its total on a terminal."""

from __future__ import annotations

import io
import re
import sys

import pytest
from stickslip_cli.common import Progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _last_frame(text: str) -> str:
    return re.split(r"[\r\n]", text.rstrip("\n"))[-1] if text else ""


def _tty(monkeypatch: pytest.MonkeyPatch) -> _Tty:
    """stderr as a terminal (set inside the test: pytest's capture resets it after fixtures)."""
    s = _Tty()
    monkeypatch.setattr(sys, "stderr", s)
    return s


def test_progress_is_tqdm_and_never_overruns(monkeypatch: pytest.MonkeyPatch) -> None:
    tty = _tty(monkeypatch)
    p = Progress("sim", unit="s")
    for done in (0.5, 1.0, 2.5, 3.0):  # a caller reporting past the end (the old "2.5/2 s")
        p(done, 2.0)
    p.close()
    out = tty.getvalue()
    assert p._bar is not None and type(p._bar).__module__.startswith("tqdm")
    assert "2.5/2" not in out and "3.0/2" not in out
    assert "2.0/2.0 s" in _last_frame(out) and "100%" in _last_frame(out)


def test_progress_integer_counts(monkeypatch: pytest.MonkeyPatch) -> None:
    tty = _tty(monkeypatch)
    p = Progress("fig8 grid")
    for i in range(1, 5):
        p(i, 4)
    assert "4/4" in tty.getvalue() and "fig8 grid" in tty.getvalue()
    p(5, 4)  # after the end: nothing more
    assert "5/4" not in tty.getvalue()


def test_progress_off_when_not_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    s = io.StringIO()
    monkeypatch.setattr(sys, "stderr", s)
    p = Progress("x")
    p(1, 2)
    p(2, 2)
    assert s.getvalue() == ""


def test_progress_without_total(monkeypatch: pytest.MonkeyPatch) -> None:
    tty = _tty(monkeypatch)
    p = Progress("climb", unit="s wall")
    p(1.25, None)
    p.close()
    assert "1.2 s wall" in tty.getvalue() or "1.3 s wall" in tty.getvalue()


def test_progress_write_keeps_the_bar(monkeypatch: pytest.MonkeyPatch) -> None:
    tty = _tty(monkeypatch)
    p = Progress("bench loop [configurations]")
    p(1, 4)
    p.write("bench loop: RT on, 2 CPU hogs, 60 s")
    p(4, 4)
    out = tty.getvalue()
    assert "bench loop: RT on, 2 CPU hogs, 60 s\n" in out and "4/4" in out
