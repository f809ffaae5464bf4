"""The robot configuration file (TOML): loaded into frozen, validated dataclasses.

Every table and key is documented, with its default, in ``config/robot.toml``. Loading checks
types, ranges and cross-field rules; an unknown table or key is an error too. Every error is a
:class:`ConfigError` whose message is one line naming the file and the key::

    robot.toml: [traction] alpha_max: must be > alpha_min (-0.7), got -1.0

Controller tables are validated by the core's own parameter classes
(:class:`~stickslip_fw.core.params.TractionParams`, :class:`~stickslip_fw.core.params.PIDParams`);
their ``period`` is the loop period, so it is not a key of its own. The ``[emulator]`` table
describes the plant and drives that ``stickslip emulate`` plays: the firmware owns no plant
parameters and does not import the simulator, so it keeps that table as an opaque, read-only
mapping (:attr:`RobotConfig.emulator`) that the simulator's own config module validates,
with errors in the same one-line form.

:func:`save_tuning` writes accepted tuning values back into the file atomically (temporary file
in the same folder, then ``os.replace``: :func:`stickslip_fw.files.replace_atomic`),
keeping comments and layout (tomlkit).
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

from stickslip_fw.busnames import DEFAULT_UDP_CHANNEL, DEFAULT_VIRTUAL_CHANNEL
from stickslip_fw.core import limits
from stickslip_fw.core.encoder import counts_per_rev
from stickslip_fw.core.numbers import (
    NumberError,
    finite_float,
    non_negative_float,
    positive_float,
)
from stickslip_fw.core.params import (
    DEFAULT_PERIOD,
    ParameterError,
    PIDParams,
    TractionParams,
    Variant,
    replace_validated,
)
from stickslip_fw.node.setup import ControllerKind, IntegrityPolicy, TuningPolicy, WheelSetup
from stickslip_fw.profilenames import DEFAULT_PROFILE, PROFILES

__all__ = [
    "DEFAULT_CHANNELS",
    "INTERFACES",
    "NODES",
    "BusConfig",
    "ConfigError",
    "IntegrityConfig",
    "LoopConfig",
    "RobotConfig",
    "RtSettings",
    "TuningConfig",
    "default_config",
    "load_config",
    "save_tuning",
    "wheel_setups",
]

INTERFACES = ("socketcan", "udp_multicast", "virtual")
DEFAULT_CHANNELS = {
    "socketcan": "can0",
    "udp_multicast": DEFAULT_UDP_CHANNEL,
    "virtual": DEFAULT_VIRTUAL_CHANNEL,
}
NODES = (1, 2, 3, 4, 5, 6)  # left front, left middle, left rear, right front, ...
#: Paper set-up (Sect. 5): front wheels PID velocity control, middle and rear traction control.
#: The robot's shipped traction controller: the governed variant (docs/controller.md), with
#: the parameters that won on the robot model (docs/stairs-results.md). The paper's literal
#: algorithm with Table 2 is ``TractionParams()`` (``variant = "literal"``).
ROBOT_TRACTION = TractionParams(
    variant=Variant.GOVERNED, alpha_max=8.0, release=0.45, restick_alpha=-2.6, hold_time=0.9,
    k_i=10.0, k_slow=0.9, slow_band=0.5, gov_kp=2.2, gov_ki=7.3, sigma=100.0)
#: The robot's front-wheel PID (and the daemon's --controller velocity): tuned with the
#: traction wheels above. The paper's default gains are ``PIDParams()`` (kp 3, ki 30).
ROBOT_VELOCITY = PIDParams(kp=0.85, ki=1.75)

PAPER_WHEELS: Mapping[int, ControllerKind] = MappingProxyType(
    {1: "velocity", 2: "traction", 3: "traction", 4: "velocity", 5: "traction", 6: "traction"}
)
TUNING_SECTIONS = ("traction", "velocity")


class ConfigError(ValueError):
    """A configuration file is unreadable or invalid; ``str()`` is one line."""

    def __init__(self, where: str, message: str, key: str | None = None) -> None:
        super().__init__(f"{where}: {message}")
        self.where = where
        self.key = key


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True, slots=True)
class BusConfig:
    """``[bus]``: which python-can bus to open."""

    interface: str = "udp_multicast"  # any python-can interface (socketcan, pcan, virtual...)
    channel: str = DEFAULT_UDP_CHANNEL  # default depends on the interface ("" = its default)
    bitrate: int | None = None  # [bit/s] for interfaces that set it; None = the interface's
    fd: bool = False  # CAN FD
    data_bitrate: int | None = None  # [bit/s] CAN FD data phase (needs fd)
    #: ``[bus.kwargs]``: further keyword arguments of ``can.Bus`` (interface-specific)
    kwargs: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    # the file has a [bus] table (else python-can's configuration is asked first)
    explicit: bool = field(default=False, compare=False)


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """``[loop]``: the controller tick."""

    period: float = DEFAULT_PERIOD  # [s] tick period (SYNC rate)
    collect_deadline: float = 0.006  # [s] after SYNC, stop waiting for feedback
    stale_limit: float = 0.05  # [s] feedback missing longer -> the wheel's safe action
    safe_action: Literal["hold", "zero"] = "hold"  # HOLD (brake) command, or zero torque
    spin_us: int = 200  # [us] busy-wait the last part before each deadline
    trace: str = ""  # per-tick trace CSV path ("" = none); relative to the config file

    @property
    def period_ns(self) -> int:
        return round(self.period * 1e9)


@dataclass(frozen=True, slots=True)
class RtSettings:
    """``[rt]``: real-time process setup, applied when permitted."""

    priority: int = 80  # SCHED_FIFO priority 1..99, 0 = leave the scheduler alone
    cpus: tuple[int, ...] = (1,)  # CPU affinity of the loop thread, [] = leave alone
    mlockall: bool = True  # lock current and future memory
    gc_freeze: bool = True  # gc.freeze() + gc.disable() after warm-up

    @property
    def requested(self) -> bool:
        return bool(self.priority or self.cpus or self.mlockall or self.gc_freeze)


@dataclass(frozen=True, slots=True)
class TuningConfig:
    """``[tuning]``: tuning over CAN (``stickslip tune``); off unless enabled."""

    enabled: bool = False
    rate: float = 10.0  # [requests/s] token-bucket rate (refusals count too)
    burst: int = 10  # [requests]

    def policy(self) -> TuningPolicy:
        return TuningPolicy(self.enabled, self.rate, self.burst)


@dataclass(frozen=True, slots=True)
class IntegrityConfig:
    """``[integrity]``: reactions to a second controller and to drives in the wrong state.

    ``foreign_controller``: ``safe_stop`` (the default: every wheel in its safe action,
    confirmed from the drives, and the run fails) or ``warn`` (an explicit opt-in: counted,
    the run fails all the same, the summary says it was not acted on)."""

    foreign_controller: Literal["warn", "safe_stop"] = "safe_stop"
    drive_state: Literal["warn", "safe_stop"] = "warn"


@dataclass(frozen=True, slots=True)
class DrivesConfig:
    """``[drives]``: the drive profile and, for ``cia402``, units, heartbeats and timeouts."""

    profile: str = DEFAULT_PROFILE  # one of stickslip_fw.profilenames.PROFILES
    #: [Nm] per unit of 0x6076 motor rated torque (read at boot): EPOS4 1e-6 (uNm);
    #: CiA 402 itself says mNm (1e-3)
    rated_torque_unit: float = 1e-6
    gear_ratio: float = 80.0  # wheel turns 1 : motor turns gear_ratio
    encoder_lines: int = 500  # [lines/motor rev] the motor encoder (EPOS4: its 0x3000 data)
    quadrature: int = 4  # [counts/line] 4: quadrature decoding (x4); 1: counts given directly
    efficiency: float = 0.9  # gearhead efficiency: wheel torque = motor torque x ratio x eff
    max_torque: float = 10.0  # [Nm] at the wheel: the drive-side limit written to 0x6072
    heartbeat_ms: int = 100  # producer heartbeat of the drives (0x1017) and the controller
    consumer_ms: int = 300  # heartbeat consumer time on both sides (0x1016 on the drives)
    controller_id: int = 127  # the controller's node id (its heartbeat is 0x700 + id)
    boot_timeout: float = 3.0  # [s] for the boot-up of every node after reset communication
    step_timeout: float = 0.5  # [s] per SDO transfer and per CiA 402 state transition

    @property
    def counts_per_rev(self) -> int:
        """[counts/wheel rev] encoder_lines x quadrature x gear_ratio (default 160,000)."""
        return counts_per_rev(self.encoder_lines, self.quadrature, self.gear_ratio)


@dataclass(frozen=True)
class RobotConfig:
    """The whole configuration. ``source`` is the file it came from (None for defaults)."""

    bus: BusConfig = field(default_factory=BusConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    rt: RtSettings = field(default_factory=RtSettings)
    traction: TractionParams = field(default_factory=lambda: ROBOT_TRACTION)
    velocity: PIDParams = field(default_factory=lambda: ROBOT_VELOCITY)
    wheels: Mapping[int, ControllerKind] = field(default_factory=lambda: PAPER_WHEELS)
    #: ``[emulator]`` as read, not validated here (the simulator's table, see the module doc)
    emulator: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    source: Path | None = None
    tuning: TuningConfig = field(default_factory=TuningConfig)
    integrity: IntegrityConfig = field(default_factory=IntegrityConfig)
    drives: DrivesConfig = field(default_factory=DrivesConfig)

    def integrity_policy(self) -> IntegrityPolicy:
        return IntegrityPolicy(self.integrity.foreign_controller, self.integrity.drive_state)

    def trace_path(self) -> Path | None:
        """``[loop] trace`` as a path (relative to the config file's folder), None if unset."""
        if not self.loop.trace:
            return None
        p = Path(self.loop.trace).expanduser()
        if not p.is_absolute() and self.source is not None:
            p = self.source.parent / p
        return p


def default_config() -> RobotConfig:
    """The configuration with every default (what an empty file gives)."""
    return RobotConfig()


# --------------------------------------------------------------------------- value checks

_Check = Callable[[str, Any], Any]


class _BadValueError(Exception):
    """Internal: a value is invalid; the message is the reason."""


def _checked(check: Callable[[Any], float], v: Any) -> float:
    try:
        return check(v)
    except NumberError as exc:
        raise _BadValueError(str(exc)) from None


def _number(v: Any) -> float:
    return _checked(finite_float, v)


def _positive(v: Any) -> float:
    return _checked(positive_float, v)


def _non_negative(v: Any) -> float:
    return _checked(non_negative_float, v)


def _int(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _BadValueError(f"must be an integer, got {v!r}")
    return v


def _bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise _BadValueError(f"must be true or false, got {v!r}")
    return v


def _string(v: Any) -> str:
    if not isinstance(v, str):
        raise _BadValueError(f"must be a string, got {v!r}")
    return v


def _choice(*options: str) -> Callable[[Any], str]:
    def check(v: Any) -> str:
        if v not in options:
            raise _BadValueError(f"must be one of {', '.join(repr(o) for o in options)}; got {v!r}")
        return str(v)

    return check


def _priority(v: Any) -> int:
    p = _int(v)
    if not (p == 0 or 1 <= p <= 99):
        raise _BadValueError(f"must be 0 (none) or a SCHED_FIFO priority 1..99, got {v!r}")
    return p


def _cpus(v: Any) -> tuple[int, ...]:
    if not isinstance(v, list):
        raise _BadValueError(f"must be a list of CPU numbers, e.g. [1], got {v!r}")
    for c in v:
        if isinstance(c, bool) or not isinstance(c, int) or c < 0:
            raise _BadValueError(f"must be a list of non-negative integers, got {v!r}")
    if len(set(v)) != len(v):
        raise _BadValueError(f"lists a CPU twice: {v!r}")
    return tuple(v)


def _spin(v: Any) -> int:
    s = _int(v)
    if s < 0:
        raise _BadValueError(f"must be >= 0, got {v!r}")
    return s


def _interface(v: Any) -> str:
    import can

    if not isinstance(v, str) or v not in can.interfaces.VALID_INTERFACES:
        raise _BadValueError(
            f"must be a python-can interface ({', '.join(INTERFACES)}, pcan, kvaser, slcan, "
            f"gs_usb, ...); got {v!r}")
    return v


def _bitrate(v: Any) -> int:
    b = _int(v)
    lo, hi = limits.BITRATE_RANGE
    if not lo <= b <= hi:
        raise _BadValueError(f"must be in {lo}..{hi} bit/s, got {v!r}")
    return b


_BUS: dict[str, Callable[[Any], Any]] = {"interface": _interface, "channel": _string,
                                         "bitrate": _bitrate, "fd": _bool,
                                         "data_bitrate": _bitrate}
_LOOP: dict[str, Callable[[Any], Any]] = {
    "period": _positive, "collect_deadline": _positive, "stale_limit": _positive,
    "safe_action": _choice("hold", "zero"), "spin_us": _spin, "trace": _string,
}
_TUNING: dict[str, Callable[[Any], Any]] = {"enabled": _bool, "rate": _positive, "burst": _int}
_INTEGRITY: dict[str, Callable[[Any], Any]] = {
    "foreign_controller": _choice("warn", "safe_stop"), "drive_state": _choice("warn", "safe_stop"),
}
def _node_id(v: Any) -> int:
    n = _int(v)
    if not 1 <= n <= 127:
        raise _BadValueError(f"must be a CANopen node id 1..127, got {v!r}")
    return n


def _ms(v: Any) -> int:
    n = _int(v)
    if not 10 <= n <= 60_000:
        raise _BadValueError(f"must be 10..60000 ms, got {v!r}")
    return n


#: plausibility bounds of the [drives] units: (key, low, high, unit)
DRIVES_BOUNDS = (
    ("rated_torque_unit", 1e-7, 1e-2, " Nm per 0x6076 increment (EPOS4: 1e-6, uNm)"),
    ("gear_ratio", 1.0, 1000.0, ""),
    ("boot_timeout", 0.01, 60.0, " s"),
    ("step_timeout", 0.005, 10.0, " s"),
)

_DRIVES: dict[str, Callable[[Any], Any]] = {
    "profile": _choice(*PROFILES), "rated_torque_unit": _positive,
    "gear_ratio": _positive, "efficiency": _positive, "max_torque": _positive,
    "heartbeat_ms": _ms, "consumer_ms": _ms, "controller_id": _node_id,
    "boot_timeout": _positive, "step_timeout": _positive,
    "encoder_lines": _int, "quadrature": _int,
}
#: the largest counts per wheel revolution: a wheel at 20 rev/s moves < 2**31 counts per second
MAX_COUNTS_PER_REV = 100_000_000
_RT: dict[str, Callable[[Any], Any]] = {
    "priority": _priority, "cpus": _cpus, "mlockall": _bool, "gc_freeze": _bool,
}
#: Keys of the controller tables: the parameter fields, less ``period`` (= [loop] period).
TRACTION_KEYS = tuple(f.name for f in fields(TractionParams) if f.name != "period")
VELOCITY_KEYS = tuple(f.name for f in fields(PIDParams) if f.name != "period")
_SECTIONS = ("bus", "loop", "rt", "traction", "velocity", "wheels", "emulator", "tuning",
             "integrity", "drives")
#: the largest config file read (a robot.toml is ~6 kB)
MAX_CONFIG_BYTES = 1 << 20


# --------------------------------------------------------------------------- loading


class _Loader:
    def __init__(self, name: str) -> None:
        self.name = name

    def err(self, section: str | None, key: str | None, reason: str) -> ConfigError:
        where = self.name
        msg = reason
        if section is not None and key is not None:
            msg = f"[{section}] {key}: {reason}"
        elif section is not None:
            msg = f"[{section}]: {reason}"
        return ConfigError(where, msg, key)

    def table(self, data: Mapping[str, Any], section: str) -> dict[str, Any]:
        t = data.get(section, {})
        if not isinstance(t, dict):
            raise self.err(None, None, f"{section} must be a table [{section}], got {t!r}")
        return t

    def checked(self, t: Mapping[str, Any], section: str,
                spec: Mapping[str, Callable[[Any], Any]]) -> dict[str, Any]:
        self.no_unknown(t, section, spec)
        out = {}
        for k, v in t.items():
            try:
                out[k] = spec[k](v)
            except _BadValueError as exc:
                raise self.err(section, k, str(exc)) from None
            b = limits.bound_for(section, k)
            if b is not None:
                try:
                    b.check(k, out[k])
                except limits.BoundError as exc:
                    raise self.err(section, k, exc.reason) from None
        return out

    def no_unknown(self, t: Mapping[str, Any], section: str, known: Any) -> None:
        for k in t:
            if k not in known:
                raise self.err(section, k, f"unknown key (known: {', '.join(known)})")

    def params(self, t: Mapping[str, Any], section: str, cls: type, keys: tuple[str, ...],
               base: Any = None, **fixed: Any) -> Any:
        """``cls`` from the table ``t`` over ``base`` (the robot's defaults) and ``fixed``."""
        self.no_unknown(t, section, keys)
        kw: dict[str, Any] = ({f.name: getattr(base, f.name) for f in fields(cls)}
                              if base is not None else {})
        kw.update(fixed)
        kw.update(t)
        try:
            return cls(**kw)
        except ParameterError as exc:
            raise self.err(section, exc.field, exc.reason) from None

    def bus(self, t: Mapping[str, Any], explicit: bool) -> BusConfig:
        """``[bus]``: the known keys checked (a typo is an error), ``[bus.kwargs]`` passed on."""
        from stickslip_fw.busnames import check_bus_kwargs

        t = dict(t)
        kw = t.pop("kwargs", {})
        for k in t:
            if k not in _BUS:
                raise self.err("bus", k, f"unknown key (known: {', '.join(_BUS)}; options of "
                               "the interface go into a [bus.kwargs] table)")
        bus_t = self.checked(t, "bus", _BUS)
        if not isinstance(kw, dict):
            raise self.err("bus", "kwargs", f"must be a table [bus.kwargs], got {kw!r}")
        for k, v in kw.items():
            if isinstance(v, dict | list) or v is None:
                raise self.err("bus.kwargs", k, f"must be a string, number or boolean, got {v!r}")
        try:
            kwargs = check_bus_kwargs(kw, "key")
        except ValueError as exc:
            raise self.err("bus.kwargs", None, str(exc)) from None
        if bus_t.get("data_bitrate") is not None and not bus_t.get("fd"):
            raise self.err("bus", "data_bitrate", "needs fd = true (CAN FD)")
        iface = bus_t.get("interface", "udp_multicast")
        chan = bus_t.get("channel") or DEFAULT_CHANNELS.get(iface, "")
        return BusConfig(iface, chan, bus_t.get("bitrate"), bus_t.get("fd", False),
                         bus_t.get("data_bitrate"), MappingProxyType(kwargs), explicit=explicit)

    def load(self, data: Mapping[str, Any], source: Path | None) -> RobotConfig:
        for k in data:
            if k not in _SECTIONS:
                raise self.err(None, None,
                               f"unknown table [{k}] (known: {', '.join(_SECTIONS)})")

        bus = self.bus(self.table(data, "bus"), explicit="bus" in data)

        loop = LoopConfig(**self.checked(self.table(data, "loop"), "loop", _LOOP))
        if loop.period > 1.0:
            raise self.err("loop", "period", f"must be <= 1 s, got {loop.period!r}")
        if loop.collect_deadline >= loop.period:
            raise self.err("loop", "collect_deadline",
                           f"must be < period ({loop.period!r}), got {loop.collect_deadline!r}")
        if loop.stale_limit < loop.period:
            raise self.err("loop", "stale_limit",
                           f"must be >= period ({loop.period!r}), got {loop.stale_limit!r}")
        if loop.spin_us * 1e-6 >= loop.period:
            raise self.err("loop", "spin_us",
                           f"must be shorter than the period ({loop.period!r} s), got "
                           f"{loop.spin_us!r}")

        rt = RtSettings(**self.checked(self.table(data, "rt"), "rt", _RT))

        traction = self.params(self.table(data, "traction"), "traction", TractionParams,
                               TRACTION_KEYS, base=ROBOT_TRACTION, period=loop.period)
        velocity = self.params(self.table(data, "velocity"), "velocity", PIDParams,
                               VELOCITY_KEYS, base=ROBOT_VELOCITY, period=loop.period)

        wheels = dict(PAPER_WHEELS)
        for k, v in self.table(data, "wheels").items():
            if not (k.isdigit() and int(k) in NODES):
                raise self.err("wheels", k, "not a drive node id (1..6)")
            try:
                wheels[int(k)] = _choice("traction", "velocity")(v)  # type: ignore[assignment]
            except _BadValueError as exc:
                raise self.err("wheels", k, str(exc)) from None

        emu = MappingProxyType(dict(self.table(data, "emulator")))

        tuning = TuningConfig(**self.checked(self.table(data, "tuning"), "tuning", _TUNING))
        integrity = IntegrityConfig(**self.checked(self.table(data, "integrity"), "integrity",
                                                   _INTEGRITY))
        drives = DrivesConfig(**self.checked(self.table(data, "drives"), "drives", _DRIVES))
        for key, lo, hi, unit in DRIVES_BOUNDS:
            v = getattr(drives, key)
            if not lo <= v <= hi:
                raise self.err("drives", key, f"must be in {lo:g}..{hi:g}{unit} (a plausible "
                               f"value), got {v!r}")
        if not 1 <= drives.encoder_lines <= 1_000_000:
            raise self.err("drives", "encoder_lines", "must be in 1..1000000 lines per motor "
                           f"revolution, got {drives.encoder_lines!r}")
        if drives.quadrature not in (1, 2, 4):
            raise self.err("drives", "quadrature", "must be 1, 2 or 4 counts per line, got "
                           f"{drives.quadrature!r}")
        try:
            cpr = drives.counts_per_rev
        except ValueError as exc:
            raise self.err("drives", "gear_ratio", str(exc)) from None
        if cpr > MAX_COUNTS_PER_REV:
            raise self.err("drives", "encoder_lines", f"counts per revolution {cpr} (lines x "
                           f"quadrature x gear_ratio) must be <= {MAX_COUNTS_PER_REV}")
        if drives.efficiency > 1.0:
            raise self.err("drives", "efficiency", f"must be <= 1, got {drives.efficiency!r}")
        if drives.max_torque > limits.TORQUE_ENCODABLE:
            raise self.err("drives", "max_torque", f"must be <= {limits.TORQUE_ENCODABLE} Nm, "
                           f"got {drives.max_torque!r}")
        # one torque limit: a command can never exceed what the drive is set to apply
        for section, p in (("traction", traction), ("velocity", velocity)):
            if p.tau_max > drives.max_torque:
                raise self.err(section, "tau_max", "must be <= [drives] max_torque "
                               f"({drives.max_torque:g} Nm, the drive's limit), got "
                               f"{p.tau_max!r}")
        if drives.consumer_ms <= drives.heartbeat_ms:
            raise self.err("drives", "consumer_ms", "must be longer than heartbeat_ms "
                           f"({drives.heartbeat_ms}), got {drives.consumer_ms!r}")
        if drives.controller_id in NODES:
            raise self.err("drives", "controller_id", "must not be a drive's node id "
                           f"({NODES[0]}..{NODES[-1]}), got {drives.controller_id!r}")
        for k in ("boot_timeout", "step_timeout"):
            if getattr(drives, k) > 60.0:
                raise self.err("drives", k, f"must be <= 60 s, got {getattr(drives, k)!r}")
        return RobotConfig(bus, loop, rt, traction, velocity,
                           MappingProxyType(dict(sorted(wheels.items()))), emu, source,
                           tuning, integrity, drives)


def load_config(path: str | Path) -> RobotConfig:
    """Read and validate a TOML config file; ConfigError (one line) on any problem."""
    p = Path(path)
    name = str(p)
    text = read_config_text(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(name, f"not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(name, "not valid TOML: nested too deeply") from None
    try:
        return _Loader(name).load(data, p.resolve())
    except RecursionError:
        raise ConfigError(name, "a value is nested too deeply") from None


def read_config_text(p: Path) -> str:
    """The text of a config file: a regular file (not a FIFO, device or folder), at most
    :data:`MAX_CONFIG_BYTES`, UTF-8 with an optional BOM. ConfigError (one line) otherwise.

    Opened with O_NONBLOCK so that a FIFO cannot hang the open; checked with fstat on the
    descriptor that is read, so it cannot be swapped in between.
    """
    import stat

    name = str(p)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ConfigError(name, f"cannot read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device"
                    if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "a folder"
                    if stat.S_ISDIR(st.st_mode) else "not a regular file")
            raise ConfigError(name, f"cannot read: {kind}, not a regular file")
        if st.st_size > MAX_CONFIG_BYTES:
            raise ConfigError(name, f"cannot read: {st.st_size} bytes, more than the "
                              f"{MAX_CONFIG_BYTES} a config may have")
        chunks = []
        total = 0
        while True:
            b = os.read(fd, 65536)
            if not b:
                break
            total += len(b)
            if total > MAX_CONFIG_BYTES:
                raise ConfigError(name, f"cannot read: more than {MAX_CONFIG_BYTES} bytes")
            chunks.append(b)
    except OSError as exc:
        raise ConfigError(name, f"cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    raw = b"".join(chunks)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(name, f"not UTF-8 text: {exc.reason}") from None
    return text[1:] if text.startswith("\ufeff") else text


def config_from_dict(data: Mapping[str, Any], name: str = "<config>",
                     source: Path | None = None) -> RobotConfig:
    """Validate an already-parsed TOML document (tests, embedded configs, merged files);
    ``source``: the file relative paths in it are relative to."""
    return _Loader(name).load(data, source)


def wheel_setups(cfg: RobotConfig, controller_override: str | None = None) -> list[WheelSetup]:
    """One :class:`WheelSetup` per drive node, in node order.

    ``controller_override``: None or ``"traction"`` = the ``[wheels]`` assignment (the paper's
    traction-control set-up: front wheels velocity, the others traction); ``"velocity"`` = every
    wheel PID velocity control (the conventional baseline).
    """
    if controller_override not in (None, "traction", "velocity"):
        raise ValueError(
            f"controller: must be 'traction' or 'velocity', got {controller_override!r}"
        )
    out = []
    for node, kind in sorted(cfg.wheels.items()):
        k: ControllerKind = "velocity" if controller_override == "velocity" else kind
        out.append(WheelSetup(node, k, cfg.traction, cfg.velocity, cfg.loop.stale_limit,
                              cfg.loop.safe_action))
    return out


# --------------------------------------------------------------------------- saving


def save_tuning(path: str | Path, section: str, values: Mapping[str, Any]) -> RobotConfig:
    """Write ``values`` into table ``[section]`` (traction|velocity) of the file, atomically.

    The whole configuration with the new values is validated first; nothing is written when
    anything is invalid (ConfigError naming the key). Comments and layout are kept (tomlkit).

    A symlink is kept: the file it points to is rewritten. The new text goes to a temporary
    file in the target's folder, is fsynced, gets the original's permission bits, owner and
    group, and replaces the file (``stickslip_fw.files.replace_atomic``). Concurrent saves are
    serialised by an exclusive ``flock`` on the target (re-taken if a concurrent save replaced
    it), and each reads the file under the lock, so no update is lost. Returns the new
    configuration.
    """
    import fcntl

    import tomlkit

    p = Path(path)
    name = str(p)
    if section not in TUNING_SECTIONS:
        raise ConfigError(name,
                          f"can only save tuning of [traction] or [velocity], not [{section}]")
    keys = TRACTION_KEYS if section == "traction" else VELOCITY_KEYS
    for k in values:
        if k not in keys:
            raise ConfigError(name, f"[{section}] {k}: unknown key (known: {', '.join(keys)})", k)
    if not values:
        return load_config(p)
    real = Path(os.path.realpath(p))
    while True:  # lock the file itself; retry if a concurrent save replaced it meanwhile
        try:
            lock_fd = os.open(real, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        except OSError as exc:
            raise ConfigError(name, f"cannot read: {exc.strerror or exc}") from None
        fcntl.flock(lock_fd, fcntl.LOCK_EX)
        try:
            same = os.fstat(lock_fd).st_ino == os.stat(real).st_ino
        except OSError:
            same = False
        if same:
            break
        os.close(lock_fd)
    try:
        cfg = load_config(real)
        current = cfg.traction if section == "traction" else cfg.velocity
        try:
            replace_validated(current, **dict(values))
        except ParameterError as exc:
            raise ConfigError(name, f"[{section}] {exc.field}: {exc.reason}", exc.field) from None

        text = read_config_text(real)
        doc = tomlkit.parse(text)
        if section not in doc:
            doc.add(section, tomlkit.table())
        table = doc[section]
        for k, v in values.items():
            table[k] = v
        new_text = tomlkit.dumps(doc)
        # Validate exactly what will be written.
        try:
            new_cfg = _Loader(name).load(tomllib.loads(new_text), p.resolve())
        except tomllib.TOMLDecodeError as exc:  # pragma: no cover - tomlkit writes valid TOML
            raise ConfigError(name, f"rewritten file would not be valid TOML: {exc}") from None
        st = os.stat(real)
        from stickslip_fw.files import replace_atomic

        try:
            replace_atomic(real, new_text, mode=st.st_mode & 0o7777,
                           owner=(st.st_uid, st.st_gid))
        except PermissionError:
            raise ConfigError(name, "cannot keep the file's owner and group "
                              f"({st.st_uid}:{st.st_gid}): not permitted; "
                              "nothing written") from None
        # a full disk: OutputFileError (one line), the file as it was, nothing left behind
    finally:
        os.close(lock_fd)  # releases the flock
    return new_cfg
