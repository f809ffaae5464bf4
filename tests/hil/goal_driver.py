"""HIL driver for the goal test: the demo's stairs climbs (logger, emulator, daemon processes).

Run *inside* the bus environment (a private network namespace for udp_multicast, or
anywhere for vcan0)::

    python tests/hil/goal_driver.py OUT INTERFACE CHANNEL CLIMB [...]

CLIMB is one of ``velocity_default`` (every wheel PID, kp 3, ki 30), ``velocity_tuned``
(every wheel PID, the tuned gains of ``sim_wheel/stickslip_sim/stairs/data/baseline.toml``) and
``traction`` (the shipped controllers), run one after the other exactly as ``stickslip
demo`` runs them (:func:`stickslip_sim.demo.stairs.run_realtime`: a config file with the
gains, ``--plant stairs --until-finish``). Writes OUT/CLIMB/result.json: the daemon and
emulator summaries, the bus log and its frame count, the climb's figures (``run``).
"""

import json
import sys
from pathlib import Path

from stickslip_sim.demo import stairs as ds
from stickslip_sim.harness.launch import Transport
from stickslip_sim.stairs.compare import load_baseline


def main() -> None:
    if len(sys.argv) < 5:
        sys.exit("usage: goal_driver.py OUT INTERFACE CHANNEL CLIMB [...]")
    out, iface, channel, *names = sys.argv[1:]
    bad = [n for n in names if n not in ds.CLIMBS]
    if bad:
        sys.exit(f"climb: must be one of {', '.join(ds.CLIMBS)}, got {bad[0]!r}")
    cfg = ds.load_robot_config(None)
    climbs = {c.name: c for c in ds.climbs_of(cfg, ds.scenario_of(cfg), load_baseline())}
    t = Transport(iface, channel, "hil goal test")
    for n in names:
        res = ds.run_realtime(t, climbs[n], Path(out), None)
        (Path(out) / n / "result.json").write_text(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
