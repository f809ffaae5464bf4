"""The emulator's configuration (``[emulator]`` of ``config/robot.toml``) and the plant factory.

The firmware keeps ``[emulator]`` as an opaque table (it owns no plant parameters); this
module validates it into an :class:`EmulatorConfig` whose defaults are those of the sim-side
parameter classes (:class:`~stickslip_sim.plants.wheel.WheelParams`,
:class:`~stickslip_sim.plants.friction.FrictionParams`,
:class:`~stickslip_sim.plants.wheel.NormalForce`,
:class:`~stickslip_sim.plants.wheel.QuarterVehicle`,
:class:`~stickslip_sim.drives.model.DriveParams`): one source of defaults. Every error is a
:class:`~stickslip_fw.config.ConfigError`, one line naming the file and the key.

Plants are built by name (``[emulator] plant``) from a registry: ``"wheel"`` (independent
single-wheel plants, :class:`~stickslip_sim.plants.base.IndependentWheels`) is built in;
``"stairs"`` is ``stickslip_sim.stairs.build_plant(cfg)`` when that package exists.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any, Literal

from stickslip_fw.config import NODES, ConfigError, RobotConfig
from stickslip_fw.core import limits
from stickslip_fw.core.numbers import NumberError, positive_float

from stickslip_sim.drives.model import DriveMode, DriveModel, DriveParams
from stickslip_sim.plants.base import PLANT_DT, IndependentWheels, Plant
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.plants.wheel import (
    BlockedWheel,
    NormalForce,
    QuarterVehicle,
    WheelParams,
    WheelPlant,
)

__all__ = [
    "EMULATOR_KEYS",
    "PLANT_KINDS",
    "EmulatorConfig",
    "PlantUnavailableError",
    "build_drives",
    "build_plant",
    "emulator_config",
    "emulator_config_of",
    "own_step",
    "register_plant",
    "wheel_plant",
]

BodyKind = Literal["blocked", "vehicle"]
HEARTBEAT_PERIOD = 0.1  # [s] DRIVE_HEARTBEAT_n period


@dataclass(frozen=True, slots=True)
class EmulatorConfig:
    """What ``stickslip emulate`` plays: the plant and the drives' behaviour."""

    plant: str = "wheel"  # plant kind, a name in the registry (PLANT_KINDS)
    body: BodyKind = "blocked"  # wheel plant: "blocked" (v = 0) or "vehicle" (quarter car)
    wheel: WheelParams = field(default_factory=WheelParams)
    friction: FrictionParams = field(default_factory=FrictionParams)
    normal: NormalForce = field(default_factory=NormalForce)
    vehicle: QuarterVehicle = field(default_factory=QuarterVehicle)  # used if body = "vehicle"
    drive: DriveParams = field(default_factory=DriveParams)
    heartbeat_period: float = HEARTBEAT_PERIOD  # [s]
    #: [s] plant integration step; None: the plant's own (``wheel``: Table 2's 1 ms,
    #: ``stairs``: the contact's converged 0.5 ms); a value set here wins for every plant
    plant_dt: float | None = None

    def step(self, own: float) -> float:
        """The plant step [s]: ``plant_dt`` if set, else the plant's ``own``."""
        return self.plant_dt if self.plant_dt is not None else own


#: TOML key of ``[emulator]`` -> (group field of EmulatorConfig or None, field in the group).
_KEYS: dict[str, tuple[str | None, str]] = {
    "plant": (None, "plant"),
    "body": (None, "body"),
    "J": ("wheel", "J"), "B": ("wheel", "B"), "r": ("wheel", "r"),
    "mu_s": ("friction", "mu_s"), "mu_k": ("friction", "mu_k"),
    "v_s": ("friction", "v_s"), "v_k": ("friction", "v_k"),
    "N0": ("normal", "N0"), "N_amplitude": ("normal", "amplitude"), "N_freq": ("normal", "f"),
    "mass": ("vehicle", "mass"), "f_load": ("vehicle", "f_load"), "c_load": ("vehicle", "c_load"),
    "command_timeout": ("drive", "command_timeout"),
    "torque_limit": ("drive", "torque_limit"),
    "timeout_action": ("drive", "timeout_action"),
    "heartbeat_period": (None, "heartbeat_period"),
    "plant_dt": (None, "plant_dt"),
}
EMULATOR_KEYS = tuple(_KEYS)
_FIELD_KEYS = {v: k for k, v in _KEYS.items()}

_ACTIONS = {"hold": DriveMode.HOLD, "freewheel": DriveMode.FREEWHEEL}


class PlantUnavailableError(ValueError):
    """The configured plant kind cannot be built here (one line)."""


