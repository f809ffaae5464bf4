"""HIL driver: run emulator, logger and daemon as separate processes on one bus.

Run *inside* the bus environment (a private network namespace for udp_multicast, or
anywhere for vcan0):
``python tests/hil/driver.py OUT DURATION CONTROLLER INTERFACE CHANNEL [CONFIG]``.
Writes OUT/result.json with the summaries of all three processes.
"""

import json
import sys
from pathlib import Path

from stickslip_sim.demo.wheel import run_phase_realtime
from stickslip_sim.harness.launch import Transport


def main() -> None:
    out, duration, controller, iface, channel = sys.argv[1:6]
    t = Transport(iface, channel, "hil test")
    # the single-wheel HIL checks the paper's algorithm: its Table 2 and PID gains (or a
    # config given as the 6th argument, e.g. the same with [drives] profile = "cia402")
    paper = Path(__file__).resolve().parents[2] / "config" / "paper.toml"
    config = Path(sys.argv[6]) if len(sys.argv) > 6 else paper
    res = run_phase_realtime(t, controller, float(duration), Path(out), config, ".blf")
    (Path(out) / "result.json").write_text(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
