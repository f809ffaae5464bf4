"""Private network namespace helpers (stickslip_fw.runtime.netns)."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from stickslip_fw.runtime import netns
from stickslip_fw.runtime.bus import in_private_netns

NETNS_OK = netns.can_make_netns()
needs_netns = pytest.mark.skipif(
    not NETNS_OK, reason="cannot create a network namespace here (need root or user namespaces)"
)


def test_cmd_shape() -> None:
    full = netns.enter_private_netns_cmd(["python", "-c", "print('a b')"], unprivileged=False)
    host_ino = os.stat("/proc/self/ns/net").st_ino
    assert full[:2] == ["env", f"{netns.HOST_NETNS_ENV}={host_ino}"]
    cmd = full[2:]
    assert os.path.basename(cmd[0]) == "unshare"
    assert cmd[1:3] == ["-n", "--"]
    assert cmd[3:5] == ["sh", "-c"]
    assert "ip link set lo up" in cmd[5] and "ip route add 224.0.0.0/4 dev lo" in cmd[5]
    assert cmd[6:] == ["sh", "python", "-c", "print('a b')"]  # argv is passed verbatim
    assert netns.enter_private_netns_cmd(["x"], unprivileged=True)[3] == "-rn"
    with pytest.raises(ValueError):
        netns.enter_private_netns_cmd([])


CHILD = textwrap.dedent(
    """
    import json, subprocess
    from stickslip_fw.runtime.bus import netns_status
    from stickslip_fw.runtime.netns import setup_loopback_multicast
    with open("/proc/self/net/dev") as f:
        ifaces = [l.split(":")[0].strip() for l in f.read().splitlines()[2:]]
    setup_loopback_multicast()  # idempotent inside the namespace
    out = {
        "ifaces": ifaces,
        "link": subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout,
        "route": subprocess.run(["ip", "route", "show", "224.0.0.0/4"],
                                capture_output=True, text=True).stdout,
        "status": netns_status(),
        "ns": __import__("os").stat("/proc/self/ns/net").st_ino,
    }
    print(json.dumps(out))
    """
)


@needs_netns
def test_child_sees_only_lo_and_the_route() -> None:
    cmd = netns.enter_private_netns_cmd([sys.executable, "-c", CHILD])
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["ifaces"] == ["lo"]
    links = [line.split(":")[1].strip() for line in out["link"].splitlines()]
    assert links == ["lo"]
    assert "UP" in out["link"]
    assert out["route"].split()[:3] == ["224.0.0.0/4", "dev", "lo"]
    assert out["status"][0] is True, out["status"]
    assert out["ns"] != os.stat("/proc/self/ns/net").st_ino


@needs_netns
def test_reexec_enters_namespace() -> None:
    script = textwrap.dedent(
        """
        import logging, sys
        from stickslip_fw.runtime.netns import reexec_in_private_netns
        from stickslip_fw.runtime.bus import in_private_netns
        reexec_in_private_netns()
        print("private" if in_private_netns() else "main", sys.argv[1:])
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", script, "arg1"], capture_output=True, text=True, timeout=20
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "private ['arg1']"


def test_setup_refuses_in_main_namespace(monkeypatch: pytest.MonkeyPatch) -> None:
    if in_private_netns():
        pytest.skip("pytest itself runs inside a private network namespace")

    def no_run(*a: object, **k: object) -> None:
        raise AssertionError("must not run ip in the machine's namespace")

    monkeypatch.setattr(netns.subprocess, "run", no_run)
    with pytest.raises(netns.NetnsError, match="refusing"):
        netns.setup_loopback_multicast()


@needs_netns
def test_orphaned_child_still_proves_its_namespace(tmp_path: Path) -> None:
    """A child whose parent exited (reparented to init) is still known to be private."""
    out = tmp_path / "status.txt"
    code = ("import time; time.sleep(0.5); from stickslip_fw.runtime.bus import netns_status; "
            f"open({str(out)!r}, 'w').write(repr(netns_status()))")
    inner = netns.enter_private_netns_cmd([sys.executable, "-c", code])
    # sh backgrounds the namespaced child and exits at once: the child is orphaned
    subprocess.run(["sh", "-c", " ".join(shlex.quote(a) for a in inner) + " &"], check=True)
    for _ in range(100):
        if out.exists() and out.read_text():
            break
        time.sleep(0.05)
    assert out.read_text().startswith("(True,"), out.read_text()


def test_unshare_flags_follow_the_user(monkeypatch: pytest.MonkeyPatch) -> None:
    """-n as root, -rn (user namespace) otherwise: for the commands and for the probe."""
    monkeypatch.setattr(netns.os, "geteuid", lambda: 1000)
    assert netns.unshare_flags() == "-rn"
    assert netns.enter_private_netns_cmd(["x"])[3] == "-rn"
    monkeypatch.setattr(netns.os, "geteuid", lambda: 0)
    assert netns.unshare_flags() == "-n"
    assert netns.enter_private_netns_cmd(["x"])[3] == "-n"
    assert netns.unshare_flags(unprivileged=True) == "-rn"
    probed: list[list[str]] = []

    def fake_run(cmd: list[str], **kw: object) -> subprocess.CompletedProcess[bytes]:
        probed.append(cmd)
        return subprocess.CompletedProcess(cmd, 0, b"", b"")

    monkeypatch.setattr(netns.subprocess, "run", fake_run)
    monkeypatch.setattr(netns.shutil, "which", lambda name: f"/usr/bin/{name}")
    netns._probe.cache_clear()
    try:
        monkeypatch.setattr(netns.os, "geteuid", lambda: 1000)
        assert netns.can_make_netns() is True
        monkeypatch.setattr(netns.os, "geteuid", lambda: 0)
        assert netns.can_make_netns() is True
    finally:
        netns._probe.cache_clear()
    assert [c[3] for c in probed] == ["-rn", "-n"]


def test_safety_tests_run_unprivileged_with_unshare_rn(monkeypatch: pytest.MonkeyPatch) -> None:
    """tests/test_safety.py's process tests need a namespace, not root: as a non-root user
    where user namespaces work they run, under ``unshare -rn``."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_safety", Path(__file__).with_name(
        "test_safety.py"))
    assert spec is not None and spec.loader is not None
    safety = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(safety)
    monkeypatch.setattr(netns.os, "geteuid", lambda: 1000)
    monkeypatch.setattr(safety, "can_make_netns", lambda: True)
    assert safety.no_private_netns() is None
    cmd = safety.enter_private_netns_cmd(["python", "-c", "driver"])
    assert os.path.basename(cmd[2]) == "unshare" and cmd[3] == "-rn"
    monkeypatch.setattr(safety, "can_make_netns", lambda: False)
    assert "user namespaces" in str(safety.no_private_netns())
