"""Table 3 on the stairs: velocity control against traction control, as independent runs.

A climb is described by a :class:`ClimbSpec` (frozen, picklable: the scenario and the
controllers' parameters) and run by :func:`run_climb`, a pure function of it that returns a
plain dict (the figures of :meth:`.scenario.StairsResult.summary`, no trace). Lists of climbs
go through any :class:`concurrent.futures.Executor` (:func:`make_executor`: in this process,
a process pool on all cores, or a Dask distributed cluster's executor) with :func:`run_many`,
so the results do not depend on where a run ran.

The comparison (:func:`compare_stairs`) runs four climbs of the same scenario to the same
finish line: velocity control (every wheel PID) with the paper's default gains (kp 3, ki 30)
and with the gains tuned for this robot (:func:`search_baseline`, shipped in
``data/baseline.toml``), traction control with the shipped parameters (front wheel PID,
middle and rear wheels the traction controller), and the literal Table 2 algorithm with the
same front PID for reference. Reductions are ``100 * (1 - traction / baseline)`` [%]
(positive: traction control slips or dissipates less).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from stickslip_fw.core.params import PIDParams, TractionParams, replace_validated

from stickslip_sim.harness.lockstep import LockstepPath
from stickslip_sim.stairs.scenario import StairsScenario, run_stairs

__all__ = [
    "BASELINE_FILE",
    "METRICS",
    "SLIP_WORK_WEIGHT",
    "BaselineSearch",
    "ClimbSpec",
    "SerialExecutor",
    "compare_stairs",
    "default_pid",
    "load_baseline",
    "make_executor",
    "reduction",
    "run_climb",
    "run_many",
    "search_baseline",
    "write_baseline",
]

#: The shipped tuned velocity-control gains (``[velocity]`` table, the daemon config's keys).
BASELINE_FILE = Path(__file__).with_name("data") / "baseline.toml"
#: Per-wheel figures compared: slip distance [m], slip above v_s [m], contact dissipated
#: work [J], motor energy (integral of |P|) [J].
METRICS = ("slip_distance", "slip_sliding", "contact_work", "motor_energy")
#: [m/J] weight of contact work in the baseline search's cost (slip [m] + w * work [J]):
#: 1 J of dissipation counts as 2 cm of slip, so both terms matter at the figures seen
#: (0.15-0.26 m, 2.7-6.8 J).
SLIP_WORK_WEIGHT = 0.02
#: [s] how long ``dask://HOST:PORT`` waits for the scheduler before giving up
DASK_CONNECT_TIMEOUT = 10.0

Controller = Literal["velocity", "traction", "traction-all"]
Progress = Callable[[int, int], None]


# --------------------------------------------------------------------------- one climb


@dataclass(frozen=True)
class ClimbSpec:
    """Everything one climb depends on (picklable; no open resources).

    ``pid``: every wheel's PID for ``velocity``; for ``traction`` the front wheel's PID
    (middle and rear wheels run ``traction``). ``wheel_pids`` (front, middle, rear), when
    given, replace ``pid`` per wheel. ``path``: the lockstep path (``"core"``, the default for
    batch climbs: no frames, the frames path's result to the last bit and faster;
    ``"frames"``: every frame through the DBC, as a single ``sim stairs`` run).
    """

    controller: Controller
    scenario: StairsScenario = field(default_factory=StairsScenario)
    traction: TractionParams = field(default_factory=TractionParams)
    pid: PIDParams = field(default_factory=PIDParams)
    label: str = ""
    wheel_pids: tuple[PIDParams, ...] = ()
    path: LockstepPath = "core"


def run_climb(spec: ClimbSpec) -> dict[str, Any]:
    """One lockstep climb; the figures as a plain dict (JSON-able, no trace rows).

    Keys: ``label``, ``controller``, ``outcome`` ("top"/"stuck"/"timeout"), ``top``,
    ``time`` [s] (arrival when top), ``wheels`` {"1","2","3": {metric: value}} (front,
    middle, rear planar wheel), ``totals`` {metric: sum}, ``ticks``.
    """
    r = run_stairs(spec.controller, spec.scenario, spec.traction, spec.pid, spec.pid,
                   wheel_pids=spec.wheel_pids or None, path=spec.path)
    return {"label": spec.label, "controller": spec.controller, "outcome": r.outcome,
            "top": r.top, "time": r.time,
            "wheels": {str(n): {k: w[k] for k in METRICS} for n, w in r.wheels.items()},
            "totals": r.totals(), "ticks": r.lockstep.ticks}


# --------------------------------------------------------------------------- executors


class SerialExecutor(Executor):
    """Runs each submitted call at once in this process (the reference executor)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        f: Future[Any] = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed to the caller through the future
            f.set_exception(exc)
        return f


