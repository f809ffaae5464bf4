"""Starting the cross-process system: transport choice and ``stickslip`` child processes.

Used by ``stickslip demo``, ``stickslip bench loop`` and the hardware-in-the-loop tests.
Children inherit the network namespace of their parent, so a caller that needs
``udp_multicast`` enters a private namespace first (``ensure_transport``) and then
starts the daemon, the emulator and the logger as its children.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stickslip_fw.shell.bus import DEFAULT_UDP_CHANNEL as UDP_CHANNEL



@dataclass(frozen=True)
class Transport:
    """Which bus the processes share."""

    interface: str  # socketcan | udp_multicast | lockstep
    channel: str
    reason: str


def choose_transport(prefer: str = "auto") -> Transport:
    """vcan0 if the kernel has it, else udp_multicast in a private namespace, else lockstep.

    ``prefer`` = auto | socketcan | udp_multicast | lockstep.
    """
    from stickslip_fw.shell.bus import in_private_netns, kernel_has_can

    from .netns import REEXEC_ENV, can_make_netns

    have_vcan = kernel_has_can() and Path("/sys/class/net/vcan0").exists()
    if prefer in ("auto", "socketcan") and have_vcan:
        return Transport("socketcan", "vcan0", "SocketCAN vcan0 is present")
    if prefer == "socketcan":
        raise RuntimeError("socketcan requested but the kernel has no CAN / no vcan0 "
                           "(sudo modprobe vcan; sudo ip link add dev vcan0 type vcan)")
    if prefer in ("auto", "udp_multicast"):
        if in_private_netns():
            made = "that stickslip created" if os.environ.get(REEXEC_ENV) else "it runs in"
            return Transport("udp_multicast", UDP_CHANNEL,
                             f"no vcan0; udp_multicast inside the private network namespace {made}")
        if can_make_netns():
            return Transport("udp_multicast", UDP_CHANNEL,
                             "no vcan0; udp_multicast inside a private network namespace "
                             "(re-executing there)")
        if prefer == "udp_multicast":
            raise RuntimeError("udp_multicast needs a private network namespace, and none can "
                               "be created here (need root or unprivileged user namespaces)")
    return Transport("lockstep", "in-process",
                     "no vcan0 and no private network namespace: in-process lockstep instead")


def ensure_transport(t: Transport) -> None:
    """For udp_multicast outside a private namespace, re-exec this process inside one."""
    if t.interface != "udp_multicast":
        return
    from stickslip_fw.shell.bus import in_private_netns

    from .netns import reexec_in_private_netns

    if not in_private_netns():
        sys.stdout.flush()
        sys.stderr.flush()
        reexec_in_private_netns()


def stickslip_cmd(*args: str) -> list[str]:
    """Command line running ``stickslip ARGS`` with this interpreter."""
    return [sys.executable, "-m", "stickslip_cli", *args]


class Child:
    """A ``stickslip`` child process with its stdout/stderr captured to files."""

    def __init__(self, name: str, args: list[str], workdir: Path,
                 prefix: list[str] | None = None) -> None:
        self.name = name
        self.stdout_path = workdir / f"{name}.out"
        self.stderr_path = workdir / f"{name}.err"
        self._out = open(self.stdout_path, "wb")  # noqa: SIM115 - closed in wait()
        self._err = open(self.stderr_path, "wb")  # noqa: SIM115
        self.proc = subprocess.Popen([*(prefix or []), *stickslip_cmd(*args)], stdout=self._out,
                                     stderr=self._err, start_new_session=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig: int = signal.SIGTERM) -> None:
        if self.alive():
            self.proc.send_signal(sig)

    def wait(self, timeout: float = 10.0) -> int:
        """Wait for exit (SIGKILL after ``timeout``); returns the exit code."""
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self._out.close()
        self._err.close()
        return rc

    def stop(self, timeout: float = 10.0) -> int:
        self.signal(signal.SIGTERM)
        return self.wait(timeout)

    def stderr_tail(self, n: int = 5) -> str:
        try:
            lines = self.stderr_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])


def cpu_hogs(n: int) -> list[subprocess.Popen[bytes]]:
    """Start ``n`` busy-loop processes (ordinary scheduling) as CPU load."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                             start_new_session=True) for _ in range(n)]


def stop_all(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    for p in procs:
        p.wait()


def run_system(t: Transport, workdir: Path, duration: float, log_path: Path,
               config: Path | None = None, daemon_args: Sequence[str] = (),
               emu_prefix: list[str] | None = None,
               progress: Callable[[float], None] | None = None) -> tuple[dict[str, Any],
                                                                        dict[str, Any]]:
    """Logger, emulator and daemon as three processes on ``t``; (daemon, emulator) summaries.

    The logger and the emulator start first (1 s to bind), then the daemon runs
    ``duration`` [s] with ``daemon_args``; then the emulator and the logger are stopped.
    ``progress(elapsed)`` is called about 4 times a second while the daemon runs.
    RuntimeError (with the child's last stderr lines) if any of them fails.
    """
    import json

    bus = ["--interface", t.interface, "--channel", t.channel]
    cfg = ["--config", str(config)] if config is not None else []
    emu_json, run_json = workdir / "emulate.json", workdir / "run.json"
    children: list[Child] = []
    try:
        logger = Child("log", ["log", str(log_path), *bus, "--force"], workdir)
        emu = Child("emulate", ["emulate", *cfg, *bus, "--stats-json", str(emu_json), "--force"],
                    workdir, prefix=emu_prefix)
        children += [logger, emu]
        time.sleep(1.0)  # let both bind before the daemon's first SYNC
        for c in children:
            if not c.alive():
                raise RuntimeError(f"{c.name} exited early: {c.stderr_tail()}")
        daemon = Child("run", ["run", *cfg, *bus, "--duration", str(duration),
                               "--stats-json", str(run_json), "--force", *daemon_args], workdir)
        children.append(daemon)
        t0 = time.monotonic()
        while daemon.alive() and time.monotonic() - t0 < duration + 60:
            if progress is not None:
                progress(time.monotonic() - t0)
            time.sleep(0.25)
        rc = daemon.wait()
        if rc != 0:
            raise RuntimeError(f"daemon exited {rc}: {daemon.stderr_tail()}")
        time.sleep(0.3)  # the last frames reach the logger
        if emu.stop() != 0:
            raise RuntimeError(f"emulator failed: {emu.stderr_tail()}")
        if logger.stop() != 0:
            raise RuntimeError(f"logger failed: {logger.stderr_tail()}")
    finally:
        for c in children:
            if c.alive():
                c.proc.kill()
                c.wait()
    return json.loads(run_json.read_text()), json.loads(emu_json.read_text())
