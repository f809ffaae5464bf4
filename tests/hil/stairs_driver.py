"""HIL driver for stairs climbs: logger, emulator (stairs plant) and daemon as three processes.

Run *inside* the bus environment (a private network namespace for udp_multicast, or
anywhere for vcan0)::

    python tests/hil/stairs_driver.py OUT INTERFACE CHANNEL CONTROLLER [...] [-- EMU_ARG ...]

One climb per CONTROLLER (``traction``: the daemon's [wheels] layout; ``velocity``:
``--controller velocity``), one after the other, each to the finish line or stuck (the
emulator's ``--until-finish``). Writes OUT/CONTROLLER/result.json: the daemon and emulator
summaries, the bus log path and its frame count. EMU_ARGs after ``--`` are extra
``stickslip emulate`` options (default: ``--kernel-rx-time --rt-priority 70``).
"""

import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from stickslip_fw.buslog.logio import iter_log
from stickslip_sim.harness.launch import Transport, run_climb

#: the emulator's options (stickslip_sim.emulate.emulator_main); SCHED_FIFO: a
#: warning if not allowed
EMU_OPTS: Mapping[str, Any] = {"kernel_rx_time": True, "rt_priority": 70}


def climb(t: Transport, controller: str, out: Path,
          emu_opts: Mapping[str, Any] = EMU_OPTS) -> dict:
    """One climb with ``controller``; the summaries (also written to OUT/result.json)."""
    d = out / controller
    d.mkdir(parents=True, exist_ok=True)
    log_path = d / "bus.blf"
    run_s, emu_s = run_climb(t, d, log_path, daemon_opts={"controller": controller},
                             emu_opts=emu_opts)
    res = {"controller": controller, "daemon": run_s, "emulator": emu_s, "log": str(log_path),
           "frames_logged": sum(1 for _ in iter_log(log_path)),
           "frames_sent": run_s["frames_sent"] + emu_s["frames_sent"]}
    (d / "result.json").write_text(json.dumps(res, indent=1, default=str))
    return res


def main() -> None:
    if len(sys.argv) < 5:
        sys.exit("usage: stairs_driver.py OUT INTERFACE CHANNEL CONTROLLER [...] "
                 "[-- EMU_OPTIONS_JSON]")
    args = sys.argv[1:]
    emu_opts: Mapping[str, Any] = EMU_OPTS
    if "--" in args:
        i = args.index("--")
        args, emu_opts = args[:i], {**EMU_OPTS, **json.loads(args[i + 1])}
    out, iface, channel, *controllers = args
    bad = [c for c in controllers if c not in ("traction", "velocity")]
    if bad:
        sys.exit(f"controller: must be traction or velocity, got {bad[0]!r}")
    t = Transport(iface, channel, "hil stairs test")
    for c in controllers:
        climb(t, c, Path(out), emu_opts)


if __name__ == "__main__":
    main()
