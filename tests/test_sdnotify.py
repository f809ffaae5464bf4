"""Systemd Type=notify with READY and WATCHDOG from the control loop, no
interface bounce on restart, documentation installed with the package."""

from __future__ import annotations

import socket
import threading
import time
import tomllib
import uuid
from pathlib import Path

import can
from stickslip_fw.config import default_config
from stickslip_fw.runtime.daemon import Daemon
from stickslip_fw.runtime.sdnotify import SdNotifier

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "deploy" / "stickslip.service"


def _listener(tmp_path: Path) -> tuple[socket.socket, str]:
    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(0.0)
    return s, path


def _received(s: socket.socket) -> list[str]:
    out = []
    while True:
        try:
            out.append(s.recv(4096).decode())
        except BlockingIOError:
            return out


def test_notifier_protocol(tmp_path: Path) -> None:
    s, path = _listener(tmp_path)
    n = SdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"})
    assert n.enabled and n.watchdog_ns == 50_000_000
    assert n.ready("ok")
    assert n.tick(0) and not n.tick(10_000_000) and n.tick(50_000_000)
    assert n.stopping()
    assert _received(s) == ["READY=1\nSTATUS=ok", "WATCHDOG=1", "WATCHDOG=1", "STOPPING=1"]
    assert not SdNotifier({}).enabled and not SdNotifier({}).ready()
    assert SdNotifier({"NOTIFY_SOCKET": "@abstract-x"}).address == "\0abstract-x"
    gone = SdNotifier({"NOTIFY_SOCKET": str(tmp_path / "nobody")})
    assert not gone.ready() and gone.errors == 1  # counted, never raised


def test_daemon_sends_ready_and_watchdog_from_its_loop(tmp_path: Path) -> None:
    s, path = _listener(tmp_path)
    notifier = SdNotifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "40000"})  # every 20 ms
    bus = can.Bus(interface="virtual", channel=f"sdnotify-{uuid.uuid4().hex}")
    # read while the daemon runs, as systemd does: the kernel queues at most
    # net.unix.max_dgram_qlen (10 here) datagrams, and a 12th (STOPPING) would be refused
    got: list[str] = []
    done = threading.Event()

    def reader() -> None:
        while not done.is_set():
            got.extend(_received(s))
            time.sleep(0.002)

    th = threading.Thread(target=reader)
    th.start()
    try:
        d = Daemon(default_config(), bus, rt=False, notifier=notifier)
        summ = d.run(0.2)
    finally:
        done.set()
        th.join()
        bus.shutdown()
    got.extend(_received(s))
    assert notifier.errors == 0
    assert got[0].startswith("READY=1\nSTATUS=running: 6 wheels")
    wd = [g for g in got if g == "WATCHDOG=1"]
    # one ping per 20 ms of the loop's clock, from the ticks (a loaded host skips some): at
    # most one per two deadlines after the first, and at least one
    grid = summ["ticks"] + summ["skipped"]  # the 20 deadlines of 0.2 s
    assert 1 <= len(wd) <= (grid + 1) // 2 + 1, (got, summ["ticks"], summ["skipped"])
    assert got[-1].startswith("STOPPING=1")


def test_unit_is_notify_with_watchdog_and_no_bounce() -> None:
    text = UNIT.read_text()
    keys = [ln.split("=", 1) for ln in text.splitlines() if "=" in ln and not ln.startswith("#")]
    kv: dict[str, list[str]] = {}
    for k, v in keys:
        kv.setdefault(k.strip(), []).append(v.strip())
    assert kv["Type"] == ["notify"] and kv["NotifyAccess"] == ["main"]
    assert kv["WatchdogSec"] and kv["WatchdogSec"][0].endswith("s")
    assert not any("link set can0 down" in v for v in kv.get("ExecStartPre", []))
    assert "stickslip-can0.service" in kv["Requires"]
    can0 = (ROOT / "deploy" / "stickslip-can0.service").read_text()
    assert "Type=oneshot" in can0 and "RemainAfterExit=yes" in can0
    assert "set can0 down" not in can0


def test_unit_documentation_is_installed_with_the_package() -> None:
    doc = next(v for ln in UNIT.read_text().splitlines() if ln.startswith("Documentation=")
               for v in [ln.split("=", 1)[1]])
    assert doc.startswith("file:///opt/stickslip/.venv/share/doc/stickslip/")
    name = doc.rsplit("/", 1)[1]
    py = tomllib.loads((ROOT / "pyproject.toml").read_text())
    files = py["tool"]["setuptools"]["data-files"]["share/doc/stickslip"]
    assert "docs/*.md" in files and (ROOT / "docs" / name).exists()
