"""The one SIGTERM/SIGINT handling (stickslip_fw.runtime.stop) and its users in the CLI."""

from __future__ import annotations

import os
import signal
import threading

from stickslip_fw.runtime.stop import (
    STOP_SIGNALS,
    EarlySignals,
    Stoppable,
    install_stop_handlers,
    stop_on_signals,
    stop_signals,
)


def _handlers() -> dict[int, object]:
    return {s: signal.getsignal(s) for s in STOP_SIGNALS}


def test_stop_signals_calls_back_with_the_name_and_restores() -> None:
    before = _handlers()
    seen: list[str] = []
    with stop_signals(seen.append):
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
    assert seen == ["SIGTERM", "SIGINT"]
    assert _handlers() == before


def test_off_the_main_thread_nothing_is_installed() -> None:
    before = _handlers()
    out: dict[str, object] = {}

    def worker() -> None:
        try:
            out["old"] = install_stop_handlers(lambda name: None)
            early = EarlySignals()  # used to raise ValueError off the main thread
            early.restore()
            with stop_on_signals() as ev:
                out["set"] = ev.is_set()
        except Exception as exc:  # reported below
            out["exc"] = exc

    th = threading.Thread(target=worker)
    th.start()
    th.join(10)
    assert "exc" not in out, out.get("exc")
    assert out["old"] == {} and out["set"] is False
    assert _handlers() == before


def test_users_share_it() -> None:
    before = _handlers()

    class Loop(Stoppable):
        pass

    loop = Loop()
    old = loop._install_signals()
    os.kill(os.getpid(), signal.SIGTERM)
    loop._restore_signals(old)
    assert loop._stop and loop.stop_reason == "SIGTERM"

    early = EarlySignals()
    os.kill(os.getpid(), signal.SIGINT)  # before the loop exists: remembered
    target = Loop()
    early.forward_to(target)
    early.restore()
    assert early.received == "SIGINT" and target.stop_reason == "SIGINT"

    with stop_on_signals() as ev:
        os.kill(os.getpid(), signal.SIGTERM)
        assert ev.is_set()
    assert _handlers() == before
