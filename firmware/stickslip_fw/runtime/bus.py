"""Opening a python-can bus under the project's transport rules (docs/daemon.md "Running it").

- ``socketcan`` (``can0`` on the robot, ``vcan0`` on a developer machine): refused with
  :class:`BusUnavailable` when the kernel has no AF_CAN.
- ``udp_multicast`` (cross-process on one machine): refused unless this process is inside a
  private network namespace whose only interface is ``lo``. This is a safety rule: the frames
  must never reach a real network. The namespace is made by ``unshare -n`` + ``ip link set lo
  up`` + ``ip route add 224.0.0.0/4 dev lo`` (see ``stickslip_fw.runtime.netns``).
- ``virtual``: in-process, passed through.
- Other python-can interfaces (USB adapters etc.) are passed through.

Options as python-can's own tools (``can.logger``, ``can.viewer``) take them:
:func:`parse_filters` reads ``ID:MASK`` / ``ID~MASK`` (hex), :func:`parse_bus_kwargs`
``KEY=VALUE``, :func:`check_bus_kwargs` refuses ``data_bitrate`` without ``fd``. An inverse
filter (``ID~MASK``: the frames that do *not* match) is a kernel filter on socketcan
(``CAN_INV_FILTER``); elsewhere :func:`open_bus` expands it into the positive filters that
python-can's software filtering ORs to the same set.

python-can's ``UdpMulticastBus`` hears its own frames (multicast loopback) and marks every
received frame ``is_rx=True``; it also refuses ``receive_own_messages=True``. :func:`open_bus`
therefore returns :class:`EchoFilteringUdpMulticastBus`, which tags what it sends and drops its
own echo (or, with ``receive_own_messages=True``, delivers it with ``is_rx=False`` like
socketcan does).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import re
import secrets
import socket
from collections.abc import Iterable, Mapping
from typing import Any

import can
from can.interfaces.udp_multicast import UdpMulticastBus

from stickslip_fw.busnames import (
    DEFAULT_UDP_CHANNEL,
    DEFAULT_VIRTUAL_CHANNEL,
    check_bus_kwargs,
)

__all__ = [
    "DEFAULT_UDP_CHANNEL",
    "DEFAULT_VIRTUAL_CHANNEL",
    "BusUnavailable",
    "EchoFilteringUdpMulticastBus",
    "check_bus_kwargs",
    "in_private_netns",
    "kernel_has_can",
    "netns_status",
    "open_bus",
    "parse_bus_kwargs",
    "parse_filters",
    "software_filters",
]

log = logging.getLogger(__name__)

#: python-can interfaces over a serial port: (module, package) they need and we check first
SERIAL_INTERFACES = {name: ("serial", "pyserial")
                     for name in ("slcan", "serial", "robotell", "seeedstudio")}

#: set by stickslip_fw.runtime.netns when it starts a process in a new namespace: the inode of the
#: namespace it was started from
HOST_NETNS_ENV = "STICKSLIP_HOST_NETNS"


class BusUnavailable(can.CanInitializationError):
    """The requested bus cannot (or must not) be opened here; ``str()`` is one line."""


# ---------------------------------------------------------------------------------------------
# python-can's command-line bus options: filters, keyword arguments

#: SocketCAN's inverse-filter bit in a filter's can_id (linux/can.h CAN_INV_FILTER)
CAN_INV_FILTER = 0x20000000
_ID_BITS = 0x1FFFFFFF
_KWARG = re.compile(r"^(?P<name>[_a-zA-Z][_a-zA-Z0-9-]*)=(?P<value>\S*)$")


def parse_filters(text: str) -> list[dict[str, int]]:
    """python-can's ``--filter`` syntax, one or more items separated by spaces or commas.

    ``ID:MASK`` (hex) passes a frame when ``frame_id & MASK == ID & MASK``; ``ID~MASK`` when
    it does not (``can_id`` then carries :data:`CAN_INV_FILTER`). ValueError (one line) on
    anything else, ids or masks beyond 29 bits, or an inverse filter with mask 0 (which would
    pass nothing).
    """
    items = [t for t in re.split(r"[\s,]+", text.strip()) if t]
    if not items:
        raise ValueError(f"filter {text!r}: expected ID:MASK or ID~MASK (hex), e.g. 181:7F8")
    out = []
    for item in items:
        sep = ":" if ":" in item else "~" if "~" in item else None
        parts = item.split(sep) if sep else []
        try:
            if len(parts) != 2:
                raise ValueError
            can_id, mask = int(parts[0], 16), int(parts[1], 16)
        except ValueError:
            raise ValueError(f"filter {item!r}: expected ID:MASK or ID~MASK (hex), "
                             "e.g. 181:7F8") from None
        if not (0 <= can_id <= _ID_BITS and 0 <= mask <= _ID_BITS):
            raise ValueError(f"filter {item!r}: id and mask must be 0..1FFFFFFF")
        if sep == "~" and mask == 0:
            raise ValueError(f"filter {item!r}: an inverse filter with mask 0 passes nothing")
        out.append({"can_id": can_id | (CAN_INV_FILTER if sep == "~" else 0), "can_mask": mask})
    return out


def software_filters(filters: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """``filters`` for python-can's software filtering (which ORs them and knows no inverse):
    each inverse filter becomes one positive filter per mask bit (that bit differs)."""
    out: list[dict[str, Any]] = []
    for f in filters:
        can_id, mask = int(f["can_id"]), int(f["can_mask"])
        if not can_id & CAN_INV_FILTER:
            out.append(dict(f))
            continue
        extra = {k: v for k, v in f.items() if k not in ("can_id", "can_mask")}
        for bit in range(29):
            b = 1 << bit
            if mask & b:
                out.append({"can_id": ~can_id & b, "can_mask": b, **extra})
    return out


def parse_bus_kwargs(items: Iterable[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items as python-can's ``--bus-kwargs``: values cast by
    ``can.util.cast_from_string`` (int, float, bool, else str); ``-`` in a key becomes ``_``.
    ValueError (one line) on a malformed item or a key that has an option of its own."""
    from can.util import cast_from_string

    out: dict[str, Any] = {}
    for item in items:
        for tok in item.split():
            m = _KWARG.match(tok)
            if not m:
                raise ValueError(f"bus keyword argument {tok!r}: expected KEY=VALUE, "
                                 "e.g. rx_queue_size=100")
            key = m["name"].replace("-", "_")
            out[key] = cast_from_string(m["value"])
    return check_bus_kwargs(out, "bus keyword argument")


