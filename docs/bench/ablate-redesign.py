"""The re-design (#59 of the builder's search) with one of its two builder's changes undone:
its design point re-scored as `design linkage` scores it (the 3 search flights x 3 jitter
seeds, velocity screening climbs, mu 1.0 / 0.8, the default plant), with r = 60 mm (only the
clearance changed), with the default 50 mm ground clearance (only the radius changed), and
as shipped:

    .venv/bin/python docs/bench/ablate-redesign.py > docs/bench/ablate-redesign.jsonl
"""

from __future__ import annotations

import json
import sys

from stickslip_sim.stairs.geometry import RobotGeometry
from stickslip_sim.stairs.linkage import (
    JITTER,
    SEARCH_SEEDS,
    evaluate,
    search_friction,
    search_stairs,
)

HISTORY = "docs/bench/linkage-solid-builder-seed1.jsonl"


def main() -> None:
    with open(HISTORY) as f:  # the builder's search: its design #59, at full precision
        point = next(d["point"] for d in map(json.loads, f) if d["index"] == 59)
    base = RobotGeometry()
    for name, change in (
        ("shipped #59", {}),
        ("radius only (clearance 50 mm)", {"ground_clearance": base.ground_clearance}),
        ("clearance only (r 60 mm)", {"r": base.r}),
    ):
        p = {**point, **change}
        ev = evaluate(p, search_stairs(), search_friction(), seeds=SEARCH_SEEDS, jitter=JITTER)
        sys.stdout.write(
            json.dumps(
                {
                    "variant": name,
                    "r": p["r"],
                    "ground_clearance": p["ground_clearance"],
                    "score": ev.score,
                    "error": ev.error,
                    "climbs": [
                        {
                            "rise": c.rise,
                            "run": c.run,
                            "seed": c.seed,
                            "outcome": c.outcome,
                            "heights": list(c.heights),
                        }
                        for c in ev.climbs
                    ],
                }
            )
            + "\n"
        )


if __name__ == "__main__":
    main()
