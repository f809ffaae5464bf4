"""How good the selfcal variant's friction estimates are, against plant truth.

Per wheel and per accepted stick-slip cycle (the tick its kinetic estimate changes, in a
trace with ``friction_s`` / ``friction_k`` columns):

* the breakaway estimate is compared with the plant's ``mu_s N r`` averaged over the ticks the
  controller searched for the peak (the :data:`~stickslip_fw.core.selfcal.PEAK_BEFORE`
  ticks before the detected breakaway, and the detection tick);
* the kinetic estimate with ``mu_k N r`` averaged over the ticks of the same cycle where the
  plant's slip speed exceeds the kinetic transition speed ``v_k`` (the wheel slid);
* ``one_contact``: every one of those ticks had the wheel on a single contact (on the stairs a
  wheel on a tread and a riser at once shares its load between two contacts, and the plant's
  ``mu_s N`` sums them).

``python -m stickslip_sim.stairs.estimates`` runs the documented cases (docs/controller.md):
the blocked single wheel on flat ground (constant and varying N, three friction pairs) and the
reference stairs climb (``traction`` and ``traction-all`` layouts), all with the parameters
:func:`~.param_design.derive_selfcal` derives, and prints the errors as JSON.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

from stickslip_fw.core.params import TractionParams
from stickslip_fw.core.selfcal import PEAK_BEFORE

__all__ = ["CycleError", "cycle_errors", "flat_case", "stairs_case", "summary"]


@dataclass(frozen=True)
class CycleError:
    """One accepted cycle of one wheel."""

    wheel: int
    t_breakaway: float  # [s] the detected breakaway
    t_update: float  # [s] the estimates' update (the re-stick)
    friction_s: float  # [Nm] the breakaway estimate
    truth_s: float  # [Nm] mu_s N r, mean over the peak window
    friction_k: float  # [Nm] the kinetic estimate
    truth_k: float  # [Nm] mu_k N r, mean over the cycle's sliding ticks (nan: none)
    one_contact: bool

    @property
    def err_s(self) -> float:
        """Relative error of the breakaway estimate."""
        return self.friction_s / self.truth_s - 1.0 if self.truth_s > 0.0 else float("nan")

    @property
    def err_k(self) -> float:
        """Relative error of the kinetic estimate."""
        return self.friction_k / self.truth_k - 1.0 if self.truth_k > 0.0 else float("nan")


def cycle_errors(columns: Sequence[str], rows: Sequence[Sequence[object]], radius: float,
                 v_k: float, one_contact: Sequence[bool] | None = None) -> list[CycleError]:
    """Every accepted cycle of every wheel in a trace (see the module). ``radius`` [m];
    ``v_k`` [m/s] the plant's kinetic transition speed; ``one_contact``: per row (the same
    order as ``rows``), the wheel was on one contact (None: always)."""
    ix = {c: i for i, c in enumerate(columns)}

    def col(i: int, name: str) -> float:
        return float(rows[i][ix[name]])  # type: ignore[arg-type]

    by_wheel: dict[int, list[int]] = {}
    for i in range(len(rows)):
        by_wheel.setdefault(round(col(i, "wheel")), []).append(i)
    out = []
    for wheel, idx in by_wheel.items():
        prev_state: object = 3
        b = -1
        prev_k = 0.0
        for j, i in enumerate(idx):
            st = rows[i][ix["state"]]
            if prev_state == 3 and st == 2:
                b = j
            prev_state = st
            fk = col(i, "friction_k")
            if fk != prev_k and fk > 0.0 and b >= 0:
                win = idx[max(0, b - PEAK_BEFORE):b + 1]
                ts = sum(col(k, "mu_s_n") for k in win) / len(win)
                slide = [k for k in idx[b:j + 1] if abs(col(k, "slip_velocity")) > v_k]
                tk = (sum(col(k, "mu_k_n") for k in slide) / len(slide) if slide
                      else float("nan"))
                one = one_contact is None or all(one_contact[k] for k in [*win, *slide])
                out.append(CycleError(wheel, col(idx[b], "t"), col(i, "t"),
                                      col(i, "friction_s"), ts * radius, fk, tk * radius, one))
            prev_k = fk
    return out


def summary(errors: Sequence[CycleError], one_contact_only: bool = True) -> dict[str, Any]:
    """Cycles, the largest |error| and the mean error of both estimates."""
    es = [e for e in errors if e.one_contact or not one_contact_only]
    s = [e.err_s for e in es if e.err_s == e.err_s]
    k = [e.err_k for e in es if e.err_k == e.err_k]
    return {"cycles": len(es), "cycles_all": len(errors),
            "max_abs_err_s": max(map(abs, s), default=None),
            "max_abs_err_k": max(map(abs, k), default=None),
            "mean_err_s": sum(s) / len(s) if s else None,
            "mean_err_k": sum(k) / len(k) if k else None}


def _derived(**over: Any) -> TractionParams:
    from stickslip_sim.stairs.param_design import derive_selfcal

    return replace(derive_selfcal().params, **over)


def flat_case(mu_s: float = 0.7, mu_k: float = 0.5, amplitude: float = 0.0,
              duration: float = 20.0, traction: TractionParams | None = None
              ) -> list[CycleError]:
    """The blocked single wheel (eq. 1, Sect. 4.1: N = 100 + ``amplitude`` sin(2 pi 0.2 t) N)
    on flat ground, with the derived selfcal parameters (the wheel's J and r)."""
    from stickslip_sim.harness.lockstep import WheelScenario, run_wheel
    from stickslip_sim.plants.friction import FrictionParams
    from stickslip_sim.plants.wheel import NormalForce

    scn = WheelScenario(friction=FrictionParams(mu_s=mu_s, mu_k=mu_k),
                        normal=NormalForce(100.0, amplitude), duration=duration)
    tp = traction if traction is not None else _derived(
        wheel_j=scn.wheel.J, wheel_b=scn.wheel.B, radius=scn.wheel.r)
    res = run_wheel("traction", scn, traction=tp)
    return cycle_errors(res.columns, res.rows, scn.wheel.r, scn.friction.v_k)


def stairs_case(layout: str = "traction", traction: TractionParams | None = None,
                share: float = 0.98, mu: tuple[float, float] | None = None
                ) -> tuple[list[CycleError], str]:
    """The reference climb with the derived selfcal parameters; the wheel is on one contact
    when its largest contact carries ``share`` of its normal force. Returns the cycles and
    the climb's outcome. ``mu``: (mu_s, mu_k) instead of the reference friction."""
    from stickslip_fw.config import ROBOT_VELOCITY

    from stickslip_sim.drives.model import DriveParams
    from stickslip_sim.harness.lockstep import LockstepRunner
    from stickslip_sim.plants.climb import ClimbWatch
    from stickslip_sim.plants.friction import FrictionParams
    from stickslip_sim.stairs.scenario import StairsScenario, setups_for

    scn = StairsScenario() if mu is None else StairsScenario(
        friction=FrictionParams(mu_s=mu[0], mu_k=mu[1]))
    plant = scn.plant()
    tp = traction if traction is not None else _derived()
    pp = replace(ROBOT_VELOCITY, period=scn.period, radius=scn.geometry.r)
    runner = LockstepRunner(setups_for(layout, plant.nodes, tp, pp),  # type: ignore[arg-type]
                            plant, DriveParams(), scn.period)
    watch = ClimbWatch(scn.finish_rule(), plant.body()[0], plant.t, plant.wheel_heights())
    after: list[bool] = []  # per row, the plant state after its tick (= the next row's)

    def until(_: LockstepRunner) -> bool:
        for n in plant.nodes:
            tot = plant.truth(n).normal_force
            after.append(tot > 0.0 and plant.main_normal(n) >= share * tot)
        return watch.update(plant.t, plant.body()[0], plant.wheel_heights()) is not None

    res = runner.run(scn.max_time, until=until)
    nper = len(plant.nodes)
    one = [False] * nper + after[:len(res.rows) - nper]
    return (cycle_errors(res.columns, res.rows, scn.geometry.r, scn.friction.v_k, one),
            watch.outcome or "timeout")


def main(argv: Sequence[str] | None = None) -> int:
    """Print the documented cases' errors as JSON (``--cycles``: every cycle too)."""
    args = list(sys.argv[1:] if argv is None else argv)
    out: dict[str, Any] = {}
    for mus, muk in ((0.7, 0.5), (1.0, 0.8), (0.6, 0.4)):
        for amp in (0.0, 50.0):
            errs = flat_case(mus, muk, amp)
            key = f"flat {mus}/{muk} N=100+{amp:g}sin"
            out[key] = summary(errs, one_contact_only=False)
            if "--cycles" in args:
                out[key]["per_cycle"] = [asdict(e) for e in errs]
    for layout, mu in (("traction", None), ("traction-all", None), ("traction", (0.6, 0.4)),
                       ("traction-all", (0.6, 0.4)), ("traction", (1.0, 0.8)),
                       ("traction-all", (1.0, 0.8))):
        errs, outcome = stairs_case(layout, mu=mu)
        key = f"stairs {layout}" + ("" if mu is None else f" {mu[0]}/{mu[1]}")
        out[key] = {"outcome": outcome, **summary(errs)}
        if "--cycles" in args:
            out[key]["per_cycle"] = [{**asdict(e), "err_s": e.err_s, "err_k": e.err_k}
                                     for e in errs]
    sys.stdout.write(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
