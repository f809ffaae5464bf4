"""The one set of bus options of every command that touches a bus, and how they resolve.

``-i/--interface`` (any python-can interface: socketcan, pcan, kvaser, slcan, gs_usb,
udp_multicast, virtual, ...), ``-c/--channel``, ``-b/--bitrate`` and, on commands that do
not have a robot config of their own, ``--config`` (its ``[bus]`` table); and, as python-can's
own tools (``can.logger``, ``can.viewer``) spell them, ``--fd``, ``--data-bitrate``,
``--filter ID:MASK|ID~MASK`` (hex, repeatable) and ``--bus-kwargs KEY=VALUE`` (repeatable;
over the config's ``[bus.kwargs]``). The latter four reach :func:`open_cli_bus` through the
click context (:class:`BusExtras`), so a command's signature does not change. Which bus is
opened (:func:`resolve_bus`), first match wins per setting:

1. the command line (``-i``, ``-c``, ``-b``);
2. the robot config's ``[bus]`` table, if the file has one (for the channel and bitrate only
   when ``-i`` is not given or names the same interface);
3. python-can's own configuration (``can.util.load_config``: ``CAN_INTERFACE``,
   ``CAN_CHANNEL``, ``CAN_BITRATE``, ``~/.canrc``, ``can.ini``...), merged the way ``can.Bus``
   merges it;
4. for ``run`` / ``emulate`` the built-in ``[bus]`` defaults (udp_multicast, which only opens
   inside a private network namespace); elsewhere a one-line error.

The bus is opened with :func:`stickslip_fw.runtime.bus.open_bus` (the project's transport rules).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, overload

import click
from stickslip_fw.core.limits import BITRATE_RANGE

from stickslip_cli.inputs import TOML_FILE

F = TypeVar("F", bound=Callable[..., Any])

__all__ = ["BusExtras", "BusSpec", "bus_options", "open_cli_bus", "python_can_config",
           "resolve_bus"]

_NOT_PASSED = ("interface", "channel", "receive_own_messages")
#: where the options' callbacks leave their values (``click.Context.meta``)
_META = "stickslip.bus_extras"


@dataclass(frozen=True)
class BusExtras:
    """``--fd``, ``--data-bitrate``, ``--filter``, ``--bus-kwargs`` as given (None / empty:
    not given)."""

    fd: bool | None = None
    data_bitrate: int | None = None
    filters: tuple[dict[str, int], ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_context(cls, ctx: click.Context | None = None) -> BusExtras:
        """What the current command's options said (defaults outside a command)."""
        ctx = ctx if ctx is not None else click.get_current_context(silent=True)
        if ctx is None:
            return cls()
        v = ctx.meta.get(_META, {})
        return cls(v.get("fd"), v.get("data_bitrate"), tuple(v.get("filters", ())),
                   dict(v.get("kwargs", {})))


def _store(key: str, parse: Callable[[Any], Any] | None = None) -> Callable[..., None]:
    def callback(ctx: click.Context, param: click.Parameter, value: Any) -> None:
        if parse is not None:
            try:
                value = parse(value)
            except ValueError as exc:
                raise click.BadParameter(str(exc)) from None
        ctx.meta.setdefault(_META, {})[key] = value

    return callback


def _filters(values: tuple[str, ...]) -> list[dict[str, int]]:
    from stickslip_fw.runtime.bus import parse_filters

    return [f for v in values for f in parse_filters(v)]


def _kwargs(values: tuple[str, ...]) -> dict[str, Any]:
    from stickslip_fw.runtime.bus import parse_bus_kwargs

    return parse_bus_kwargs(values)


@dataclass(frozen=True)
class BusSpec:
    """What to open: interface, channel, bitrate, other python-can options, and from where."""

    interface: str
    channel: str | None = None
    bitrate: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    source: str = "command line"

    def describe(self) -> str:
        b = f" at {self.bitrate} bit/s" if self.bitrate else ""
        return f"{self.interface} {self.channel or '(default channel)'}{b} (from {self.source})"


