"""``stickslip drives scan|status|reset``: bring-up of the CiA 402 drives over SDO.

A thin shell over :mod:`stickslip_fw.bringup.drives`; the bus comes from the common bus options
(:mod:`stickslip_cli.busopts`). See docs/bring-up.md.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import click

from stickslip_cli.busopts import bus_options, open_cli_bus
from stickslip_cli.common import Ctx, echo_json
from stickslip_cli.inputs import FiniteRange, wait_seconds

__all__ = ["COMMANDS", "drives"]

_NODE = click.IntRange(1, 127)


def _common(fn: Any) -> Any:
    fn = click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")(fn)
    fn = click.option("--timeout", type=wait_seconds(), default=0.5,
                      show_default=True,
                      help="Seconds to wait for each SDO response (scan: for all of them).")(fn)
    return bus_options(fn)


def _parse_nodes(text: str) -> list[int]:
    """``1-127``, ``1,2,5`` or ``1-6,10`` -> sorted node ids (1..127)."""
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        try:
            a, _, b = part.partition("-")
            lo, hi = int(a), int(b or a)
        except ValueError:
            raise click.BadParameter(f"{part!r}: give node ids like 1-127 or 1,2,5",
                                     param_hint="--nodes") from None
        if not 1 <= lo <= hi <= 127:
            raise click.BadParameter(f"{part!r}: node ids are 1..127", param_hint="--nodes")
        out.update(range(lo, hi + 1))
    return sorted(out)


def _span(ids: Sequence[int]) -> str:
    if list(ids) == list(range(ids[0], ids[-1] + 1)):
        return f"{ids[0]}..{ids[-1]}" if len(ids) > 1 else str(ids[0])
    return ",".join(map(str, ids))


def _drives_cfg(bus_opts: dict[str, Any]) -> Any:
    """``[drives]`` of the --config (else the defaults); a bad file is one line."""
    from stickslip_fw.config import default_config, load_config

    try:
        cfg = load_config(bus_opts["bus_config"]) if bus_opts["bus_config"] \
            else default_config()
    except ValueError as exc:
        raise click.ClickException(_line(exc)) from None
    return cfg


@contextmanager
def _link(bus_opts: dict[str, Any], timeout: float, *,
          only_master: bool = True) -> Iterator[Any]:
    """Open the bus and a DriveLink on it; bus and drive errors become one-line errors.

    ``only_master``: first listen, sending nothing, for another master (a running daemon, a
    booting one, another tool) for two of the daemon's heartbeat periods, and refuse in one
    line if one is heard: its SDO traffic shares the drives' SDO servers with ours, and the
    answers of one would be taken for the other's.
    """
    import logging

    import can
    from stickslip_fw.bringup.drives import DriveError, DriveLink
    from stickslip_fw.bringup.guard import MasterError, check_only_master

    obj = click.get_current_context().find_object(Ctx)
    if obj is None or obj.verbose == 0:  # canopen logs each SDO timeout; the error says it
        logging.getLogger("canopen").setLevel(logging.CRITICAL)
    bus = open_cli_bus(bus_opts["interface"], bus_opts["channel"], bus_opts["bitrate"],
                       config_path=bus_opts["bus_config"])
    try:
        link = DriveLink(bus, timeout)
    except (can.CanError, OSError) as exc:
        bus.shutdown()
        raise click.ClickException(f"cannot use the bus: {_line(exc)}") from None
    try:
        if only_master:
            check_only_master(link, 0.0, _drives_cfg(bus_opts).drives)
        yield link
    except MasterError as exc:
        raise click.ClickException(str(exc)) from None
    except DriveError as exc:
        raise click.ClickException(str(exc)) from None
    except (can.CanError, OSError) as exc:
        raise click.ClickException(f"bus error: {_line(exc)}") from None
    finally:
        link.close()


def _line(exc: BaseException) -> str:
    s = str(exc).strip()
    return s.splitlines()[0] if s else type(exc).__name__


def _hex(v: int | None, width: int = 8) -> str:
    return "-" if v is None else f"0x{v:0{width}X}"


def _table(rows: list[list[str]]) -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        click.echo("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())


@click.group("drives", context_settings={"help_option_names": ["-h", "--help"]},
             short_help="Bring-up of CiA 402 drives (Maxon EPOS4) over CANopen.")
def drives() -> None:
    """Bring-up of the CiA 402 drives (Maxon EPOS4) over CANopen SDO.

    scan: which node ids answer; status: identity, NMT and CiA 402 state, errors;
    reset: CiA 402 fault reset on request (the daemon never resets a fault by itself);
    get/set: one object by SDO; jog: one wheel, limited, guarded by the drive, disabled
    again at the end. Only jog enables a drive (set refuses the objects that enable or
    command one without --force). Every command first listens for another master (a
    running daemon) and refuses in one line if one is heard. Any python-can interface,
    through -i/-c/-b/--config or python-can's own configuration. See docs/bring-up.md.

    \b
    Examples:
      stickslip drives scan -i socketcan -c can0
      stickslip drives status 1 2 -i pcan -c PCAN_USBBUS1 -b 1000000
      stickslip drives reset 3 --config /etc/stickslip/robot.toml
    """


@drives.command("scan", short_help="List the CANopen nodes on the bus (canopen's scanner).")
@click.option("--nodes", "nodes_text", default="1-127", show_default=True,
              help="Node ids to ask, e.g. 1-127, 1-6 or 1,2,5.")
@click.option("--listen", type=wait_seconds(min_open=False), default=None,
              help="Seconds to listen for heartbeats (default: 1.5x the EDS's 0x1017, "
                   "0.15 s; longer if your drives beat slower).")
@_common
def scan(nodes_text: str, listen: float | None, timeout: float, as_json: bool,
         **bus_opts: Any) -> None:
    """List the node ids on the bus: canopen's node scanner, with each node's 0x1000.

    canopen's NodeScanner sends an SDO upload of 0x1000 (device type) to every node id at
    once and lists every node it hears answer or send a heartbeat, TPDO or EMCY; the table
    adds each answer's device type and each heartbeat's NMT state. The answers are collected
    for --timeout seconds, the heartbeats listened to for --listen seconds. Nodes heard
    only by their heartbeat (NMT STOPPED: no SDO) are listed too. Exit 1 if no node answers.
    """
    from stickslip_fw.bringup.drives import eds_heartbeat_s, scan_listen

    ids = _parse_nodes(nodes_text)
    wait = 1.5 * eds_heartbeat_s() if listen is None else listen
    with _link(bus_opts, timeout) as link:
        hits = scan_listen(link, ids, wait)
    if not hits:
        raise click.ClickException(f"no node answers (SDO upload of 0x1000 to nodes "
                                   f"{_span(ids)}, {timeout:g} s)")
    if as_json:
        echo_json([{"node": h.node, "wheel": h.wheel, "sdo": h.sdo,
                    "device_type": h.device_type, "profile": h.profile, "nmt": h.nmt}
                   for h in hits])
        return
    rows = [["node", "wheel", "SDO", "device type", "profile", "heartbeat"]]
    for h in hits:
        rows.append([str(h.node), h.wheel or "-", "yes" if h.sdo else "no",
                     _hex(h.device_type), "-" if h.profile is None else f"CiA {h.profile}",
                     h.nmt or "not heard"])
    _table(rows)
    n_sdo = sum(h.sdo for h in hits)
    click.echo(f"{n_sdo} node(s) answer SDO (asked {_span(ids)}, {timeout:g} s)")


def _default_nodes(link: Any, timeout: float) -> list[int]:
    hits = [h.node for h in link.scan(range(1, 128)) if h.sdo]
    if not hits:
        raise click.ClickException(f"no node answers (SDO upload of 0x1000 to nodes "
                                   f"1..127, {timeout:g} s)")
    return hits


@drives.command("status", short_help="Identity, NMT and CiA 402 state and errors of nodes.")
@click.argument("nodes", nargs=-1, type=_NODE)
@click.option("--listen", type=wait_seconds(min_open=False), default=1.0, show_default=True,
              help="Seconds to listen for heartbeats (longer if a node's 0x1017 is longer).")
@_common
def status(nodes: tuple[int, ...], listen: float, timeout: float, as_json: bool,
           **bus_opts: Any) -> None:
    """Identity, NMT and CiA 402 state, mode and errors of NODE... (default: those found).

    Reads 0x1000, 0x1018, 0x1008, 0x1017, 0x6041, 0x6061, 0x1001, 0x603F by SDO and
    listens for heartbeats and EMCY. Exit 1 if a node does not answer (the others are
    still printed).
    """
    from stickslip_fw.bringup.drives import DriveStatus

    with _link(bus_opts, timeout) as link:
        ids = list(dict.fromkeys(nodes)) or _default_nodes(link, timeout)
        res = link.status(ids, listen)
    ok = [r for r in res if isinstance(r, DriveStatus)]
    bad = [r for r in res if not isinstance(r, DriveStatus)]
    if as_json:
        echo_json([r.to_json() if isinstance(r, DriveStatus)
                   else {"node": r.node, "error": str(r)} for r in res])
    elif ok:
        _print_status(ok)
    if bad:
        raise click.ClickException("; ".join(str(e) for e in bad))


def _print_status(ok: list[Any]) -> None:
    rows = [["node", "wheel", "NMT", "CiA 402 state", "statusword", "mode",
             "error register", "error code"]]
    for s in ok:
        mode = "-" if s.mode is None else f"{s.mode} {s.mode_text}"
        code = "-" if s.error_code is None else f"{_hex(s.error_code, 4)} {s.error_text}"
        rows.append([str(s.node), s.wheel or "-", s.nmt or "no heartbeat", s.state,
                     _hex(s.statusword, 4), mode,
                     f"{_hex(s.error_register, 2)} {s.error_register_text}", code])
    _table(rows)
    click.echo("")
    rows = [["node", "device type", "vendor", "product", "revision", "serial", "name",
             "0x1017"]]
    for s in ok:
        i = s.identity
        rows.append([str(s.node), _hex(s.device_type), _hex(i.vendor_id), _hex(i.product_code),
                     _hex(i.revision), _hex(i.serial), s.device_name or "-",
                     "-" if s.heartbeat_ms is None else f"{s.heartbeat_ms} ms"])
    _table(rows)
    for s in ok:
        for e in s.emcy:
            click.echo(f"node {s.node}: EMCY {_hex(e['code'], 4)} {e['text']}, "
                       f"error register {_hex(e['register'], 2)}")


@drives.command("reset", short_help="CiA 402 fault reset of the given nodes.")
@click.argument("nodes", nargs=-1, type=_NODE, required=True)
@click.option("--settle", type=wait_seconds(min_open=False), default=1.0, show_default=True,
              help="Seconds to wait for FAULT to clear after the reset.")
@_common
def reset(nodes: tuple[int, ...], settle: float, timeout: float, as_json: bool,
          **bus_opts: Any) -> None:
    """CiA 402 fault reset of NODE... (controlword 0x6040: 0x0000, then 0x0080).

    Only on this explicit request: the running daemon never resets a fault by itself.
    Every node is asked first; if one does not answer, nothing is written. A node in QUICK
    STOP ACTIVE gets controlword 0x0000 (disable voltage); one with a latched error outside
    FAULT (0x1001 != 0, e.g. EMCY 0x8130 after a crash of the daemon) an NMT reset node. Any
    other node is left alone. Exit 1 if a node stays in FAULT or QUICK STOP ACTIVE or keeps
    its error (the cause persists). The drive ends in SWITCH ON DISABLED; it is not enabled
    (the daemon's boot sequence does that).
    """
    ids = list(dict.fromkeys(nodes))
    with _link(bus_opts, timeout) as link:
        res = link.reset(ids, settle)
    if as_json:
        echo_json([{"node": r.node, "before": r.before, "after": r.after,
                    "statusword": r.statusword, "reset_sent": r.reset_sent,
                    "error_code": r.error_code, "error_text": r.error_text,
                    "error_register": r.error_register, "how": r.how} for r in res])
    else:
        from stickslip_fw.bringup.drives import WHEELS

        for r in res:
            where = f"node {r.node}" + (f" ({WHEELS[r.node]})" if r.node in WHEELS else "")
            code = "" if r.error_code is None else \
                f", error code {_hex(r.error_code, 4)} ({r.error_text})"
            if not r.reset_sent:
                click.echo(f"{where}: not in FAULT ({r.before}), nothing written")
            elif r.how != "fault reset":
                click.echo(f"{where}: {r.before} -> {r.after} by {r.how} (statusword "
                           f"{_hex(r.statusword, 4)}, error register "
                           f"{_hex(r.error_register or 0, 2)}){code}")
            else:
                click.echo(f"{where}: {r.before} -> {r.after} (statusword "
                           f"{_hex(r.statusword, 4)}){code}")
    stuck = [r for r in res if not r.cleared]
    if stuck:
        raise click.ClickException("; ".join(
            f"node {r.node}: still {r.after} after the {r.how} (error code "
            f"{_hex(r.error_code, 4)} {r.error_text}"
            + ("" if r.how == "fault reset" else
               f", error register {_hex(r.error_register or 0, 2)}")
            + "): its cause persists" for r in stuck))


def _object_cmd(node: int, obj: str, value: str | None, timeout: float, as_json: bool,
                bus_opts: dict[str, Any], force: bool = False) -> None:
    from stickslip_fw.bringup.objects import ObjectError, get_object, parse_index, set_object

    try:
        index, sub = parse_index(obj)
        with _link(bus_opts, timeout) as link:
            res = (get_object(link, node, index, sub) if value is None
                   else set_object(link, node, index, sub, value, force=force))
    except ObjectError as exc:
        raise click.ClickException(str(exc)) from None
    if as_json:
        d = res.to_json()
        if value is not None:
            d["forced"] = force
        echo_json(d)
    else:
        from stickslip_fw.bringup.objects import STORE_OBJECTS
        from stickslip_fw.bringup.params import storage_text

        if value is not None and index in STORE_OBJECTS:
            click.echo(f"node {node}: 0x{index:04X}:{sub:02X} {res.name}: written; it reads "
                       f"the storage capability 0x{int(res.value):08X} "
                       f"({storage_text(int(res.value))}), not the signature")
        else:
            click.echo(res.text() + ("" if value is None else " (written, read back)"))


@drives.command("get", short_help="Read one object of a drive by SDO (typed by the EDS).")
@click.argument("node", type=_NODE)
@click.argument("obj", metavar="INDEX[:SUB]")
@_common
def get(node: int, obj: str, timeout: float, as_json: bool, **bus_opts: Any) -> None:
    """SDO upload of INDEX[:SUB] (e.g. 0x6041, 0x1016:1) from NODE, decoded by the EDS."""
    _object_cmd(node, obj, None, timeout, as_json, bus_opts)


@drives.command("set", short_help="Write one object of a drive by SDO, read back.")
@click.argument("node", type=_NODE)
@click.argument("obj", metavar="INDEX[:SUB]")
@click.argument("value")
@click.option("--force", is_flag=True,
              help="Write an object that enables or commands the drive, or weakens its guard "
                   "(0x6040, 0x6071, 0x6060 while enabled, 0x1005, 0x1016, 0x6007, the PDO "
                   "objects 0x1400-0x1BFF): no tool then guards the drive.")
@_common
def set_(node: int, obj: str, value: str, force: bool, timeout: float, as_json: bool,
         **bus_opts: Any) -> None:
    """SDO download of VALUE to INDEX[:SUB] of NODE (range-checked against the EDS), then
    read back: exit 1 unless it reads back what was written.

    Refused in one line without --force (nothing written): the controlword 0x6040, the
    target torque 0x6071, the modes of operation 0x6060 of an enabled drive, the COB-ID SYNC
    0x1005, the heartbeat consumer 0x1016, the abort connection option 0x6007 and the PDO
    objects 0x1400-0x1BFF (only `drives jog` enables a drive, with its guard armed).
    """
    _object_cmd(node, obj, value, timeout, as_json, bus_opts, force)
    if force:
        click.echo(f"warning: node {node}: {obj} written with --force; no tool guards the "
                   "drive now (stickslip drives status shows its state)", err=True)


@drives.command("jog", short_help="Turn one wheel with a torque for some seconds (limited).")
@click.argument("node", type=_NODE)
@click.option("--torque", type=FiniteRange(-1e6, 1e6), required=True,
              help="[Nm] at the wheel; |torque| <= the config's [drives] max_torque.")
@click.option("--seconds", type=FiniteRange(-1e6, 1e6), required=True,
              help="How long to apply it, at most 10 s.")
@click.option("--listen", type=wait_seconds(min_open=False), default=0.3, show_default=True,
              help="Seconds to listen for another master first, sending nothing (SYNC, NMT, "
                   "SDO, RPDO, the daemon's heartbeat; refused at the first heard); at least "
                   "two of the daemon's heartbeat periods ([drives] heartbeat_ms, 0.2 s).")
@_common
def jog(node: int, torque: float, seconds: float, listen: float, timeout: float,
        as_json: bool, **bus_opts: Any) -> None:
    """Enable NODE in CST, apply --torque for --seconds, print position and torque, disable.

    Refused in one line (exit 1) if the torque or time is beyond the limits, --listen is
    below its floor, another master (a running or booting `stickslip run`, another tool) is
    heard in --listen (nothing sent: jog sends its own SYNC, so it must be the only master),
    or the drive is in FAULT or another drive is enabled (nothing written). The drive's own
    guard is armed first: its heartbeat consumer 0x1016:1 watches the jog's heartbeat (node
    126, every 25 ms, 150 ms) with 0x6007 = 2 (disable voltage), so a killed jog leaves the
    drive disabled. By SDO: 0x6060 = 10, controlword shutdown, switch on, enable operation
    (each confirmed by the statusword), 0x6071 = the torque in per mille, while sending SYNC;
    0x6064 and 0x6077 are read about every 0.1 s. Then 0x6071 = 0 and controlword shutdown,
    confirmed, also on Ctrl-C / SIGTERM, and 0x6060, 0x6071, 0x1016:1 and 0x6007 restored as
    found, read back. Exit 1 if a step is not confirmed. The wheel turns: lift the robot
    first.
    """
    from stickslip_fw.bringup.jog import JogError, JogSample, check_jog, check_listen
    from stickslip_fw.bringup.jog import jog as run_jog
    from stickslip_fw.runtime.stop import stop_on_signals

    cfg = _drives_cfg(bus_opts)
    try:
        check_jog(torque, seconds, cfg.drives)
        check_listen(listen, cfg.drives)
    except JogError as exc:
        raise click.ClickException(str(exc)) from None

    def show(s: JogSample) -> None:
        if not as_json:
            click.echo(f"t {s.t:6.2f} s  position {s.position:>10d}  torque "
                       f"{s.torque_per_mille:>5d} per mille ({s.torque_nm:+.3f} Nm)")

    with _link(bus_opts, timeout, only_master=False) as link, stop_on_signals() as stop:
        try:
            res = run_jog(link, node, torque, seconds, cfg.drives, listen=listen,
                          stop=stop, sync_period=cfg.loop.period, on_sample=show)
        except JogError as exc:
            raise click.ClickException(str(exc)) from None
    if as_json:
        echo_json(res.to_json())
    else:
        click.echo(f"node {node}: {res.torque_nm:g} Nm ({res.per_mille} per mille) for "
                   f"{res.seconds:g} s{' (stopped early)' if res.stopped_early else ''}: "
                   f"moved {res.moved} counts; ends {res.final_state}"
                   f"{'' if res.disabled else ' (NOT confirmed disabled)'}"
                   f"{', restored as found' if res.restored else ' (NOT restored)'}")
        for note in res.notes:
            click.echo(f"node {node}: {note}")
    if not res.ok:
        raise click.ClickException(res.error or "; ".join(res.restore_errors)
                                   or f"node {node}: not confirmed")


def _params_cmd(fn: Any) -> Any:
    """Run ``fn()`` with ObjectError as one line."""
    from stickslip_fw.bringup.objects import ObjectError

    try:
        return fn()
    except ObjectError as exc:
        raise click.ClickException(str(exc)) from None


def _act(bus_opts: dict[str, Any], timeout: float, as_json: bool, act: Callable[[Any], Any],
         said: Callable[[Any], tuple[dict[str, Any], str]]) -> None:
    """``act(link)`` on a DriveLink (ObjectError as one line), then ``said(result)``'s JSON
    (--json) or its line."""
    with _link(bus_opts, timeout) as link:
        res = _params_cmd(lambda: act(link))
    doc, line = said(res)
    if as_json:
        echo_json(doc)
    else:
        click.echo(line)


@drives.command("info", short_help="Device type, name, versions and identity of a node.")
@click.argument("node", type=_NODE)
@_common
def info(node: int, timeout: float, as_json: bool, **bus_opts: Any) -> None:
    """Read 0x1000 (device type), 0x1008 (device name), 0x1009 (hardware version), 0x100A
    (software version) and 0x1018 (vendor, product, revision, serial) of NODE."""
    from stickslip_fw.bringup.params import device_info

    with _link(bus_opts, timeout) as link:
        d = device_info(link, node)
    if as_json:
        echo_json(d.to_json())
        return
    i = d.identity
    rows = [["node", f"{node}" + (f" ({d.wheel})" if d.wheel else "")],
            ["device type", f"{_hex(d.device_type)} (CiA {d.profile})"],
            ["device name", d.device_name or "-"],
            ["hardware version", d.hardware_version or "-"],
            ["software version", d.software_version or "-"],
            ["vendor id", _hex(i.vendor_id)], ["product code", _hex(i.product_code)],
            ["revision", _hex(i.revision)], ["serial number", _hex(i.serial)]]
    _table(rows)


@drives.command("dump", short_help="Print the boot's writable objects of a node as TOML.")
@click.argument("node", type=_NODE)
@_common
def dump(node: int, timeout: float, as_json: bool, **bus_opts: Any) -> None:
    """Read every writable object the cia402 boot touches (its table and all eight PDOs)
    from NODE and print them as TOML (``drives dump 2 > node2.toml``); `drives restore`
    writes such a file back. Nothing is written to the drive."""
    from stickslip_fw.bringup.params import device_info, dump_toml
    from stickslip_fw.bringup.params import dump as read_all

    with _link(bus_opts, timeout) as link:
        d = device_info(link, node)
        values = _params_cmd(lambda: read_all(link, node))
    if as_json:
        echo_json([v.to_json() for v in values])
    else:
        click.echo(dump_toml(d, values), nl=False)


@drives.command("restore", short_help="Write a dump back to a node (those that differ).")
@click.argument("node", type=_NODE)
@click.argument("file", type=click.Path(exists=True, dir_okay=False))
@click.option("--force", is_flag=True,
              help="Also write the objects `drives set` refuses without --force (COB-ID "
                   "SYNC, heartbeat consumer, abort connection option, PDOs).")
@_common
def restore(node: int, file: str, force: bool, timeout: float, as_json: bool,
            **bus_opts: Any) -> None:
    """Write back the objects of FILE (a `drives dump` of NODE) that differ from NODE's, and
    read every object of FILE back: exit 1 unless all read back as in FILE.

    Refused in one line, nothing written: a file that is not a dump of NODE, an object the
    boot does not write, a value out of the EDS's range, an enabled drive, or (without
    --force) a differing object `drives set` refuses. Not stored: `drives store` makes it
    survive a reset.
    """
    from pathlib import Path

    from stickslip_fw.bringup.params import parse_dump
    from stickslip_fw.bringup.params import restore as write_back

    try:
        text = Path(file).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise click.ClickException(f"{file}: {_line(exc)}") from None
    wanted = _params_cmd(lambda: parse_dump(text, node, file))
    with _link(bus_opts, timeout) as link:
        res = _params_cmd(lambda: write_back(link, node, wanted, force=force))
    if as_json:
        echo_json({"node": node, "unchanged": res.unchanged, "forced": force,
                   "written": [{"index": i, "sub": s, "old": o, "new": n}
                               for i, s, o, n in res.written]})
        return
    for i, s, o, n in res.written:
        click.echo(f"node {node}: 0x{i:04X}:{s:02X} {o:#x} -> {n:#x}")
    click.echo(f"node {node}: {len(res.written)} object(s) written, {res.unchanged} "
               f"unchanged, all {len(wanted)} read back as in {Path(file).name}")


@drives.command("store", short_help="Store all parameters of a node (0x1010:1 = save).")
@click.argument("node", type=_NODE)
@_common
def store(node: int, timeout: float, as_json: bool, **bus_opts: Any) -> None:
    """Write 0x65766173 ("save") to 0x1010:1 of NODE: the drive stores all its parameters,
    which it then has again after every reset and power cycle. Reading 0x1010:1 gives the
    storage capability bits (CiA 301: 1 = saves on command), not the signature."""
    from stickslip_fw.bringup.params import storage_text
    from stickslip_fw.bringup.params import store as save

    _act(bus_opts, timeout, as_json, lambda link: save(link, node), lambda bits: (
        {"node": node, "stored": True, "capability": bits},
        f"node {node}: parameters stored (0x1010:1 reads 0x{bits:08X}: {storage_text(bits)})"))


@drives.command("nmt", short_help="NMT start, stop, pre-operational or reset of a node.")
@click.argument("command", type=click.Choice(["start", "stop", "preop", "reset",
                                              "reset-comm"]))
@click.argument("node", type=_NODE)
@click.option("--listen", type=wait_seconds(min_open=False), default=1.0, show_default=True,
              help="Seconds to wait for the heartbeat (or boot-up) that confirms it.")
@click.option("--force", is_flag=True,
              help="Allow `start` (in OPERATIONAL the drive obeys its RPDOs).")
@_common
def nmt_cmd(command: str, node: int, listen: float, force: bool, timeout: float,
            as_json: bool, **bus_opts: Any) -> None:
    """Send the NMT COMMAND to NODE and confirm it by the node's heartbeat: start
    (OPERATIONAL, only with --force), stop (STOPPED: no SDO, no PDO), preop
    (PRE-OPERATIONAL), reset (reset node: every parameter back to what was last stored,
    SWITCH ON DISABLED), reset-comm (reset communication: 0x1000-0x1FFF only). Exit 1 if the
    heartbeat does not say the new state within --listen s."""
    from stickslip_fw.bringup.params import nmt

    with _link(bus_opts, timeout) as link:
        res = _params_cmd(lambda: nmt(link, node, command, listen, force=force))
    if as_json:
        echo_json({"node": node, "command": command, "before": res.before,
                   "after": res.after, "node_id": res.node_id})
    else:
        now = f", now node {res.node_id}" if res.node_id != node else ""
        click.echo(f"node {node}: NMT {command}: {res.before or 'not heard'} -> {res.after}"
                   f"{now}")


@drives.command("node-id", short_help="Change a node's id (EPOS4 0x2000), stored.")
@click.argument("node", type=_NODE)
@click.argument("new", type=_NODE)
@_common
def node_id(node: int, new: int, timeout: float, as_json: bool, **bus_opts: Any) -> None:
    """Write NEW to the EPOS4's node id 0x2000 of NODE, read back, store (0x1010:1). The drive
    answers as NEW after its next reset (`drives nmt reset NODE`) or power cycle (and only
    if its DIP switches leave the id to 0x2000). Refused if NEW answers already."""
    from stickslip_fw.bringup.params import set_node_id

    _act(bus_opts, timeout, as_json, lambda link: set_node_id(link, node, new), lambda _: (
        {"node": node, "node_id": new, "stored": True},
        f"node {node}: node id 0x2000 = {new}, stored; active after `stickslip drives nmt "
        f"reset {node}` or a power cycle"))


@drives.command("bitrate", short_help="Change a node's CAN bit rate (EPOS4 0x2001), stored.")
@click.argument("node", type=_NODE)
@click.argument("kbit", type=click.Choice(["1000", "800", "500", "250", "125", "50", "20",
                                           "auto"]))
@_common
def bitrate(node: int, kbit: str, timeout: float, as_json: bool, **bus_opts: Any) -> None:
    """Write the EPOS4's code for KBIT (kbit/s, or auto: automatic detection) to 0x2001 of
    NODE, read back, store (0x1010:1). Active after its next reset or power cycle: then set
    the adapter (and every other node) to the same bit rate."""
    from stickslip_fw.bringup.params import BITRATES, set_bitrate

    unit = "" if kbit == "auto" else " kbit/s"
    _act(bus_opts, timeout, as_json, lambda link: set_bitrate(link, node, kbit), lambda _: (
        {"node": node, "bitrate": kbit, "code": BITRATES[kbit], "stored": True},
        f"node {node}: CAN bit rate 0x2001 = {BITRATES[kbit]} ({kbit}{unit}), stored; active "
        f"after `stickslip drives nmt reset {node}` or a power cycle"))


COMMANDS: list[click.Command] = [drives]