@contextmanager
def make_executor(spec: str = "process", workers: int | None = None) -> Iterator[Executor]:
    """An executor for independent climbs, shut down on exit.

    ``spec``: ``"serial"`` (this process), ``"process"`` (a process pool of ``workers``,
    default all cores) or ``"dask://HOST:PORT"`` (the executor of a
    ``distributed.Client`` connected to that scheduler; needs the optional ``distributed``
    package: ``pip install 'stickslip[dask]'``). ValueError (one line) for anything else.
    """
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    if spec == "serial":
        yield SerialExecutor()
    elif spec == "process":
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as ex:
            yield ex
    elif spec.startswith("dask://"):
        address = spec[len("dask://"):]
        if not address or ":" not in address:
            raise ValueError(f"executor: expected dask://HOST:PORT, got {spec!r}")
        try:
            from distributed import Client
        except ImportError:
            raise ValueError("executor dask://: the 'distributed' package is not installed "
                             "(pip install 'stickslip[dask]')") from None
        try:
            client = Client(f"tcp://{address}",  # type: ignore[no-untyped-call]  # dask: unannotated
                            timeout=DASK_CONNECT_TIMEOUT)
        except OSError as exc:
            raise ValueError(f"executor {spec}: cannot reach the scheduler: {exc}") from None
        try:
            yield client.get_executor()  # type: ignore[no-untyped-call]  # dask: unannotated
        finally:
            client.close()  # type: ignore[no-untyped-call]  # dask: unannotated
    else:
        raise ValueError(f"executor: must be 'process', 'serial' or 'dask://HOST:PORT', "
                         f"got {spec!r}")


def run_many(specs: Sequence[ClimbSpec], executor: Executor,
             progress: Progress | None = None) -> list[dict[str, Any]]:
    """Run independent climbs through ``executor``; results in the order of ``specs``.

    ``progress(done, total)`` after each finished climb (in completion order).
    """
    futures = {executor.submit(run_climb, s): i for i, s in enumerate(specs)}
    out: list[dict[str, Any] | None] = [None] * len(specs)
    if progress is not None:
        progress(0, len(specs))
    for done, f in enumerate(as_completed(futures), 1):
        out[futures[f]] = f.result()
        if progress is not None:
            progress(done, len(specs))
    return [r for r in out if r is not None]


# --------------------------------------------------------------------------- parameters


def default_pid(scenario: StairsScenario) -> PIDParams:
    """The paper's velocity controller (kp 3 Nm s/rad, ki 30 Nm/rad, 60 mm/s) for this robot."""
    return PIDParams(radius=scenario.geometry.r, period=scenario.period)


def load_baseline(path: str | Path | None = None) -> PIDParams:
    """The tuned velocity-control gains from ``[velocity]`` of a TOML file (default the
    shipped :data:`BASELINE_FILE`), validated by the daemon's config loader."""
    from stickslip_fw.config import config_from_dict
    from stickslip_fw.tomlfile import read_toml

    p = Path(path) if path is not None else BASELINE_FILE
    data = read_toml(p)
    if "velocity" not in data:
        raise ValueError(f"{p}: no [velocity] table")
    return config_from_dict({"velocity": data["velocity"]}, str(p)).velocity


def reduction(traction: float, baseline: float) -> float | None:
    """[%] ``100 * (1 - traction / baseline)``; None when the baseline is 0."""
    if baseline == 0.0 or not math.isfinite(baseline):
        return None
    return 100.0 * (1.0 - traction / baseline)


