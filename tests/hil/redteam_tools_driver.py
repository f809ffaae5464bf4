"""HIL driver: issue 24's attacks on the bring-up tools, as real processes.

Run *inside* the bus environment (a private network namespace for udp_multicast, or vcan0):
``python tests/hil/redteam_tools_driver.py OUT INTERFACE CHANNEL``.

One emulator (``stickslip emulate --profile cia402``) throughout; a recorder in this process
keeps every frame with its receive time (CLOCK_REALTIME, as ``time.time()``).

1. ``drives jog 2 --torque 2 --seconds 5`` killed with SIGKILL at its first sample line (the
   drive takes torque); 0.5 s later ``drives get 2 0x6041`` / ``0x1001``; then ``drives jog
   3`` (its SYNC) and drive 2's 0x6041 / 0x6077 again.
2. The issue's five ``drives set 2`` commands (0x6060 = 10, 0x6040 = 6/7/15, 0x6071 = 500)
   and the RPDO2 rogue's (0x1401:1, 0x1601:0); then 0x6041.
3. ``drives jog 2 --listen 0``.
4. ``drives jog 2 --listen 10`` started first, then a daemon (``stickslip run --profile
   cia402``) while it listens: the daemon's boot (NMT, SDO; no SYNC yet) must be heard.
5. Beside the running daemon (its SYNC on the bus): ``drives status 2``, ``get 2 0x6041``,
   ``reset 2``, ``set 2 0x6072 30``, five times each; then the daemon is stopped (SIGTERM).

Writes OUT/result.json: every command's argv, exit code, stdout, stderr; the kill time and the
recorded frames of interest.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can
from clicmd import EMULATOR_RT, stickslip_cmd
from stickslip_fw.runtime.bus import open_bus
from stickslip_sim.harness.launch import Child, kill_remaining

sys.path.insert(0, str(Path(__file__).parent))
from cia402_tools_driver import HANG_S, NODES, SLOW, TOOLS_TOML, Steps, wait_for

KEEP = {0x082, 0x083, 0x000, 0x080, 0x77E, 0x77F}  # EMCY 2/3, NMT, SYNC, guard, daemon


class Recorder(can.Listener):
    def __init__(self) -> None:
        self.frames: list[tuple[float, int, str]] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id in KEEP or 0x601 <= msg.arbitration_id <= 0x606:
            with self.lock:
                self.frames.append((msg.timestamp, msg.arbitration_id, bytes(msg.data).hex()))


def main() -> None:
    out, iface, channel = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    bus = ["--interface", iface, "--channel", channel]
    tools = out / "tools.toml"
    tools.write_text(TOOLS_TOML)
    extra = (*SLOW, "--config", str(tools))
    steps = Steps(bus, extra)
    cli, record = steps.cli, steps.record

    res: dict[str, Any] = {"steps": steps}
    children: list[Child] = []
    rec_bus = open_bus(iface, channel)
    rec = Recorder()
    notifier = can.Notifier(rec_bus, [rec])
    try:
        emu = Child("emulate", stickslip_cmd("emulate", "--profile", "cia402", *bus, "--force",
                                "--stats-json", str(out / "emulate.json"), *EMULATOR_RT), out)
        children.append(emu)
        wait_for(iface, channel, {0x700 + n for n in NODES}, emu)

        # 1. jog killed with SIGKILL while drive 2 takes torque
        argv = ["drives", "jog", "2", "--torque", "2", "--seconds", "5"]
        p = subprocess.Popen(stickslip_cmd(*argv, *bus, *extra), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        t_start = time.time()
        first = ""
        assert p.stdout is not None
        t_end = time.monotonic() + HANG_S
        while time.monotonic() < t_end:
            line = p.stdout.readline()
            if not line or line.startswith("t "):
                first = line
                break
        t_kill = time.time()
        p.send_signal(signal.SIGKILL)
        p.wait()
        res["kill"] = {"t": t_kill, "t_start": t_start, "first_line": first,
                       "rc": p.returncode}
        time.sleep(0.5)
        cli("drives", "get", "2", "0x6041", "--json")
        cli("drives", "get", "2", "0x1001", "--json")
        cli("drives", "jog", "3", "--torque", "1", "--seconds", "1", "--json")
        cli("drives", "get", "2", "0x6041", "--json")
        cli("drives", "get", "2", "0x6077", "--json")

        # 2. the five sets and the RPDO2 rogue's, without --force
        for obj, v in (("0x6060", "10"), ("0x6040", "6"), ("0x6040", "7"), ("0x6040", "15"),
                       ("0x6071", "500"), ("0x1401:1", "0x302"), ("0x1601:0", "1")):
            cli("drives", "set", "2", obj, v)
        cli("drives", "get", "2", "0x6041", "--json")

        # 3. --listen 0
        cli("drives", "jog", "2", "--torque", "1", "--seconds", "1", "--listen", "0")

        # 4. a jog listening while a daemon boots
        argv = ["drives", "jog", "2", "--torque", "1", "--seconds", "1", "--listen", "10"]
        t0 = time.time()
        jp = subprocess.Popen(stickslip_cmd(*argv, *bus, *extra), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
        time.sleep(3.0)  # the jog is up and listening (its listen is 10 s)
        daemon = Child("run", stickslip_cmd("run", "--profile", "cia402", *bus, "--duration",
                                            "900", "--stats-json", str(out / "run.json"),
                                            "--force"), out)
        # (900 s: stopped by SIGTERM after step 5; on a loaded host 20 tool runs took 160 s,
        # past a 120 s daemon, and the last ones then met no daemon)
        children.append(daemon)
        jout, jerr = jp.communicate(timeout=HANG_S)
        record(["stickslip", *argv], subprocess.CompletedProcess(argv, jp.returncode, jout, jerr),
               t0)
        wait_for(iface, channel, {0x080}, daemon)

        # 5. the SDO tools beside the running daemon
        for _ in range(5):
            cli("drives", "status", "2")
            cli("drives", "get", "2", "0x6041")
            cli("drives", "reset", "2")
            cli("drives", "set", "2", "0x6072", "30")
        res["run_rc"] = daemon.stop(HANG_S)
        res["run"] = json.loads((out / "run.json").read_text())
        res["emulate_rc"] = emu.stop(HANG_S)
    finally:
        kill_remaining(children)
        notifier.stop()
        rec_bus.shutdown()
        with rec.lock:
            res["frames"] = rec.frames
        (out / "result.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
