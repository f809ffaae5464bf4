"""HIL driver: the CiA 402 bring-up commands against ``stickslip emulate`` as real processes.

Run *inside* the bus environment (a private network namespace for udp_multicast, or
anywhere for vcan0): ``python tests/hil/cia402_tools_driver.py OUT INTERFACE CHANNEL``.

One emulator (``stickslip emulate --profile cia402``) runs throughout. Phase A: ``stickslip
run --profile cia402 --duration 2`` to its own stop; then ``drives get N 0x1001`` and ``drives
get N 0x6041`` for N = 1..6, ``drives set 2 0x6072`` (max torque) with read-back, ``drives jog
2`` beyond that limit and beyond ``[drives] max_torque``, and the limit restored. Phase B: a
second daemon runs; once its SYNC is on the bus, ``drives jog 2`` (to be refused); then the
daemon is stopped by SIGTERM and ``drives status`` reads all six. Phase C: drive 2 renumbered
as an EPOS4 is (``drives node-id 2 9``, ``drives bitrate 2 500``, ``drives nmt reset 2``),
read as node 9 (``drives info 9``, ``drives get 9 0x2001``) while node 2 is silent, then
back to 2 the same way. Writes OUT/result.json:
every command's argv, exit code, stdout and stderr, and both daemons' summaries.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from clicmd import EMULATOR_RT, stickslip_cmd
from stickslip_fw.runtime.bus import open_bus
from stickslip_sim.harness.launch import Child, kill_remaining

NODES = range(1, 7)
LIMIT_PER_MILLE = 30  # 0x6072 written to drive 2 before the jog (the jog asks 39 per mille)
HANG_S = 60.0  # a command that takes longer hangs
#: the drives commands' waits are hang bounds only, not the host's speed: 5 s per SDO answer
#: (--timeout) and per state transition of the jog ([drives] step_timeout); the jog's SYNC
#: listen ends at the first SYNC, so 5 s only outlasts a stalled daemon
SLOW = ("--timeout", "5")
TOOLS_TOML = '[drives]\nprofile = "cia402"\nstep_timeout = 5.0\n'


class Steps(list[dict[str, Any]]):
    """The commands a driver ran: argv, exit code, stdout, stderr and wall times t0, t1
    [s]; ``drives`` commands run with ``extra`` (the hang bounds, the tools config)."""

    def __init__(self, bus: Sequence[str], extra: Sequence[str]) -> None:
        super().__init__()
        self.bus, self.extra = tuple(bus), tuple(extra)

    def record(self, argv: list[str], r: Any, t0: float) -> dict[str, Any]:
        """Keep a finished command (``r``: a CompletedProcess) started at ``t0``."""
        step = {"argv": argv, "rc": r.returncode, "out": r.stdout, "err": r.stderr, "t0": t0,
                "t1": time.time()}
        self.append(step)
        return step

    def cli(self, *args: str) -> dict[str, Any]:
        """Run ``stickslip ARGS`` on the bus to its end (at most HANG_S) and keep it."""
        t0 = time.time()
        extra = self.extra if args[0] == "drives" else ()
        r = subprocess.run(stickslip_cmd(*args, *self.bus, *extra), capture_output=True,
                           text=True, timeout=HANG_S)
        return self.record(["stickslip", *args], r, t0)


def wait_for(iface: str, channel: str, ids: set[int], child: Child,
             timeout: float = HANG_S) -> None:
    """Listen (receive only) until a frame of every id in ``ids`` was heard; RuntimeError if
    ``child`` exits first or after ``timeout`` [s]."""
    bus = open_bus(iface, channel)
    try:
        heard: set[int] = set()
        t_end = time.monotonic() + timeout
        while not ids <= heard:
            if time.monotonic() > t_end:
                raise RuntimeError(f"{child.name}: heard only {sorted(heard)} of "
                                   f"{sorted(ids)}: {child.stderr_tail()}")
            if not child.alive():
                raise RuntimeError(f"{child.name} exited early: {child.stderr_tail()}")
            msg = bus.recv(0.1)
            if msg is not None and msg.arbitration_id in ids:
                heard.add(msg.arbitration_id)
    finally:
        bus.shutdown()


def main() -> None:
    out, iface, channel = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    bus = ["--interface", iface, "--channel", channel]
    tools = out / "tools.toml"
    tools.write_text(TOOLS_TOML)
    steps = Steps(bus, (*SLOW, "--config", str(tools)))
    cli = steps.cli

    res: dict[str, Any] = {"steps": steps}
    children: list[Child] = []
    try:
        emu = Child("emulate", stickslip_cmd("emulate", "--profile", "cia402", *bus, "--force",
                                "--stats-json", str(out / "emulate.json"), *EMULATOR_RT),
                    out)
        children.append(emu)
        wait_for(iface, channel, {0x700 + n for n in NODES}, emu)  # boot-ups / heartbeats

        # phase A: a daemon to its own clean stop, then the drives read one by one
        cli("run", "--profile", "cia402", "--duration", "2", "--stats-json",
            str(out / "run_a.json"), "--force")
        res["run_a"] = json.loads((out / "run_a.json").read_text())
        for n in NODES:
            cli("drives", "get", str(n), "0x1001", "--json")
            cli("drives", "get", str(n), "0x6041", "--json")
        before = cli("drives", "get", "2", "0x6072", "--json")
        cli("drives", "set", "2", "0x6072", str(LIMIT_PER_MILLE), "--json")
        cli("drives", "get", "2", "0x6072", "--json")
        cli("drives", "jog", "2", "--torque", "0.5", "--seconds", "0.5", "--json")
        cli("drives", "jog", "2", "--torque", "50", "--seconds", "0.5")  # beyond max_torque
        cli("drives", "set", "2", "0x6072", str(json.loads(before["out"])["value"]), "--json")
        cli("drives", "get", "2", "0x6041", "--json")
        cli("drives", "get", "2", "0x1001", "--json")

        # phase B: a daemon running (its SYNC on the bus): jog must refuse, sending nothing
        daemon = Child("run_b", stickslip_cmd("run", "--profile", "cia402", *bus, "--duration",
                                              "120", "--stats-json", str(out / "run_b.json"),
                                              "--force"), out)
        children.append(daemon)
        wait_for(iface, channel, {0x080}, daemon)
        cli("drives", "jog", "2", "--torque", "0.5", "--seconds", "0.5", "--listen", "5")
        time.sleep(0.5)  # a frame the jog might have sent reaches the daemon
        res["run_b_rc"] = daemon.stop(HANG_S)
        res["run_b"] = json.loads((out / "run_b.json").read_text())
        cli("drives", "status", *map(str, NODES), "--json")

        # phase C: node id and bit rate stored, active after NMT reset node; and back
        cli("drives", "node-id", "2", "9", "--json")
        cli("drives", "bitrate", "2", "500", "--json")
        cli("drives", "nmt", "reset", "2", "--json")
        cli("drives", "info", "9", "--json")
        cli("drives", "get", "9", "0x2001", "--json")
        cli("drives", "get", "2", "0x1000", "--json")  # silent now: exit 1
        cli("drives", "node-id", "9", "2", "--json")
        cli("drives", "nmt", "reset", "9", "--json")
        cli("drives", "info", "2", "--json")
        res["emulate_rc"] = emu.stop(HANG_S)
        res["emulate"] = json.loads((out / "emulate.json").read_text())
    finally:
        kill_remaining(children)
        (out / "result.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
