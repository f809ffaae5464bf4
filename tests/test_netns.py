"""Private network namespace helpers (stickslip_cli.netns)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from stickslip_cli import netns
from stickslip_fw.shell.bus import in_private_netns

NETNS_OK = netns.can_make_netns()
needs_netns = pytest.mark.skipif(
    not NETNS_OK, reason="cannot create a network namespace here (need root or user namespaces)"
)


def test_cmd_shape() -> None:
    cmd = netns.enter_private_netns_cmd(["python", "-c", "print('a b')"], unprivileged=False)
    assert os.path.basename(cmd[0]) == "unshare"
    assert cmd[1:3] == ["-n", "--"]
    assert cmd[3:5] == ["sh", "-c"]
    assert "ip link set lo up" in cmd[5] and "ip route add 224.0.0.0/4 dev lo" in cmd[5]
    assert cmd[6:] == ["sh", "python", "-c", "print('a b')"]  # argv is passed verbatim
    assert netns.enter_private_netns_cmd(["x"], unprivileged=True)[1] == "-rn"
    with pytest.raises(ValueError):
        netns.enter_private_netns_cmd([])


CHILD = textwrap.dedent(
    """
    import json, subprocess
    from stickslip_fw.shell.bus import netns_status
    from stickslip_cli.netns import setup_loopback_multicast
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
        from stickslip_cli.netns import reexec_in_private_netns
        from stickslip_fw.shell.bus import in_private_netns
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
