"""Private network namespaces for cross-process udp_multicast CAN (demo, CLI, tests).

A fresh namespace (``unshare -n``; ``unshare -rn`` without root where user namespaces are
allowed) has only a down ``lo``. We bring ``lo`` up and route 224.0.0.0/4 to it, so multicast
CAN frames stay inside the namespace. Children inherit the namespace: enter it once, then start
the daemon, the emulator and the logger as children.
"""

from __future__ import annotations

import functools
import logging
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence

from stickslip_fw.runtime.bus import HOST_NETNS_ENV, in_private_netns, netns_status

__all__ = [
    "MULTICAST_ROUTE",
    "NetnsError",
    "can_make_netns",
    "enter_private_netns_cmd",
    "reexec_in_private_netns",
    "setup_loopback_multicast",
    "unshare_flags",
]

log = logging.getLogger(__name__)

MULTICAST_ROUTE = "224.0.0.0/4"
REEXEC_ENV = "STICKSLIP_NETNS_REEXEC"
_SETUP = f'ip link set lo up && ip route add {MULTICAST_ROUTE} dev lo && exec "$@"'


class NetnsError(RuntimeError):
    """A private network namespace cannot be created or set up."""


def unshare_flags(unprivileged: bool | None = None) -> str:
    """The ``unshare`` flags of a private network namespace: ``-n`` as root, ``-rn`` (a user
    namespace too, mapping this user to root inside it) otherwise.

    ``unprivileged`` forces the choice; default: from the effective user id. The one place
    that choice is made (commands, probe, tests).
    """
    if unprivileged is None:
        unprivileged = os.geteuid() != 0
    return "-rn" if unprivileged else "-n"


def enter_private_netns_cmd(argv: Sequence[str], *, unprivileged: bool | None = None) -> list[str]:
    """Command line that runs ``argv`` in a new network namespace with lo up and the route.

    ``unprivileged`` selects ``unshare -rn`` (a user namespace too); default: when not root
    (:func:`unshare_flags`).
    """
    if not argv:
        raise ValueError("argv must not be empty")
    unshare = shutil.which("unshare") or "unshare"
    # tell the child which namespace it came from, so it can prove it is in another one
    # even when its parent has exited (see stickslip_fw.runtime.bus.netns_status)
    host = f"{HOST_NETNS_ENV}={os.stat('/proc/self/ns/net').st_ino}"
    return ["env", host, unshare, unshare_flags(unprivileged), "--", "sh", "-c", _SETUP,
            "sh", *argv]


@functools.lru_cache(maxsize=2)
def _probe(flags: str) -> bool:
    try:
        r = subprocess.run(
            enter_private_netns_cmd(["true"], unprivileged=flags == "-rn"),
            capture_output=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return False
    if r.returncode != 0:
        log.debug("private netns probe failed: %s", r.stderr.decode(errors="replace").strip())
    return r.returncode == 0


def can_make_netns() -> bool:
    """True if a private namespace with lo up and the multicast route can be made here.

    Needs ``unshare`` and ``ip``; tries the real setup once (``true`` as the payload; cached),
    as root with ``unshare -n``, otherwise with ``unshare -rn`` (:func:`unshare_flags`). Sends
    nothing. The one probe of the project: the transport chooser and the tests use it.
    """
    if not shutil.which("unshare") or not shutil.which("ip"):
        return False
    return _probe(unshare_flags())


def setup_loopback_multicast() -> None:
    """Inside a fresh private namespace: bring lo up and route 224.0.0.0/4 to it (idempotent).

    Raises:
        NetnsError: if this process is not in a private loopback-only namespace (we never
            touch the machine's routing table) or ``ip`` fails.
    """
    private, why = netns_status()
    if not private:
        raise NetnsError(f"refusing to change routes outside a private network namespace: {why}")
    ip = shutil.which("ip") or "ip"
    for cmd in (
        [ip, "link", "set", "lo", "up"],
        [ip, "route", "replace", MULTICAST_ROUTE, "dev", "lo"],
    ):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=5)
        if r.returncode != 0:
            raise NetnsError(f"{' '.join(cmd)} failed: {r.stderr.strip()}")


def reexec_in_private_netns(argv: Sequence[str] | None = None) -> None:
    """Return if already in a private namespace; otherwise ``exec`` argv inside a new one.

    ``argv`` defaults to this Python process as it was started (``sys.executable`` plus
    ``sys.orig_argv[1:]``, so ``-m``/``-c`` invocations work). Raises
    :class:`NetnsError` if no namespace can be made, or if a re-exec already happened and the
    process is still not private (no exec loop).
    """
    if in_private_netns():
        return
    if os.environ.get(REEXEC_ENV):
        raise NetnsError(f"re-executed but still not in a private namespace: {netns_status()[1]}")
    if not can_make_netns():
        raise NetnsError("cannot create a private network namespace (need root or user namespaces)")
    args = list(argv) if argv is not None else [sys.executable, *sys.orig_argv[1:]]
    cmd = enter_private_netns_cmd(args)
    log.info("re-executing in a private network namespace: %s", cmd)
    os.environ[REEXEC_ENV] = "1"
    os.execvp(cmd[0], cmd)