@overload
def bus_options(fn: F, *, config: bool = True) -> F: ...
@overload
def bus_options(fn: None = None, *, config: bool = True) -> Callable[[F], F]: ...
def bus_options(fn: F | None = None, *, config: bool = True) -> Any:
    """Decorator: ``-i/--interface``, ``-c/--channel``, ``-b/--bitrate`` [, ``--config``].

    ``config=False`` for commands that already take a robot ``--config`` (run, emulate): they
    pass their loaded config to :func:`open_cli_bus`.
    """
    if fn is None:
        return lambda f: bus_options(f, config=config)
    if config:
        fn = click.option(
            "--config", "bus_config", default=None,
            type=TOML_FILE,
            help="Robot config TOML whose [bus] table says which bus to open "
                 "(e.g. config/robot.toml).")(fn)
    fn = click.option(
        "--bus-kwargs", multiple=True, metavar="KEY=VALUE", expose_value=False,
        callback=_store("kwargs", _kwargs),
        help="Keyword argument of can.Bus for the interface (repeatable), as python-can's "
             "--bus-kwargs: e.g. --bus-kwargs app_name=MyApp --bus-kwargs serial=1234 "
             "(values: int, float, True/False, else text). Over the config's [bus.kwargs].")(fn)
    fn = click.option(
        "--filter", "filters", multiple=True, metavar="ID:MASK|ID~MASK", expose_value=False,
        callback=_store("filters", _filters),
        help="Receive filter, hex, as python-can's --filter (repeatable): ID:MASK passes "
             "frames with id & MASK == ID & MASK, ID~MASK those without; e.g. --filter "
             "180:7F8 (0x180-0x187: the drives' feedback).")(fn)
    fn = click.option(
        "--data-bitrate", type=click.IntRange(*BITRATE_RANGE), default=None,
        expose_value=False, callback=_store("data_bitrate"),
        help="CAN FD data-phase bit rate [bit/s]; needs --fd (or [bus] fd = true).")(fn)
    fn = click.option(
        "--fd/--no-fd", default=None, expose_value=False, callback=_store("fd"),
        help="CAN FD on the interfaces that support it. Default: [bus] fd, else off.")(fn)
    fn = click.option(
        "-b", "--bitrate", type=click.IntRange(*BITRATE_RANGE), default=None,
        help="Bit rate [bit/s] for interfaces that set it (pcan, kvaser, slcan, gs_usb, ...); "
             "socketcan takes it from `ip link`.")(fn)
    fn = click.option(
        "-c", "--channel", default=None,
        help="Bus channel (can0, vcan0, PCAN_USBBUS1, a multicast group, a virtual channel "
             "name). Default: [bus] channel, python-can's configuration, or the "
             "interface's default.")(fn)
    fn = click.option(
        "-i", "--interface", default=None,
        help="Any python-can interface: socketcan, pcan, kvaser, slcan, gs_usb, vector, "
             "udp_multicast (only inside a private network namespace), virtual, ... "
             "Default: --config's [bus], else python-can's configuration (CAN_INTERFACE, "
             "~/.canrc).")(fn)
    return fn


def python_can_config() -> dict[str, Any]:
    """python-can's own configuration (environment, ~/.canrc, can.ini), {} if none or broken."""
    import can

    try:
        cfg = dict(can.util.load_config())
    except (ValueError, TypeError, can.CanInterfaceNotImplementedError):
        return {}
    return {k: v for k, v in cfg.items() if v is not None}


def _of_bus_table(bus_cfg: Any) -> dict[str, Any]:
    """``[bus]``'s settings beyond the interface: channel, bitrate, fd, data_bitrate, kwargs."""
    out: dict[str, Any] = {**dict(getattr(bus_cfg, "kwargs", {}) or {}),
                           "channel": bus_cfg.channel or None}
    for k in ("bitrate", "data_bitrate"):
        if getattr(bus_cfg, k, None) is not None:
            out[k] = getattr(bus_cfg, k)
    if getattr(bus_cfg, "fd", False):
        out["fd"] = True
    return out