def _reductions(tr: dict[str, Any], base: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"wheels": {n: {k: reduction(tr["wheels"][n][k], base["wheels"][n][k])
                                          for k in METRICS} for n in tr["wheels"]},
                           "totals": {k: reduction(tr["totals"][k], base["totals"][k])
                                      for k in METRICS}}
    out["both_top"] = bool(tr["top"] and base["top"])
    #: [%] change of the arrival time (+: traction control later); None unless both arrived
    out["time_change"] = (100.0 * (tr["time"] / base["time"] - 1.0)
                          if out["both_top"] and base["time"] else None)
    return out


# --------------------------------------------------------------------------- Table 3


def compare_stairs(scenario: StairsScenario, traction: TractionParams, front_pid: PIDParams,
                   tuned_pid: PIDParams, executor: Executor, *, literal: bool = True,
                   progress: Progress | None = None) -> dict[str, Any]:
    """Table 3: the runs and the reductions of traction control against each baseline.

    Returns ``{"runs": {name: run_climb dict}, "reductions": {"vs_default": ..,
    "vs_tuned": .., "vs_better": ..}, "better_baseline": name, "params": ...}``; run names
    ``velocity_default``, ``velocity_tuned``, ``traction`` and (``literal``)
    ``traction_literal``. The better baseline is the one with less total slip among those
    that reached the top (either one if neither did).
    """
    specs = [
        ClimbSpec("velocity", scenario, traction, default_pid(scenario), "velocity_default"),
        ClimbSpec("velocity", scenario, traction, tuned_pid, "velocity_tuned"),
        ClimbSpec("traction", scenario, traction, front_pid, "traction"),
    ]
    if literal:
        specs.append(ClimbSpec("traction", scenario, TractionParams(period=traction.period),
                               front_pid, "traction_literal"))
    runs = {r["label"]: r for r in run_many(specs, executor, progress)}
    d, t = runs["velocity_default"], runs["velocity_tuned"]

    def key(r: dict[str, Any]) -> tuple[bool, float]:
        return (not r["top"], r["totals"]["slip_distance"])

    better = "velocity_default" if key(d) < key(t) else "velocity_tuned"
    red = {"vs_default": _reductions(runs["traction"], d),
           "vs_tuned": _reductions(runs["traction"], t),
           "vs_better": _reductions(runs["traction"], runs[better])}
    if literal:
        red["literal_vs_better"] = _reductions(runs["traction_literal"], runs[better])
    params = {"velocity_default": _asdict(default_pid(scenario)),
              "velocity_tuned": _asdict(tuned_pid), "front_pid": _asdict(front_pid),
              "traction": _asdict(traction)}
    return {"runs": runs, "reductions": red, "better_baseline": better, "params": params,
            "finish_x": scenario.finish_x}


def _asdict(p: Any) -> dict[str, Any]:
    from dataclasses import fields

    out = {}
    for f in fields(p):
        v = getattr(p, f.name)
        out[f.name] = getattr(v, "value", v)
    return out


# --------------------------------------------------------------------------- baseline search


@dataclass
class BaselineSearch:
    """Result of :func:`search_baseline`: every run tried and the best top-reaching one."""

    best: PIDParams
    best_run: dict[str, Any]
    cost: float  # [m] total slip + SLIP_WORK_WEIGHT * total contact work
    tried: list[dict[str, Any]]  # {"kp", "ki", "outcome", "slip", "work", "time", "cost"}
    weight: float = SLIP_WORK_WEIGHT

    def as_dict(self) -> dict[str, Any]:
        return {"best": {"kp": self.best.kp, "ki": self.best.ki, "kd": self.best.kd,
                         "v_ref": self.best.v_ref},
                "cost": self.cost, "weight_m_per_J": self.weight,
                "totals": self.best_run["totals"], "time": self.best_run["time"],
                "outcome": self.best_run["outcome"], "tried": self.tried}


def _cost(r: dict[str, Any], weight: float) -> float:
    if not r["top"]:
        return math.inf
    cost: float = r["totals"]["slip_distance"] + weight * r["totals"]["contact_work"]
    return cost


COARSE_KP = (0.1, 0.3, 1.0, 3.0)  # [Nm s/rad]
COARSE_KI = (1.0, 3.0, 10.0, 30.0)  # [Nm/rad]


