"""The bus's default channels and the ``can.Bus`` keyword rules, shared by the config's
``[bus]`` table and the runtime's :func:`stickslip_fw.runtime.bus.open_bus` (a leaf: the
config never imports the runtime)."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from can.interfaces.udp_multicast import UdpMulticastBus

__all__ = ["DEFAULT_UDP_CHANNEL", "DEFAULT_VIRTUAL_CHANNEL", "RESERVED_BUS_KWARGS",
           "check_bus_kwargs"]

#: IPv4 group inside 224.0.0.0/4 (the route the private namespace adds): "239.74.163.2".
DEFAULT_UDP_CHANNEL: str = UdpMulticastBus.DEFAULT_GROUP_IPv4
#: Channel name shared by in-process virtual buses.
DEFAULT_VIRTUAL_CHANNEL = "stickslip"
#: options of their own (command line, [bus]); not through --bus-kwargs / [bus.kwargs]
RESERVED_BUS_KWARGS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "can_filters",
                       "receive_own_messages")


def check_bus_kwargs(kwargs: Mapping[str, Any], what: str = "bus keyword argument"
                     ) -> dict[str, Any]:
    """``kwargs`` for ``can.Bus`` without the keys that have options of their own."""
    for key in kwargs:
        if key in RESERVED_BUS_KWARGS:
            raise ValueError(f"{what} {key!r}: has an option of its own (-i, -c, -b, --fd, "
                             "--data-bitrate, --filter; [bus] interface, channel, bitrate, "
                             "fd, data_bitrate)")
        if not re.match(r"^[_a-zA-Z][_a-zA-Z0-9]*$", key):
            raise ValueError(f"{what} {key!r}: not a keyword argument name")
    return dict(kwargs)