def _choice(key: str, value: Any, options: Iterable[str]) -> str:
    opts = tuple(options)
    if value not in opts:
        raise ValueError(f"{key}: must be one of {', '.join(repr(o) for o in opts)}; "
                         f"got {value!r}")
    return str(value)


def _positive(key: str, value: Any) -> float:
    try:
        return positive_float(value)
    except NumberError as exc:
        raise ValueError(f"{key}: {exc}") from None


_TQ = f"DRIVE_COMMAND torque encodes +-{limits.TORQUE_ENCODABLE} Nm"

#: Plausibility bounds of ``[emulator]`` (plant and drive), the simulator's own (the firmware
#: owns no plant parameter); the Bound type and the torque range are the firmware's.
EMULATOR_BOUNDS: Mapping[str, limits.Bound] = MappingProxyType({
    "J": limits.Bound(0.0, 100.0, "kg m^2", lo_open=True),
    "B": limits.Bound(0.0, 100.0, "N m s"),
    "r": limits.Bound(0.01, 1.0, "m"),
    "mu_s": limits.Bound(0.0, 5.0),
    "mu_k": limits.Bound(0.0, 5.0),
    "v_s": limits.Bound(0.0, 1.0, "m/s", lo_open=True),
    "v_k": limits.Bound(0.0, 1.0, "m/s", lo_open=True),
    "N0": limits.Bound(0.0, 10_000.0, "N"),
    "N_amplitude": limits.Bound(0.0, 10_000.0, "N"),
    "N_freq": limits.Bound(0.0, 100.0, "Hz"),
    "mass": limits.Bound(0.0, 1000.0, "kg", lo_open=True),
    "f_load": limits.Bound(-10_000.0, 10_000.0, "N"),
    "c_load": limits.Bound(0.0, 100_000.0, "N s/m"),
    "command_timeout": limits.Bound(0.001, 1.0, "s", why="a drive must react to a dead controller "
                                                    "within 1 s"),
    "heartbeat_period": limits.Bound(0.001, 10.0, "s"),
    "plant_dt": limits.Bound(1e-5, 1.0, "s"),
    "torque_limit": limits.Bound(0.0, limits.TORQUE_ENCODABLE, "Nm", lo_open=True, why=_TQ),
})


def emulator_config(
    table: Mapping[str, Any], name: str = "<config>", loop_period: float | None = None
) -> EmulatorConfig:
    """Validate an ``[emulator]`` table (flat TOML keys); ConfigError naming ``name`` and key.

    ``loop_period`` [s], when given, is the controller tick: ``plant_dt`` must not exceed it
    and ``command_timeout`` must not be shorter.
    """

    def err(key: str, reason: str) -> ConfigError:
        return ConfigError(name, f"[emulator] {key}: {reason}", key)

    if not isinstance(table, Mapping):
        raise ConfigError(name, f"emulator must be a table [emulator], got {table!r}")
    groups: dict[str | None, dict[str, Any]] = {}
    for key, value in table.items():
        if key not in _KEYS:
            raise err(key, f"unknown key (known: {', '.join(_KEYS)})")
        group, fname = _KEYS[key]
        try:
            if key == "plant":
                value = _choice(key, value, PLANT_KINDS)
            elif key == "body":
                value = _choice(key, value, ("blocked", "vehicle"))
            elif key == "timeout_action":
                value = _ACTIONS[_choice(key, value, _ACTIONS)]
            elif key in ("heartbeat_period", "plant_dt"):
                value = _positive(key, value)
            bound = EMULATOR_BOUNDS.get(key)  # plausibility (the one table of them)
            if bound is not None:
                bound.check(key, value)
        except limits.BoundError as exc:
            raise err(key, exc.reason) from None
        except ValueError as exc:
            raise err(key, str(exc).split(": ", 1)[1]) from None
        groups.setdefault(group, {})[fname] = value
    top = groups.pop(None, {})
    built: dict[str, Any] = {}
    for f in fields(EmulatorConfig):
        if f.name not in groups:
            continue
        try:
            built[f.name] = _GROUP_TYPES[f.name](**groups[f.name])
        except ValueError as exc:
            fname, _, reason = str(exc).partition(": ")
            raise err(_FIELD_KEYS.get((f.name, fname), fname), reason) from None
    cfg = EmulatorConfig(**top, **built)
    fr = cfg.friction
    if fr.mu_k > fr.mu_s:  # a surface whose sliding friction exceeds its grip: not a real one
        raise err("mu_k", f"must be <= mu_s ({fr.mu_s!r}), got {fr.mu_k!r}")
    if loop_period is not None:
        if cfg.plant_dt is not None and cfg.plant_dt > loop_period:
            raise err("plant_dt", f"must be <= the loop period ({loop_period!r}), got "
                                  f"{cfg.plant_dt!r}")
        if cfg.drive.command_timeout < loop_period:
            raise err("command_timeout", f"must be >= the loop period ({loop_period!r}), got "
                                         f"{cfg.drive.command_timeout!r}")
    return cfg