def search_baseline(scenario: StairsScenario, executor: Executor, *,
                    base: PIDParams | None = None, kp: Iterable[float] = COARSE_KP,
                    ki: Iterable[float] = COARSE_KI, refine: int = 2,
                    weight: float = SLIP_WORK_WEIGHT,
                    progress: Progress | None = None) -> BaselineSearch:
    """The velocity controller's (kp, ki) with the least total slip + ``weight`` x contact
    work among the runs that reach the top: a coarse grid (``kp`` x ``ki``), then ``refine``
    rounds of a 3 x 3 grid around the best so far whose step (a factor) is the square root
    of the previous one. ``base`` gives the other fields (v_ref, kd, limits). ValueError if
    no run reaches the top.
    """
    bp = base if base is not None else default_pid(scenario)
    tried: dict[tuple[float, float], dict[str, Any]] = {}

    def batch(pairs: list[tuple[float, float]], stage: str) -> None:
        new = [p for p in dict.fromkeys(pairs) if p not in tried]
        specs = [ClimbSpec("velocity", scenario, TractionParams(period=scenario.period),
                           replace_validated(bp, kp=a, ki=b), f"{a:.6g},{b:.6g}") for a, b in new]
        for (a, b), r in zip(new, run_many(specs, executor, progress), strict=True):
            tried[(a, b)] = {"kp": a, "ki": b, "stage": stage, "outcome": r["outcome"],
                             "slip": r["totals"]["slip_distance"],
                             "work": r["totals"]["contact_work"], "time": r["time"],
                             "cost": _cost(r, weight), "run": r}

    kps, kis = sorted(set(kp)), sorted(set(ki))
    batch([(a, b) for a in kps for b in kis], "coarse")
    step = max(_ratio(kps), _ratio(kis))
    for i in range(refine):
        best = min(tried.values(), key=lambda e: e["cost"])
        if not math.isfinite(best["cost"]):
            break
        step = math.sqrt(step)
        batch([(_r(best["kp"] * step ** u), _r(best["ki"] * step ** v))
               for u in (-1, 0, 1) for v in (-1, 0, 1)], f"refine{i + 1}")
    best = min(tried.values(), key=lambda e: e["cost"])
    if not math.isfinite(best["cost"]):
        raise ValueError("baseline search: no velocity-control run reached the top")
    rows = [{k: v for k, v in e.items() if k != "run"} for e in tried.values()]
    for r in rows:
        if not math.isfinite(r["cost"]):
            r["cost"] = None
    return BaselineSearch(replace_validated(bp, kp=best["kp"], ki=best["ki"]), best["run"],
                          best["cost"], rows, weight)


def _ratio(vals: Sequence[float]) -> float:
    """Largest factor between neighbouring grid values (>= 1.5)."""
    rs = [b / a for a, b in itertools.pairwise(vals) if a > 0]
    return max([1.5, *rs])


def _r(v: float) -> float:
    return float(f"{v:.3g}")


def write_baseline(path: str | Path, search: BaselineSearch, note: str = "") -> None:
    """Write the best gains as a ``[velocity]`` table with the search's figures as comments."""
    b, t = search.best, search.best_run["totals"]
    lines = ["# Velocity-control gains tuned for this robot on the shipped stairs",
             "# (stickslip design baseline): least total slip + "
             f"{search.weight:g} m/J x contact work,", "# over the runs that reach the top.",
             f"# Best: total slip {t['slip_distance']:.4f} m, contact work "
             f"{t['contact_work']:.3f} J, motor energy {t['motor_energy']:.2f} J, arrival "
             f"{search.best_run['time']:.2f} s, cost {search.cost:.4f} m "
             f"({len(search.tried)} runs).", "# Runs tried (kp, ki: outcome, slip m, work J):"]
    for e in sorted(search.tried, key=lambda e: (e["kp"], e["ki"])):
        lines.append(f"#   {e['kp']:g}, {e['ki']:g}: {e['outcome']}, {e['slip']:.4f}, "
                     f"{e['work']:.3f}")
    if note:
        lines += [f"# {ln}" for ln in note.splitlines()]
    lines += ["[velocity]", f"kp = {b.kp!r}  # [Nm s/rad]", f"ki = {b.ki!r}  # [Nm/rad]",
              f"kd = {b.kd!r}  # [Nm s]", ""]
    from stickslip_fw.runtime.files import write_atomic

    write_atomic(Path(path), "\n".join(lines), force=True)

