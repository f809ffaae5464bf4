"""Named stairs: the shipped stairs files, what each is climbed with, and the sweep family.

Each file in ``data/`` with a ``[stairs]`` table and a ``[climb]`` table (``robot``: the robot
file next to it that climbs it by default, ``mu_s``/``mu_k``: the surface's friction,
``description``) is a named stairs: ``reference`` (``stairs.toml``, the paper's 50 mm case)
and ``building`` (``building.toml``, a 160 mm flight). A ``[family]`` table (``rises``,
``runs`` [m], ``steps``, ``landing``) spans the stairs of a sweep: every rise with every run.
No MuJoCo import here.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from stickslip_sim.stairs.geometry import (
    DATA,
    GeometryError,
    RobotGeometry,
    Stairs,
    _num,
    _read,
    load_robot,
    load_stairs,
)

__all__ = ["STAIRS_FILES", "NamedStairs", "family", "named_stairs", "resolve_stairs"]

#: name -> file in ``data/``
STAIRS_FILES: dict[str, str] = {"reference": "stairs.toml", "building": "building.toml"}


@dataclass(frozen=True)
class NamedStairs:
    """A stairs file and how it is climbed by default."""

    name: str
    path: Path
    stairs: Stairs
    robot_path: Path  # [robot] file climbing it when no geometry is given
    mu_s: float  # [-] the surface's static friction
    mu_k: float  # [-] kinetic
    description: str

    def robot(self) -> RobotGeometry:
        """The default robot of these stairs."""
        return load_robot(self.robot_path)

    def as_dict(self) -> dict[str, Any]:
        s = self.stairs
        return {"name": self.name, "file": str(self.path), "rise": s.rise, "run": s.run,
                "steps": s.steps, "top": s.top, "first_riser": s.first_riser,
                "landing": s.landing, "robot": self.robot_path.name, "mu_s": self.mu_s,
                "mu_k": self.mu_k, "description": self.description}


def _named(name: str, path: Path) -> NamedStairs:
    data = _read(path)
    climb = data.get("climb", {})
    where = f"{path.name}: [climb]"
    if not isinstance(climb, dict):
        raise GeometryError(f"{where}: must be a table")
    unknown = set(climb) - {"robot", "mu_s", "mu_k", "description"}
    if unknown:
        raise GeometryError(f"{where} {sorted(unknown)[0]}: unknown key")
    # a robot named relative to the stairs file; none: today's robot
    robot = path.parent / str(climb["robot"]) if "robot" in climb else DATA / "robot.toml"
    mu_s = _num(f"{where} mu_s", climb.get("mu_s", 0.7))
    mu_k = _num(f"{where} mu_k", climb.get("mu_k", 0.5))
    if not 0.0 < mu_k < mu_s:
        raise GeometryError(f"{where} mu_k: must be in (0, mu_s = {mu_s:g}), got {mu_k:g}")
    return NamedStairs(name, path, load_stairs(path), robot, mu_s, mu_k,
                       str(climb.get("description", name)))


def named_stairs() -> dict[str, NamedStairs]:
    """Every shipped stairs file by name."""
    return {n: _named(n, DATA / f) for n, f in STAIRS_FILES.items()}


def resolve_stairs(name_or_path: str | Path) -> NamedStairs:
    """A shipped name (``reference``, ``building``) or a stairs TOML file (its ``[climb]``
    table optional: default today's robot at mu_s 0.7 / mu_k 0.5)."""
    key = str(name_or_path)
    if key in STAIRS_FILES:
        return _named(key, DATA / STAIRS_FILES[key])
    p = Path(name_or_path)
    if not p.is_file():
        raise GeometryError(f"stairs: {key!r} is neither a shipped stairs "
                            f"({', '.join(STAIRS_FILES)}) nor a file")
    return _named(p.stem, p)


def family(name: str = "building") -> list[Stairs]:
    """The sweep family of a named stairs (its ``[family]`` table): every rise x run, in
    file order (rise outer)."""
    ns = resolve_stairs(name)
    fam = _read(ns.path).get("family")
    if not isinstance(fam, dict):
        raise GeometryError(f"{ns.path.name}: has no [family] table")
    try:
        rises = [_num("[family] rises", v) for v in fam["rises"]]
        runs = [_num("[family] runs", v) for v in fam["runs"]]
    except (KeyError, TypeError):
        raise GeometryError(f"{ns.path.name}: [family] needs lists rises and runs") from None
    steps = int(fam.get("steps", 2))
    landing = _num("[family] landing", fam.get("landing", ns.stairs.landing))
    out = []
    for h in rises:
        for w in runs:
            try:
                out.append(replace(ns.stairs, rise=h, run=w, steps=steps, landing=landing))
            except GeometryError as exc:
                raise GeometryError(f"{ns.path.name}: [family] {exc}") from None
    return out