# ---------------------------------------------------------------------------------------------
# Environment probes


def kernel_has_can() -> bool:
    """True if a raw AF_CAN socket can be created (the kernel has SocketCAN)."""
    af_can = getattr(socket, "AF_CAN", None)
    if af_can is None:
        return False
    try:
        s = socket.socket(af_can, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    s.close()
    return True


def _interfaces(proc: str = "/proc") -> list[str]:
    """Network interfaces of *this process's* namespace, from ``/proc/self/net/dev``.

    (Not ``/sys/class/net``: sysfs shows the namespace it was mounted in, so after a plain
    ``unshare -n`` it still lists the host's interfaces.)
    """
    with open(os.path.join(proc, "self", "net", "dev"), encoding="ascii") as f:
        lines = f.read().splitlines()[2:]
    return [line.split(":", 1)[0].strip() for line in lines if ":" in line]


def _netns_ino(pid: str, proc: str = "/proc") -> int:
    return os.stat(os.path.join(proc, pid, "ns", "net")).st_ino


def _ppid(pid: str, proc: str = "/proc") -> str | None:
    try:
        with open(os.path.join(proc, pid, "status"), encoding="ascii") as f:
            for line in f:
                if line.startswith("PPid:"):
                    ppid = line.split()[1]
                    return None if ppid == "0" else ppid
    except OSError:
        return None
    return None


def netns_status(proc: str = "/proc") -> tuple[bool, str]:
    """``(private, reason)``: is this process in a private, loopback-only network namespace?

    Private means: the only interface is ``lo`` AND the namespace differs from PID 1's (if PID
    1's is not readable, as in some sandboxes, from that of an ancestor process). Reads /proc
    only; opens no socket.
    """
    try:
        ifaces = _interfaces(proc)
        own = _netns_ino("self", proc)
    except OSError as exc:
        return False, f"cannot inspect the network namespace: {exc}"
    others = sorted(i for i in ifaces if i != "lo")
    if others:
        return False, f"the network namespace has non-loopback interfaces: {', '.join(others)}"
    try:
        if _netns_ino("1", proc) == own:
            return False, "same network namespace as PID 1 (the machine's)"
        return True, "private network namespace (differs from PID 1's), only lo"
    except OSError:
        pass
    host = os.environ.get(HOST_NETNS_ENV, "")
    if host.isdigit() and int(host) != own:
        return True, "private network namespace (differs from the one it was started from), only lo"
    pid: str | None = _ppid("self", proc)
    while pid is not None:
        try:
            if _netns_ino(pid, proc) != own:
                return True, f"private network namespace (differs from ancestor PID {pid}), only lo"
        except OSError:
            pass
        pid = _ppid(pid, proc)
    return False, "cannot prove a private network namespace (PID 1 unreadable, no ancestor differs)"


def in_private_netns() -> bool:
    """True if this process is in a private network namespace whose only interface is ``lo``."""
    return netns_status()[0]


# ---------------------------------------------------------------------------------------------
# udp_multicast with own-echo filtering

_BOOL_FIELDS = ("is_extended_id", "is_remote_frame", "is_error_frame", "is_fd", "bitrate_switch",
                "error_state_indicator", "is_rx")


def _decode_datagram(data: bytes, timestamp: float) -> can.Message | None:
    """A python-can udp_multicast datagram as a well-formed ``can.Message``, or None.

    Well-formed: msgpack of a mapping that ``can.Message`` accepts with ``check=True``, an
    integer arbitration id within 11 (29) bits, a bytes payload of at most 64 bytes, boolean
    flags, an integer DLC, a str/int/None channel.
    """
    from can.interfaces.udp_multicast.utils import unpack_message

    try:
        msg = unpack_message(data, replace={"timestamp": timestamp}, check=True)
    except Exception:  # msgpack errors, TypeError, ValueError, ...: not a frame
        return None
    fid = msg.arbitration_id
    if type(fid) is not int or not 0 <= fid < (1 << (29 if msg.is_extended_id is True else 11)):
        return None
    if not isinstance(msg.data, bytes | bytearray) or len(msg.data) > 64:
        return None
    if type(msg.dlc) is not int or not 0 <= msg.dlc <= 64:
        return None
    if any(type(getattr(msg, f)) is not bool for f in _BOOL_FIELDS):
        return None
    if msg.channel is not None and not isinstance(msg.channel, str | int):
        return None
    return msg



class EchoFilteringUdpMulticastBus(UdpMulticastBus):
    """``UdpMulticastBus`` that recognises its own frames coming back.

    On send, the frame's ``channel`` field (which python-can serialises with the frame) is set to
    a per-bus sender tag for the duration of the call and restored afterwards. A received frame
    carrying this bus's tag is its own echo: dropped (counted in ``own_echoes``), or delivered
    with ``is_rx=False`` if ``receive_own_messages`` is True. Every delivered frame's ``channel``
    is the multicast group. Frames from plain python-can udp_multicast buses are delivered.

    Timestamps of received frames are kernel receive times (SO_TIMESTAMPNS, CLOCK_REALTIME, s);
    the sender's ``timestamp`` is not carried.
    """

    def __init__(
        self,
        channel: str = DEFAULT_UDP_CHANNEL,
        port: int = 43113,
        hop_limit: int = 1,
        receive_own_messages: bool = False,
        fd: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(channel, port=port, hop_limit=hop_limit, fd=fd, **kwargs)
        self._group = channel
        self._own = bool(receive_own_messages)
        self.sender_tag = f"stickslip:{os.getpid()}:{secrets.token_hex(4)}"
        self.own_echoes = 0
        self.bad_datagrams = 0  # datagrams that were not valid CAN frames (dropped)
        self._fd_enabled = bool(fd)
        self.channel_info = f"udp_multicast {channel}:{port}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        saved = msg.channel
        msg.channel = self.sender_tag
        try:
            super().send(msg, timeout)
        finally:
            msg.channel = saved

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # Transport errors (the socket) propagate as python-can's CanOperationError; a
        # datagram that is not a valid CAN frame is dropped here and counted, so junk on the
        # group never raises out of recv() and never ends a caller's wait early (BusABC.recv
        # keeps waiting for the rest of its timeout).
        result = self._multicast.recv(timeout)
        if not result:
            return None, False
        data, _, timestamp = result
        msg = _decode_datagram(data, timestamp)
        if msg is None:
            self.bad_datagrams += 1
            return None, False
        if msg.is_fd and not self._fd_enabled:
            return None, False
        own = msg.channel == self.sender_tag
        msg.channel = self._group
        if own:
            self.own_echoes += 1
            if not self._own:
                return None, False
            msg.is_rx = False
        return msg, False


# ---------------------------------------------------------------------------------------------
# open_bus


def open_bus(
    interface: str | None,
    channel: str | None,
    *,
    receive_own_messages: bool = False,
    **kwargs: Any,
) -> can.BusABC:
    """Open a python-can bus, enforcing the transport rules above.

    Args:
        interface: python-can interface name; None = interface, channel and options from
            python-can's configuration (``CAN_INTERFACE``, ``~/.canrc``...), which is then
            subject to the same rules.
        channel: channel (``"vcan0"``, a multicast group such as ``"239.74.163.2"``, a virtual
            channel name); None = the interface's default (:data:`DEFAULT_UDP_CHANNEL` for
            udp_multicast, :data:`DEFAULT_VIRTUAL_CHANNEL` for virtual).
        receive_own_messages: deliver frames this bus sent (``is_rx=False``).
        **kwargs: passed to the interface (e.g. ``port`` for udp_multicast, ``fd``,
            ``data_bitrate``, ``can_filters`` as :func:`parse_filters` gives them).

    Raises:
        BusUnavailable: one-line reason (no AF_CAN, not in a private namespace, device missing).
    """
    cfg: dict[str, Any] = dict(kwargs)
    if interface is not None:
        cfg["interface"] = interface
    if channel is not None:
        cfg["channel"] = channel
    if interface is None:
        try:
            cfg = dict(can.util.load_config(config=cfg))
        except (ValueError, can.CanInterfaceNotImplementedError) as exc:
            raise BusUnavailable(f"no CAN interface configured: {exc}") from None
    iface = str(cfg.pop("interface")).lower()
    chan = cfg.pop("channel", None)
    cfg.pop("receive_own_messages", None)
    need = SERIAL_INTERFACES.get(iface)
    if need is not None and importlib.util.find_spec(need[0]) is None:
        # checked before python-can imports the interface (it would only log a warning)
        raise BusUnavailable(f"{iface} needs the {need[1]} package, not installed: "
                             f"pip install {need[1]}")
    if cfg.get("data_bitrate") is not None and not cfg.get("fd"):
        raise BusUnavailable(f"{iface}: a data bit rate needs CAN FD (--fd, [bus] fd = true)")
    if cfg.get("can_filters") and iface != "socketcan":  # software filtering: no inverse
        cfg["can_filters"] = software_filters(cfg["can_filters"])

    if iface == "socketcan":
        if not kernel_has_can():
            raise BusUnavailable(
                f"socketcan {chan or ''}: this kernel has no CAN support "
                "(AF_CAN socket creation fails); use udp_multicast in a private netns or virtual"
            )
        try:
            return can.Bus(
                interface="socketcan",
                channel=chan,
                receive_own_messages=receive_own_messages,
                ignore_config=True,
                **cfg,
            )
        except (OSError, can.CanError) as exc:
            raise BusUnavailable(f"socketcan {chan}: cannot open: {exc}") from None

    if iface == "udp_multicast":
        chan = chan or DEFAULT_UDP_CHANNEL
        private, why = netns_status()
        if not private:
            raise BusUnavailable(
                f"udp_multicast refused: {why}; run inside a private network namespace "
                "(unshare -n, lo up, route 224.0.0.0/4 dev lo), see stickslip_fw.runtime.netns"
            )
        try:
            return EchoFilteringUdpMulticastBus(
                str(chan), receive_own_messages=receive_own_messages, **cfg
            )
        except (OSError, can.CanError) as exc:
            raise BusUnavailable(
                f"udp_multicast {chan}: cannot open ({exc}); is lo up and "
                "`ip route add 224.0.0.0/4 dev lo` done?"
            ) from None

    if iface == "virtual":
        return can.Bus(
            interface="virtual",
            channel=chan or DEFAULT_VIRTUAL_CHANNEL,
            receive_own_messages=receive_own_messages,
            ignore_config=True,
            **cfg,
        )

    try:
        return can.Bus(
            interface=iface,
            channel=chan,
            receive_own_messages=receive_own_messages,
            ignore_config=True,
            **cfg,
        )
    except (OSError, can.CanError) as exc:
        raise BusUnavailable(f"{iface} {chan}: cannot open: {exc}") from None
