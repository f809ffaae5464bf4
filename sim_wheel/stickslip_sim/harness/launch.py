"""Starting the cross-process system: transport choice and the child processes.

Used by ``stickslip demo``, ``stickslip bench loop``, the soak, the fault matrix and the
hardware-in-the-loop tests. The children are the library entry points, never the CLI:
:func:`daemon_cmd` (``python -m stickslip_fw.runtime``), :func:`emulator_cmd`
(``python -m stickslip_sim.emulate``) and :func:`logger_cmd`
(``python -m stickslip_fw.buslog``), each with its options as one JSON object (the keyword
arguments of :func:`stickslip_fw.runtime.entry.daemon_main`,
:func:`stickslip_sim.emulate.emulator_main`,
:func:`stickslip_fw.buslog.record.logger_main`). Children inherit the network namespace of
their parent, so a caller that needs ``udp_multicast`` enters a private namespace first
(``ensure_transport``) and then starts the daemon, the emulator and the logger as its
children.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stickslip_fw.runtime.bus import DEFAULT_UDP_CHANNEL as UDP_CHANNEL


@dataclass(frozen=True)
class Transport:
    """Which bus the processes share."""

    interface: str  # socketcan | udp_multicast | lockstep
    channel: str
    reason: str


def _have_vcan0() -> bool:
    from stickslip_fw.runtime.bus import kernel_has_can

    return kernel_has_can() and Path("/sys/class/net/vcan0").exists()


#: the buses a demo or a bench may play drives and torque commands on: never a real bus
TRANSPORTS = ("auto", "socketcan", "udp_multicast", "lockstep")


def choose_transport(prefer: str = "auto", channel: str | None = None) -> Transport:
    """vcan0 if the kernel has it, else udp_multicast in a private namespace, else lockstep.

    ``prefer`` = auto | socketcan | udp_multicast | lockstep (python-can's interface names
    and the in-process lockstep); ``channel``: socketcan's (a virtual ``vcan*`` only: the
    demo's emulator and daemon would command a real bus's drives) or udp_multicast's group.
    Any other interface is a ValueError. The project's one transport chooser (demo, bench
    loop, soak); the namespace probe is :func:`stickslip_fw.runtime.netns.can_make_netns`.
    """
    from stickslip_fw.runtime.bus import in_private_netns
    from stickslip_fw.runtime.netns import REEXEC_ENV, can_make_netns

    if prefer not in TRANSPORTS:
        raise ValueError(f"interface {prefer!r}: the demo plays six drives and their torque "
                         f"commands, so only a bus of its own: {', '.join(TRANSPORTS)} "
                         "(socketcan on a vcan* channel)")
    if channel is not None and prefer not in ("socketcan", "udp_multicast"):
        raise ValueError(f"channel {channel!r}: needs -i socketcan or -i udp_multicast")
    if prefer == "socketcan" and channel is not None:
        from stickslip_fw.runtime.bus import kernel_has_can

        if not channel.startswith("vcan"):
            raise ValueError(f"channel {channel!r}: not a virtual CAN (vcan*); the demo never "
                             "plays drives on a real bus")
        if not (kernel_has_can() and Path(f"/sys/class/net/{channel}").exists()):
            raise RuntimeError(f"socketcan {channel} requested but it does not exist "
                               f"(sudo modprobe vcan; sudo ip link add dev {channel} type "
                               "vcan)")
        return Transport("socketcan", channel, f"SocketCAN {channel}, as asked")
    have_vcan = _have_vcan0()
    if prefer in ("auto", "socketcan") and have_vcan:
        return Transport("socketcan", "vcan0", "SocketCAN vcan0 is present")
    if prefer == "socketcan":
        raise RuntimeError("socketcan requested but the kernel has no CAN / no vcan0 "
                           "(sudo modprobe vcan; sudo ip link add dev vcan0 type vcan)")
    if prefer in ("auto", "udp_multicast"):
        group = channel or UDP_CHANNEL
        if in_private_netns():
            made = "that stickslip created" if os.environ.get(REEXEC_ENV) else "it runs in"
            return Transport("udp_multicast", group,
                             f"no vcan0; udp_multicast inside the private network namespace {made}")
        if can_make_netns():
            return Transport("udp_multicast", group,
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
    from stickslip_fw.runtime.bus import in_private_netns
    from stickslip_fw.runtime.netns import reexec_in_private_netns

    if not in_private_netns():
        sys.stdout.flush()
        sys.stderr.flush()
        reexec_in_private_netns()


def _entry_cmd(module: str, opts: Mapping[str, Any]) -> list[str]:
    import json

    return [sys.executable, "-m", module,
            json.dumps({k: v for k, v in opts.items() if v is not None}, default=str)]


def daemon_cmd(**opts: Any) -> list[str]:
    """The daemon as a child: ``opts`` are the keyword arguments of
    :func:`stickslip_fw.runtime.entry.daemon_main` (``config``, ``interface``, ``channel``,
    ``duration``, ``controller``, ``trace``, ``stats_json``, ``force``, ``no_rt``, ...; a
    None is left out)."""
    return _entry_cmd("stickslip_fw.runtime", opts)


def emulator_cmd(**opts: Any) -> list[str]:
    """The drive emulator as a child: the keyword arguments of
    :func:`stickslip_sim.emulate.emulator_main` (``plant``, ``until_finish``,
    ``rt_priority``, ``kernel_rx_time``, ``profile``, ``stats_json``, ...)."""
    return _entry_cmd("stickslip_sim.emulate", opts)


def logger_cmd(file: str | Path, **opts: Any) -> list[str]:
    """The bus logger as a child: ``file`` and the keyword arguments of
    :func:`stickslip_fw.buslog.record.logger_main`."""
    return _entry_cmd("stickslip_fw.buslog", {"file": str(file), **opts})


class Child:
    """A child process (``cmd``: its command line, e.g. :func:`daemon_cmd`) with its
    stdout/stderr captured to files; ``prefix`` goes before the command (taskset, chrt)."""

    def __init__(self, name: str, cmd: Sequence[str], workdir: Path,
                 prefix: Sequence[str] | None = None) -> None:
        self.name = name
        self.stdout_path = workdir / f"{name}.out"
        self.stderr_path = workdir / f"{name}.err"
        self._out = open(self.stdout_path, "wb")
        self._err = open(self.stderr_path, "wb")
        self.proc = subprocess.Popen([*(prefix or []), *cmd], stdout=self._out,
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


def kill_remaining(children: Sequence[Child]) -> None:
    """Kill (and reap) every child still running: the clean-up after a failed run."""
    for c in children:
        if c.alive():
            c.proc.kill()
            c.wait()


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


#: The emulated drives run SCHED_FIFO (below the daemon's default 80) where permitted: they
#: stand in for drives that are hardware of their own on a robot, which no other job on the
#: computer can starve (not permitted: a warning, and they run as before)
EMULATOR_RT: Mapping[str, Any] = {"rt_priority": 70}


def run_system(t: Transport, workdir: Path, duration: float, log_path: Path,
               config: Path | None = None, daemon_opts: Mapping[str, Any] | None = None,
               emu_prefix: list[str] | None = None,
               emu_opts: Mapping[str, Any] | None = None,
               progress: Callable[[float], None] | None = None) -> tuple[dict[str, Any],
                                                                        dict[str, Any]]:
    """Logger, emulator and daemon as three processes on ``t``; (daemon, emulator) summaries.

    The logger and the emulator start first (1 s to bind), then the daemon runs
    ``duration`` [s] with ``daemon_opts`` (:func:`daemon_cmd`; ``emu_opts``:
    :func:`emulator_cmd`); then the emulator and the logger are stopped.
    ``progress(elapsed)`` is called about 4 times a second while the daemon runs.
    RuntimeError (with the child's last stderr lines) if any of them fails.
    """
    import json

    bus = {"interface": t.interface, "channel": t.channel, "config": config}
    emu_json, run_json = workdir / "emulate.json", workdir / "run.json"
    children: list[Child] = []
    try:
        logger = Child("log", logger_cmd(log_path, **bus, force=True), workdir)
        emu = Child("emulate", emulator_cmd(**bus, stats_json=emu_json, force=True,
                                            **{**EMULATOR_RT, **(emu_opts or {})}),
                    workdir, prefix=emu_prefix)
        children += [logger, emu]
        time.sleep(1.0)  # let both bind before the daemon's first SYNC
        for c in children:
            if not c.alive():
                raise RuntimeError(f"{c.name} exited early: {c.stderr_tail()}")
        daemon = Child("run", daemon_cmd(**bus, duration=duration, stats_json=run_json,
                                         force=True, **(daemon_opts or {})), workdir)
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
        kill_remaining(children)
    return json.loads(run_json.read_text()), json.loads(emu_json.read_text())


def _udp_bound(pid: int, port: int) -> bool:
    """True if process ``pid`` holds a UDP socket bound to ``port`` (Linux /proc)."""
    inodes = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    try:
        for fd in fd_dir.iterdir():
            try:
                link = os.readlink(fd)
            except OSError:
                continue
            if link.startswith("socket:["):
                inodes.add(link[8:-1])
    except OSError:
        return False
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) > 9 and int(f[1].rsplit(":", 1)[1], 16) == port and f[9] in inodes:
                return True
    return False


def wait_until_listening(t: Transport, child: Child, timeout: float = 30.0) -> None:
    """Until ``child`` has its bus open (udp_multicast: its socket bound; else 1 s).

    RuntimeError if the child exits first or is not listening within ``timeout`` [s].
    """
    if t.interface != "udp_multicast":
        time.sleep(1.0)
        return
    import inspect

    from can.interfaces.udp_multicast import UdpMulticastBus

    port = int(inspect.signature(UdpMulticastBus.__init__).parameters["port"].default)
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if _udp_bound(child.proc.pid, port):
            time.sleep(0.1)  # it joins the group right after binding
            return
        if not child.alive():
            raise RuntimeError(f"{child.name} exited early: {child.stderr_tail()}")
        time.sleep(0.05)
    raise RuntimeError(f"{child.name}: not listening after {timeout:.0f} s: "
                       f"{child.stderr_tail()}")


def wait_for_frames(t: Transport, child: Child, ids: set[int], count: int = 1,
                    timeout: float = 30.0, what: str = "frame") -> float:
    """Listen on ``t`` (receive only) until ``count`` frames with an id of ``ids`` arrive;
    the wait [s]. RuntimeError if ``child`` exits first or they do not come within
    ``timeout`` [s]. The listener is closed before returning; it sends nothing."""
    from stickslip_fw.runtime.bus import open_bus

    bus = open_bus(t.interface, t.channel)  # the transport rules apply (private netns)
    try:
        t0 = time.monotonic()
        seen = 0
        while time.monotonic() - t0 < timeout:
            msg = bus.recv(0.1)
            if msg is not None and msg.arbitration_id in ids:
                seen += 1
                if seen >= count:
                    return time.monotonic() - t0
            if not child.alive():
                raise RuntimeError(f"{child.name} exited early: {child.stderr_tail()}")
        raise RuntimeError(f"{child.name}: {seen} of {count} {what} after {timeout:.0f} s: "
                           f"{child.stderr_tail()}")
    finally:
        bus.shutdown()


def wait_for_heartbeat(t: Transport, child: Child, timeout: float = 30.0) -> None:
    """Listen on ``t`` (receive only) until a drive heartbeat arrives: the emulator is serving.

    RuntimeError if ``child`` (the emulator) exits first or nothing comes within ``timeout``
    [s]. The listener is closed before returning; it sends nothing.
    """
    from stickslip_fw.wire.frames import CanAdapter

    ids = {fc.frame_id for fc in CanAdapter().heartbeat.values()}
    wait_for_frames(t, child, ids, timeout=timeout, what="heartbeat")


def run_climb(t: Transport, workdir: Path, log_path: Path, config: Path | None = None,
              daemon_opts: Mapping[str, Any] | None = None,
              emu_opts: Mapping[str, Any] | None = None, max_wall: float = 150.0,
              progress: Callable[[float], None] | None = None) -> tuple[dict[str, Any],
                                                                       dict[str, Any]]:
    """A stairs climb with logger, emulator and daemon as three processes on ``t``.

    The logger and the emulator (the stairs plant until the finish, plus ``emu_opts``) start
    first; the daemon (``daemon_opts``) starts once the logger records and the emulator
    heartbeats. The emulator ends the run (finish line, stuck, or 120 s of plant time): then
    the daemon is stopped (SIGTERM: zero torque, disable, summary) and then the logger.
    Returns the (daemon, emulator) summaries. RuntimeError (with the child's last stderr
    lines) if a child fails or the climb has not ended after ``max_wall`` [s].
    """
    import json

    bus = {"interface": t.interface, "channel": t.channel, "config": config}
    emu_json, run_json = workdir / "emulate.json", workdir / "run.json"
    children: list[Child] = []
    try:
        logger = Child("log", logger_cmd(log_path, **bus), workdir)
        children.append(logger)
        wait_until_listening(t, logger)  # before anyone sends: no frame missing in the log
        emu = Child("emulate", emulator_cmd(**bus, plant="stairs", until_finish=True,
                                            stats_json=emu_json,
                                            **{**EMULATOR_RT, **(emu_opts or {})}), workdir)
        children.append(emu)
        wait_for_heartbeat(t, emu)
        daemon = Child("run", daemon_cmd(**bus, duration=max_wall, stats_json=run_json,
                                         **(daemon_opts or {})), workdir)
        children.append(daemon)
        t0 = time.monotonic()
        while emu.alive() and time.monotonic() - t0 < max_wall:
            if not daemon.alive():
                raise RuntimeError(f"daemon exited before the climb ended: "
                                   f"{daemon.stderr_tail()}")
            if progress is not None:
                progress(time.monotonic() - t0)
            time.sleep(0.1)
        if emu.alive():
            raise RuntimeError(f"climb not over after {max_wall:.0f} s wall")
        if emu.wait() != 0:
            raise RuntimeError(f"emulator failed: {emu.stderr_tail()}")
        if daemon.stop() != 0:
            raise RuntimeError(f"daemon failed: {daemon.stderr_tail()}")
        time.sleep(0.3)  # the last frames reach the logger
        if logger.stop() != 0:
            raise RuntimeError(f"logger failed: {logger.stderr_tail()}")
    finally:
        kill_remaining(children)
    return json.loads(run_json.read_text()), json.loads(emu_json.read_text())