_GROUP_TYPES: dict[str, type] = {
    "wheel": WheelParams, "friction": FrictionParams, "normal": NormalForce,
    "vehicle": QuarterVehicle, "drive": DriveParams,
}


def emulator_config_of(cfg: RobotConfig) -> EmulatorConfig:
    """The validated ``[emulator]`` of a loaded robot configuration (errors name its file)."""
    name = str(cfg.source) if cfg.source is not None else "<config>"
    e = emulator_config(cfg.emulator, name, cfg.loop.period)
    # the emulated drives' torque limit is [drives] max_torque (one owner): derived when the
    # table omits it, refused when it says otherwise
    limit = cfg.drives.max_torque
    if "torque_limit" in cfg.emulator and e.drive.torque_limit != limit:
        raise ConfigError(name, "[emulator] torque_limit: must equal [drives] max_torque "
                          f"({limit:g} Nm: the emulated drives are those drives), got "
                          f"{e.drive.torque_limit!r}", "torque_limit")
    # the drives' encoders: the one counts per revolution of [drives] (lines, quadrature, gear)
    return replace(e, drive=replace(e.drive, counts_per_rev=cfg.drives.counts_per_rev,
                                    torque_limit=limit))


# --------------------------------------------------------------------------- plants

PlantFactory = Callable[[EmulatorConfig, tuple[int, ...]], Plant]
_REGISTRY: dict[str, PlantFactory] = {}
#: Plant kinds ``[emulator] plant`` accepts (the robot on stairs may not be built yet).
PLANT_KINDS: tuple[str, ...] = ("wheel", "stairs")


def register_plant(name: str, factory: PlantFactory) -> None:
    """Make ``build_plant`` build plant kind ``name`` with ``factory(cfg, nodes)``."""
    _REGISTRY[name] = factory


def wheel_plant(cfg: EmulatorConfig) -> WheelPlant:
    """The single-wheel model of ``cfg`` (Sect. 4.1 defaults)."""
    body = BlockedWheel() if cfg.body == "blocked" else cfg.vehicle
    return WheelPlant(cfg.wheel, cfg.friction, cfg.normal, body)


def _build_wheels(cfg: EmulatorConfig, nodes: tuple[int, ...]) -> Plant:
    return IndependentWheels(wheel_plant(cfg), nodes, cfg.step(PLANT_DT))


def _build_stairs(cfg: EmulatorConfig, nodes: tuple[int, ...]) -> Plant:
    # imported here: MuJoCo loads only for this plant (``--plant stairs``)
    try:
        mod = importlib.import_module(f"{__package__}.stairs")
    except ModuleNotFoundError as exc:
        if exc.name not in (f"{__package__}.stairs", f"{__package__}"):
            raise  # the package exists but something it imports is missing
        raise PlantUnavailableError(
            "plant 'stairs': the stickslip_sim.stairs package is missing (a broken install)"
        ) from None
    build = getattr(mod, "build_plant", None)
    if not callable(build):
        raise PlantUnavailableError(
            "plant 'stairs': stickslip_sim.stairs has no build_plant(cfg) (a broken install)")
    plant: Plant = build(cfg)
    missing = [n for n in nodes if n not in plant.nodes]
    if missing:
        raise ValueError(f"plant 'stairs': has no wheel for node(s) {missing}")
    return plant


register_plant("wheel", _build_wheels)
register_plant("stairs", _build_stairs)


def own_step(kind: str) -> float | None:
    """[s] the step plant kind ``kind`` runs at when ``[emulator] plant_dt`` is unset (None:
    a registered kind that does not say)."""
    if kind == "wheel":
        return PLANT_DT
    if kind == "stairs":  # its own module says (imported by name, as _build_stairs does)
        return float(importlib.import_module(f"{__package__}.stairs").plant_step(
            EmulatorConfig(plant="stairs")))
    return None


def build_plant(cfg: EmulatorConfig, nodes: Iterable[int] = NODES) -> Plant:
    """The plant of kind ``cfg.plant`` with wheels for ``nodes`` (PlantUnavailableError)."""
    factory = _REGISTRY.get(cfg.plant)
    if factory is None:
        raise PlantUnavailableError(
            f"plant {cfg.plant!r}: unknown (known: {', '.join(_REGISTRY)})")
    return factory(cfg, tuple(nodes))


def build_drives(cfg: EmulatorConfig, nodes: Iterable[int] = NODES) -> dict[int, DriveModel]:
    """One DriveModel per node id, all with ``cfg.drive`` (no plant inside)."""
    return {n: DriveModel(cfg.drive) for n in nodes}
