"""The runtime on the robot computer: the daemon, its scheduler, real-time set-up, the bus,
stop signals, atomic files, the trace and systemd notification.

See docs/daemon.md."""

from __future__ import annotations

from stickslip_fw._exports import lazy_exports

#: public name -> the module that defines it (imported on first use, PEP 562)
_EXPORTS: dict[str, str] = {
    "BusUnavailable": ".bus",
    "Daemon": ".daemon",
    "open_bus": ".bus",
    "read_trace": ".trace",
    "write_trace": ".trace",
}

__all__ = [
    "BusUnavailable",
    "Daemon",
    "open_bus",
    "read_trace",
    "write_trace",
]


__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
