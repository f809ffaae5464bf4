"""Library entry points of the robot's processes: the daemon (``stickslip run`` is a click shell
over :func:`run_daemon`) and the child-process form the harnesses start.

A child process is ``python -m stickslip_fw.runtime OPTIONS_JSON`` (the daemon),
``python -m stickslip_fw.buslog OPTIONS_JSON`` (the bus logger) or the simulation
package's ``emulate`` module (the drive emulator): one JSON object of the entry function's
keyword arguments (:func:`child_main`). It prints the summary as JSON
on stdout and exits 0; a refusal or a failed run is one line on stderr and exit 1, as the CLI.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import can

from stickslip_fw.runtime.stop import EarlySignals

__all__ = ["EntryError", "child_main", "daemon_main", "load", "open_bus_of", "run_daemon",
           "summary_failures", "write_summary"]


class EntryError(Exception):
    """A refusal or a failed run of an entry point: one line, exit 1."""


def load(config_path: str | Path | None) -> Any:
    """The robot config from the file, or the built-in defaults."""
    from stickslip_fw.config import default_config, load_config

    return load_config(config_path) if config_path is not None else default_config()


def check_outputs(force: bool, *paths: str | Path | None) -> None:
    """Refuse (OutputFileError) an output that exists (without ``force``) or is a symlink,
    before any work starts."""
    from stickslip_fw.files import check_target

    for p in paths:
        if p is not None:
            check_target(p, force)


def open_bus_of(cfg: Any, interface: str | None = None, channel: str | None = None,
                bitrate: int | None = None) -> can.BusABC:
    """The bus the options name, else the config's ``[bus]`` (interface, channel, bitrate,
    kwargs); the transport rules of :func:`stickslip_fw.runtime.bus.open_bus` apply."""
    from stickslip_fw.runtime.bus import open_bus

    bc = cfg.bus
    kw: dict[str, Any] = {}
    if interface is None or interface == bc.interface:
        kw.update(dict(bc.kwargs))
        if bc.bitrate is not None:
            kw["bitrate"] = bc.bitrate
        if bc.fd:
            kw["fd"] = True
            if bc.data_bitrate is not None:
                kw["data_bitrate"] = bc.data_bitrate
        if channel is None:
            channel = bc.channel or None
    if bitrate is not None:
        kw["bitrate"] = bitrate
    return open_bus(interface if interface is not None else bc.interface, channel, **kw)


def run_daemon(cfg: Any, bus: can.BusABC, *, adapter: Any = None, controller: str | None = None,
               profile: str | None = None, trace: str | Path | None = None, rt: bool = True,
               require_rt: bool = False, force: bool = False, duration: float | None = None,
               early: EarlySignals | None = None) -> tuple[dict[str, Any], Path | None]:
    """Run the controller daemon on ``bus`` until a stop signal or ``duration`` [s].

    ``adapter``: the frame adapter (default: the shipped DBC's); ``profile``: the drive
    protocol (default: the config's ``[drives] profile``); ``early``: signals received while
    starting are forwarded to the daemon. Returns (the exit summary, the trace file written or
    None). RtError when ``require_rt`` and an ``[rt]`` setting is refused.
    """
    from stickslip_fw.profiles.registry import make_profile
    from stickslip_fw.runtime.daemon import Daemon

    if adapter is None:
        from stickslip_fw.wire.frames import CanAdapter

        adapter = CanAdapter()
    adapter, prof = make_profile(cfg, adapter, profile)
    daemon = Daemon(cfg, bus, controller=controller, adapter=adapter, profile=prof,
                    trace=None if trace is None else Path(trace), rt=rt,
                    require_rt=require_rt, force=force)
    if early is not None:
        early.forward_to(daemon)
    summary = daemon.run(duration)
    return summary, daemon.trace_path


def write_summary(path: str | Path | None, summary: Mapping[str, Any],
                  force: bool = False) -> None:
    """The summary as JSON, written atomically (:func:`stickslip_fw.files.write_atomic`);
    OutputFileError if it cannot be (no partial file, no temporary file)."""
    if path is not None:
        from stickslip_fw.files import write_atomic

        write_atomic(path, json.dumps(summary, indent=2) + "\n", force=force)


def summary_failures(summary: Mapping[str, Any], trace: Path | None = None) -> list[str]:
    """Why a daemon run that ended must exit 1: a trace that could not be written completely
    (its ``trace_rows`` are the rows on the disk), then the summary's problems."""
    out = []
    if summary.get("trace_errors"):
        out.append(f"trace {trace or 'file'}: incomplete (a write failed); it keeps the "
                   f"{summary.get('trace_rows', 0)} rows that reached the disk")
    if summary.get("problems"):
        out.append("; ".join(summary["problems"]))
    return out


def daemon_main(config: str | None = None, interface: str | None = None,
                channel: str | None = None, bitrate: int | None = None,
                duration: float | None = None, controller: str | None = None,
                profile: str | None = None, trace: str | None = None,
                stats_json: str | None = None, force: bool = False, no_rt: bool = False,
                require_rt: bool = False) -> dict[str, Any]:
    """The daemon as a child process (the options of ``stickslip run``, by keyword); the
    summary. EntryError after the summary is written when the run failed."""
    if require_rt and no_rt:
        raise EntryError("require_rt and no_rt exclude each other")
    early = EarlySignals()
    try:
        cfg = load(config)
        check_outputs(force, trace if trace is not None else cfg.trace_path(), stats_json)
        bus = open_bus_of(cfg, interface, channel, bitrate)
        try:
            summary, trace_path = run_daemon(cfg, bus, controller=controller, profile=profile,
                                             trace=trace, rt=not no_rt, require_rt=require_rt,
                                             force=force, duration=duration, early=early)
        finally:
            bus.shutdown()
    finally:
        early.restore()
    write_summary(stats_json, summary, force)
    failures = summary_failures(summary, trace_path)
    if failures:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")  # the summary is not lost
        raise EntryError("; ".join(failures))
    return summary


def child_main(entry: Callable[..., Mapping[str, Any]],
               argv: Sequence[str] | None = None) -> int:
    """Run ``entry(**options)`` with the options of the one JSON argument; print its summary
    as JSON. A domain error (bad options, config, output file, bus, boot, real time) is one
    line ``Error: ...`` on stderr and exit 1."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        sys.stderr.write(f"Error: expected one JSON object of options, got {len(args)} "
                         "arguments\n")
        return 2
    try:
        opts = json.loads(args[0])
        if not isinstance(opts, dict):
            raise EntryError("the options must be a JSON object")
        summary = entry(**opts)
    except (EntryError, ValueError, OSError, RuntimeError, TypeError, can.CanError) as exc:
        text = str(exc).strip()
        sys.stderr.write(f"Error: {text.splitlines()[0] if text else type(exc).__name__}\n")
        return 1
    sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    return 0
