"""A scenario suite as data: climbs nobody tuned on, each over perturbation seeds.

A **scenario file** (TOML) is one ``[scenario]`` table; every key but ``stairs`` is optional
(default: the stairs file's value, else the reference case's)::

    [scenario]
    name = "b150-260"      # default: the file's stem
    stairs = "building"    # a shipped stairs name or a stairs TOML (relative to this file)
    rise = 0.15            # [m] riser height (overrides the stairs')
    run = 0.26             # [m] tread depth
    steps = 3              # risers
    mu_s = 0.9             # [-] static friction (default: the stairs')
    mu_k = 0.7             # [-] kinetic friction
    robot = "robot.toml"   # robot geometry TOML (default: the stairs' robot)
    payload = 2.0          # [kg] on the whole robot (half on the planar side)
    v_ref = 0.06           # [m/s] robot speed: every controller's setpoint
    J = 0.06               # [kg m^2] each wheel's inertia
    damping = 2.0          # [N s/mm] eq. 17's contact damping c
    jitter = 0.002         # [s] SYNC sample jitter bound (drives sample up to this late)
    offset = 0.02          # [m] start offset bound (first riser moved by up to +-offset)
    seeds = 5              # perturbation seeds: each draws an offset and a jitter sequence
    max_time = 120.0       # [s] give up after this much simulated time

A **suite file** has a ``[suite]`` table (``name``, ``description``, ``generator_seed``)
and ``[[scenario]]`` tables with the same keys plus ``split = "training"`` or
``"held-out"``: the fixed split (the held-out set is never used to tune anything).
:func:`generate` writes the shipped suite (``data/suite.toml``) from its seed; it is kept
in the repository as the list, so a change of the generator cannot move the split silently.

Perturbation seed ``s`` of a scenario: a NumPy generator seeded with (``s``, the name's
CRC32) draws the start offset, uniform in [-offset, offset], and the jitter sequence's seed.
No MuJoCo import here.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.stairs.catalog import resolve_stairs
from stickslip_sim.stairs.contact import ContactLaw
from stickslip_sim.stairs.geometry import DATA, GeometryError, RobotGeometry, Stairs, load_robot
from stickslip_sim.stairs.scenario import StairsScenario

__all__ = ["SPLITS", "SUITE_FILE", "Scenario", "generate", "load_scenario", "load_suite",
           "suite_toml", "write_suite"]

SUITE_FILE = DATA / "suite.toml"
SPLITS = ("training", "held-out")

#: key -> (lowest, highest) accepted (plausibility, not the generator's ranges)
_BOUNDS: dict[str, tuple[float, float]] = {
    "rise": (0.005, 0.4), "run": (0.1, 1.0), "mu_s": (0.05, 2.0), "mu_k": (0.01, 2.0),
    "payload": (0.0, 50.0), "v_ref": (0.005, 0.5), "J": (0.001, 1.0), "damping": (0.0, 100.0),
    "jitter": (0.0, 0.009), "offset": (0.0, 0.2), "max_time": (1.0, 3600.0),
}


@dataclass(frozen=True)
class Scenario:
    """One point of the suite (units in the module doc); None: the stairs' or reference's."""

    name: str
    stairs: str = "reference"
    split: str = ""
    rise: float | None = None
    run: float | None = None
    steps: int | None = None
    mu_s: float | None = None
    mu_k: float | None = None
    robot: str | None = None
    payload: float = 0.0
    v_ref: float = 0.06
    J: float | None = None
    damping: float = 2.0
    jitter: float = 0.0
    offset: float = 0.0
    seeds: int = 5
    max_time: float = 120.0
    base: str = ""  # the folder relative names are read from ("": the shipped data folder)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise GeometryError("name: must be a non-empty string")
        if self.split not in ("", *SPLITS):
            raise GeometryError(f"{self.name}: split: must be one of {', '.join(SPLITS)}, "
                                f"got {self.split!r}")
        for k, (lo, hi) in _BOUNDS.items():
            v = getattr(self, k)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, float | int) or not math.isfinite(v):
                raise GeometryError(f"{self.name}: {k}: must be a number, got {v!r}")
            if not lo <= v <= hi:
                raise GeometryError(f"{self.name}: {k}: must be in [{lo:g}, {hi:g}], got {v:g}")
        for k in ("steps", "seeds"):
            v = getattr(self, k)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int)
                                  or not 1 <= v <= (20 if k == "steps" else 1000)):
                raise GeometryError(f"{self.name}: {k}: must be an integer in "
                                    f"[1, {20 if k == 'steps' else 1000}], got {v!r}")

    def _path(self, name: str) -> str | Path:
        p = Path(name)
        if p.suffix == ".toml" and not p.is_absolute():
            return Path(self.base) / p if self.base else DATA / p
        return name

    def friction(self) -> tuple[float, float]:
        """(mu_s, mu_k) of the scenario."""
        ns = resolve_stairs(self._path(self.stairs))
        mu_s = self.mu_s if self.mu_s is not None else ns.mu_s
        mu_k = self.mu_k if self.mu_k is not None else ns.mu_k
        if not mu_k < mu_s:
            raise GeometryError(f"{self.name}: mu_k: must be < mu_s = {mu_s:g}, got {mu_k:g}")
        return mu_s, mu_k

    def stairs_scenario(self, seed: int = 0) -> StairsScenario:
        """The climb of perturbation ``seed`` (>= 0): offset and jitter drawn from it."""
        import numpy as np

        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
        ns = resolve_stairs(self._path(self.stairs))
        st = ns.stairs
        changes: dict[str, Any] = {k: getattr(self, k) for k in ("rise", "run", "steps")
                                   if getattr(self, k) is not None}
        rng = np.random.default_rng([seed, zlib.crc32(self.name.encode())])
        shift = float(rng.uniform(-self.offset, self.offset)) if self.offset else 0.0
        changes["first_riser"] = st.first_riser + shift
        try:
            st = replace(st, **changes)
        except GeometryError as exc:
            raise GeometryError(f"{self.name}: {exc}") from None
        geo = load_robot(self._path(self.robot)) if self.robot is not None else ns.robot()
        geo = replace(geo, chassis_mass=geo.chassis_mass + 0.5 * self.payload,
                      J=self.J if self.J is not None else geo.J)
        mu_s, mu_k = self.friction()
        return StairsScenario(geometry=geo, stairs=st,
                              friction=replace(FrictionParams(), mu_s=mu_s, mu_k=mu_k),
                              law=replace(ContactLaw(), c=self.damping * 1000.0),
                              max_time=self.max_time, jitter=self.jitter,
                              seed=int(rng.integers(0, 2**31 - 1)))

    def design(self) -> tuple[RobotGeometry, Stairs]:
        """What a controller's design phase knows of this scenario: the robot file (with the
        scenario's wheel J, without its payload) and the stairs file as written (the robot's
        target stairs, before this scenario's rise, run and steps)."""
        ns = resolve_stairs(self._path(self.stairs))
        geo = load_robot(self._path(self.robot)) if self.robot is not None else ns.robot()
        return (replace(geo, J=self.J) if self.J is not None else geo), ns.stairs

    def as_dict(self) -> dict[str, Any]:
        """The scenario's keys (None and ``base`` left out)."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if getattr(self, f.name) is not None and f.name != "base"
                and not (f.name == "split" and not self.split)}


_KEYS = {f.name for f in fields(Scenario)} - {"base"}


def _scenario(table: Any, where: str, base: Path, default_name: str) -> Scenario:
    if not isinstance(table, dict):
        raise GeometryError(f"{where}: must be a table")
    unknown = sorted(set(table) - _KEYS)
    if unknown:
        raise GeometryError(f"{where}: {unknown[0]}: unknown key (known: "
                            f"{', '.join(sorted(_KEYS))})")
    if "stairs" not in table:
        raise GeometryError(f"{where}: stairs: missing (a shipped name or a stairs TOML)")
    for k in ("stairs", "robot", "split"):  # names and paths (a number there is no file)
        if k in table and not isinstance(table[k], str):
            raise GeometryError(f"{where}: {k}: must be a string, got {table[k]!r}")
    kw = dict(table)
    kw.setdefault("name", default_name)
    for k in ("steps", "seeds"):
        if isinstance(kw.get(k), float) and float(kw[k]).is_integer():
            kw[k] = int(kw[k])
    try:
        sc = Scenario(**kw, base=str(base))
        sc.stairs_scenario(0)  # the stairs, robot and friction resolve and build
    except (GeometryError, ValueError) as exc:
        raise GeometryError(f"{where}: {exc}") from None
    return sc


def _read(path: str | Path) -> dict[str, Any]:
    from stickslip_fw.tomlfile import read_toml

    return read_toml(path, GeometryError)


def load_scenario(path: str | Path) -> Scenario:
    """One scenario file (a ``[scenario]`` table). GeometryError (one line) if bad."""
    p = Path(path)
    data = _read(p)
    if "scenario" not in data:
        raise GeometryError(f"{p}: needs a [scenario] table")
    extra = sorted(set(data) - {"scenario"})
    if extra:
        raise GeometryError(f"{p}: [{extra[0]}]: unknown table")
    return _scenario(data["scenario"], f"{p.name}: [scenario]", p.parent, p.stem)


def load_suite(path: str | Path | None = None, split: str | None = None) -> list[Scenario]:
    """The scenarios of a suite file (default the shipped one), of one ``split`` or all."""
    p = Path(path) if path is not None else SUITE_FILE
    if split is not None and split not in SPLITS:
        raise GeometryError(f"split: must be one of {', '.join(SPLITS)}, got {split!r}")
    data = _read(p)
    rows = data.get("scenario")
    if not isinstance(rows, list) or not rows:
        raise GeometryError(f"{p}: needs [[scenario]] tables")
    base = p.parent if path is not None else DATA
    out = [_scenario(t, f"{p.name}: scenario {i + 1}", base, f"s{i + 1}")
           for i, t in enumerate(rows)]
    names = [s.name for s in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise GeometryError(f"{p}: scenario name {dup[0]!r} used twice")
    missing = [s.name for s in out if not s.split]
    if missing:
        raise GeometryError(f"{p}: scenario {missing[0]!r}: split: missing "
                            f"({' or '.join(SPLITS)})")
    return [s for s in out if split is None or s.split == split]


# --------------------------------------------------------------------------- the generator

#: (mu_s, mu_k) pairs: from wet or dusty floors to rubber on concrete or wood
FRICTION_PAIRS = ((0.6, 0.4), (0.7, 0.5), (0.8, 0.6), (0.9, 0.7), (1.0, 0.8))
#: the factors every stratum draws (the issue's ranges): payload [kg], speed [m/s], wheel J
#: [kg m^2], contact damping [N s/mm], SYNC jitter [s], start offset [m]
COMMON: dict[str, tuple[float, float]] = {
    "payload": (0.0, 8.0), "v_ref": (0.03, 0.10), "J": (0.02, 0.12), "damping": (1.0, 20.0),
    "jitter": (0.0, 0.002), "offset": (0.0, 0.02),
}


@dataclass(frozen=True)
class Stratum:
    """A part of the suite: a stairs file (and its robot), the riser [m], run [m] and steps
    ranges and the friction pairs drawn there."""

    tag: str
    stairs: str
    rise: tuple[float, float]
    run: tuple[float, float]
    steps: tuple[int, int]
    friction: tuple[tuple[float, float], ...]


#: Where each robot is meant to climb (docs/robot.md, ``design reach``): today's robot on low
#: steps (its wheel spacing fits runs near 0.30 m) at every friction pair; the building robot
#: (the solid re-design #59, r 75 mm) on building stairs where its family scan tops them
#: (``stickslip design reach --stairs building --scan family --controller velocity
#: --controller traction`` at 1.0/0.8 and 0.9/0.7, three-step flights, rises 100-180 mm x runs
#: 240-320 mm; docs/bench/reach-redesign-family-*.json). At 1.0/0.8 velocity control (and
#: traction control) tops every rise 120-170 mm on a 280 mm run and 120-150 mm on 300 mm, and
#: neither tops a 100 or 180 mm riser, nor a 240 mm run; rises 120-160 mm on runs 280-300 mm
#: are 7 of those 8 scanned points topped by both (160/300 stuck). At 0.9/0.7 velocity control
#: tops one point of 35 (traction control 7), so the stratum keeps 1.0/0.8 only. Steps 2-3:
#: the scan measured three-step flights; a fourth step is not measured.
STRATA = (
    Stratum("l", "reference", (0.03, 0.07), (0.28, 0.32), (2, 3), FRICTION_PAIRS),
    Stratum("b", "building", (0.12, 0.16), (0.28, 0.30), (2, 3), FRICTION_PAIRS[4:]),
)


def generate(seed: int = 2026, training: int = 8, held_out: int = 16,
             seeds: int = 5) -> list[Scenario]:
    """The suite: the reference and building cases (training) plus ``training - 2`` and
    ``held_out`` points, split evenly over :data:`STRATA`, each drawn from its stratum's
    ranges and :data:`COMMON` (a Latin hypercube per factor within each stratum and set, so
    each range is covered evenly). Deterministic in ``seed``.
    """
    import numpy as np

    if training < 2 or held_out < 1:
        raise ValueError("generate: needs training >= 2 and held_out >= 1")
    rng = np.random.default_rng(seed)
    fixed = [Scenario(n, n, "training", jitter=0.001, offset=0.01, seeds=seeds)
             for n in ("reference", "building")]

    def draw(st: Stratum, n: int, split: str, tag: str, first: int) -> list[Scenario]:
        ranges = {**COMMON, "rise": st.rise, "run": st.run,
                  "steps": (st.steps[0] - 0.5, st.steps[1] + 0.499)}
        u = {k: (rng.permutation(n) + rng.uniform(size=n)) / n for k in [*ranges, "mu"]}
        out = []
        for i in range(n):
            v = {k: lo + (hi - lo) * float(u[k][i]) for k, (lo, hi) in ranges.items()}
            mu_s, mu_k = st.friction[min(int(u["mu"][i] * len(st.friction)),
                                         len(st.friction) - 1)]
            rise = round(v["rise"], 3)
            out.append(Scenario(
                f"{tag}{first + i:02d}-{st.tag}{rise * 1e3:.0f}", st.stairs, split, rise=rise,
                run=round(v["run"], 3), steps=round(v["steps"]), mu_s=mu_s, mu_k=mu_k,
                payload=round(v["payload"], 2), v_ref=round(v["v_ref"], 3),
                J=round(v["J"], 3), damping=round(v["damping"], 1),
                jitter=round(v["jitter"] * 1e3) / 1e3, offset=round(v["offset"], 3),
                seeds=seeds))
        return out

    out = list(fixed)
    for split, n, tag in (("training", training - 2, "t"), ("held-out", held_out, "h")):
        k = 1
        for j, st in enumerate(STRATA):
            m = n // len(STRATA) + (1 if j < n % len(STRATA) else 0)
            out += draw(st, m, split, tag, k)
            k += m
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def suite_toml(scenarios: list[Scenario], name: str = "stairs", description: str = "",
               generator_seed: int | None = None) -> str:
    """A suite file's text (see the module doc)."""
    lines = ["# A stairs scenario suite (stickslip_sim.stairs.suite; docs/stairs-results.md).",
             "# split: training (the controllers are tuned on these) or held-out (never used",
             "# to tune anything). Units: m, kg, m/s, kg m^2, N s/mm, s.", "[suite]",
             f"name = {_toml_value(name)}"]
    if description:
        lines.append(f"description = {_toml_value(description)}")
    if generator_seed is not None:
        lines.append(f"generator_seed = {generator_seed}")
    for s in scenarios:
        lines += ["", "[[scenario]]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in s.as_dict().items()]
    return "\n".join(lines) + "\n"


def write_suite(path: str | Path, scenarios: list[Scenario], **kw: Any) -> None:
    """Write a suite file atomically (see :func:`suite_toml`)."""
    from stickslip_fw.runtime.files import write_atomic

    write_atomic(Path(path), suite_toml(scenarios, **kw), force=True)