def resolve_bus(interface: str | None, channel: str | None, bitrate: int | None,
                cfg: Any = None, *, fallback_to_cfg: bool = False,
                extras: BusExtras | None = None) -> BusSpec:
    """Which bus the options mean (see the module docstring); ClickException if none.

    ``cfg``: a loaded ``RobotConfig`` or None. ``fallback_to_cfg``: use its ``[bus]`` even when
    the file had no ``[bus]`` table (the built-in defaults), after python-can's configuration.
    ``extras``: ``--fd``, ``--data-bitrate``, ``--filter``, ``--bus-kwargs`` (they win over
    ``[bus]`` and python-can's configuration, as -c and -b do).
    """
    from stickslip_fw.config import DEFAULT_CHANNELS

    ex = extras if extras is not None else BusExtras()
    bus_cfg: Any = getattr(cfg, "bus", None)
    explicit = bus_cfg is not None and bool(getattr(bus_cfg, "explicit", False))
    if interface is not None:
        given: dict[str, Any] = {"interface": interface}
        src = "command line"
        if explicit and bus_cfg.interface == interface:
            given.update(_of_bus_table(bus_cfg))
            src = "command line and [bus]"
    elif explicit:
        given = {"interface": bus_cfg.interface, **_of_bus_table(bus_cfg)}
        src = "[bus] of the config"
    else:
        given = {}
        src = "python-can configuration"
    if channel is not None:
        given["channel"] = channel
    if bitrate is not None:
        given["bitrate"] = bitrate
    given.update(ex.kwargs)
    if ex.fd is not None:
        given["fd"] = ex.fd
    if ex.data_bitrate is not None:
        given["data_bitrate"] = ex.data_bitrate
    if ex.filters:
        given["can_filters"] = [dict(f) for f in ex.filters]
    given = {k: v for k, v in given.items() if v is not None}
    # python-can's configuration fills what is not given, if it is about the same interface
    pc = python_can_config()
    if pc.get("interface") and ("interface" not in given
                                or pc["interface"] == given["interface"]):
        merged = {**pc, **given}
        if "interface" not in given:
            src = "python-can configuration"
        elif any(k not in given for k in pc):
            src += " and python-can configuration"
    else:
        merged = dict(given)
    if "interface" not in merged:
        if fallback_to_cfg and bus_cfg is not None:
            merged = {"interface": bus_cfg.interface, **_of_bus_table(bus_cfg),
                      **{k: v for k, v in given.items() if k != "interface"}}
            src = "built-in [bus] defaults"
        else:
            raise click.ClickException(
                "no CAN interface configured: pass -i/--interface (and -c/--channel), "
                "--config with a [bus] table, or configure python-can (CAN_INTERFACE, "
                "~/.canrc)")
    iface = str(merged["interface"])
    chan = merged.get("channel")
    if chan in (None, "") and iface in DEFAULT_CHANNELS and iface != "socketcan":
        chan = DEFAULT_CHANNELS[iface]
    if chan in (None, "") and iface == "socketcan":
        chan = DEFAULT_CHANNELS["socketcan"]
    br = merged.get("bitrate")
    extra = {k: v for k, v in merged.items() if k not in (*_NOT_PASSED, "bitrate")}
    if not extra.get("fd"):
        extra.pop("fd", None)
        if extra.get("data_bitrate") is not None:
            raise click.ClickException(
                f"--data-bitrate ({extra['data_bitrate']}) needs CAN FD: add --fd "
                "(or [bus] fd = true)")
    return BusSpec(iface, None if chan is None else str(chan),
                   None if br is None else int(br), extra, src)


def open_cli_bus(interface: str | None, channel: str | None, bitrate: int | None = None, *,
                 config_path: Path | None = None, cfg: Any = None,
                 fallback_to_cfg: bool = False, extras: BusExtras | None = None) -> Any:
    """Resolve the options and open the bus; any refusal is one line (ClickException).

    ``extras``: default the current command's ``--fd``/``--data-bitrate``/``--filter``/
    ``--bus-kwargs`` (:meth:`BusExtras.from_context`).
    """
    import can
    from stickslip_fw.runtime.bus import open_bus

    if cfg is None and config_path is not None:
        from stickslip_fw.config import ConfigError, load_config

        try:
            cfg = load_config(config_path)
        except ConfigError as exc:  # one line naming the file and key
            raise click.ClickException(str(exc)) from None
    spec = resolve_bus(interface, channel, bitrate, cfg, fallback_to_cfg=fallback_to_cfg,
                       extras=extras if extras is not None else BusExtras.from_context())
    kw = dict(spec.extra)
    if spec.bitrate is not None:
        kw["bitrate"] = spec.bitrate
    try:
        return open_bus(spec.interface, spec.channel, **kw)
    except (can.CanError, OSError, ValueError, NotImplementedError, ImportError,
            TypeError) as exc:
        s = str(exc).strip()
        msg = s.splitlines()[0] if s else type(exc).__name__
        raise click.ClickException(f"cannot open the bus: {msg}") from None
