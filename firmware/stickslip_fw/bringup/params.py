"""Identity, parameters and NMT of one drive: ``stickslip drives info|dump|restore|store|nmt|
node-id|bitrate``, as EPOS Studio or moteus_tool offer them.

- :func:`device_info`: 0x1000 device type, 0x1008-0x100A device name, hardware and software
  version, 0x1018 identity.
- :func:`dump` / :func:`dump_toml`: every writable object the cia402 boot touches
  (:func:`boot_objects`) read by SDO, as a reviewable TOML file; :func:`restore` writes back
  those that differ (PDOs in CiA 301 order) and reads every one back.
- :func:`store`: 0x1010:1 = 0x65766173 ("save"); reading 0x1010:1 then gives the storage
  capability bits (CiA 301), not the signature.
- :func:`nmt`: an NMT command (canopen's NMT master) confirmed by the node's next heartbeat.
- :func:`set_node_id` / :func:`set_bitrate`: the EPOS4's 0x2000 / 0x2001, read back, stored;
  active after the next reset (NMT reset node) or power cycle.
"""

from __future__ import annotations

import threading
import time
import tomllib
from dataclasses import asdict, dataclass
from typing import Any

from stickslip_fw.bringup.drives import WHEELS, DriveError, DriveLink, Identity, _state_name
from stickslip_fw.bringup.objects import (
    ObjectError,
    ObjectValue,
    _variable,
    get_object,
    guarded_reason,
    parse_value,
)

__all__ = [
    "BITRATES",
    "NMT_COMMANDS",
    "STORE_SIGNATURE",
    "DeviceInfo",
    "NmtResult",
    "RestoreResult",
    "boot_objects",
    "device_info",
    "dump",
    "dump_toml",
    "nmt",
    "parse_dump",
    "restore",
    "set_bitrate",
    "set_node_id",
    "storage_text",
    "store",
]

#: 0x1010:1 "save" (CiA 301): the value that stores all parameters
STORE_SIGNATURE = 0x65766173
#: [kbit/s] -> EPOS4 0x2001 CAN bit rate code (EPOS4 firmware specification; 9: automatic)
BITRATES: dict[str, int] = {"1000": 0, "800": 1, "500": 2, "250": 3, "125": 4, "50": 6,
                            "20": 7, "auto": 9}
#: ``drives nmt`` verb -> (canopen NMT command name, the state its heartbeat must then say)
NMT_COMMANDS: dict[str, tuple[str, str]] = {
    "start": ("OPERATIONAL", "OPERATIONAL"),
    "stop": ("STOPPED", "STOPPED"),
    "preop": ("PRE-OPERATIONAL", "PRE-OPERATIONAL"),
    "reset": ("RESET", "PRE-OPERATIONAL"),
    "reset-comm": ("RESET COMMUNICATION", "PRE-OPERATIONAL"),
}
_ENABLED = ("SWITCHED ON", "OPERATION ENABLED", "QUICK STOP ACTIVE")
_PDO_COMM = tuple(range(0x1400, 0x1404)) + tuple(range(0x1800, 0x1804))


# ----------------------------------------------------------------------------------- info


@dataclass(slots=True)
class DeviceInfo:
    """What a drive says it is (0x1000, 0x1008-0x100A, 0x1018)."""

    node: int
    wheel: str
    device_type: int
    profile: int
    device_name: str | None
    hardware_version: str | None
    software_version: str | None
    identity: Identity

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _vstr(link: DriveLink, node: int, index: int, what: str) -> str | None:
    raw = link.upload(node, index, 0, what, optional=True)
    return None if raw is None else raw.rstrip(b"\x00").decode("latin-1")


def device_info(link: DriveLink, node: int) -> DeviceInfo:
    """Read the device type, names, versions and identity of ``node`` (absent ones: None)."""
    dt = link._u(node, 0x1000, 0, "device type", "<I")
    assert dt is not None
    ident = Identity(*(link._u(node, 0x1018, s, w, "<I", optional=True)
                       for s, w in ((1, "vendor id"), (2, "product code"),
                                    (3, "revision"), (4, "serial number"))))
    return DeviceInfo(node, WHEELS.get(node, ""), dt, dt & 0xFFFF,
                      _vstr(link, node, 0x1008, "device name"),
                      _vstr(link, node, 0x1009, "hardware version"),
                      _vstr(link, node, 0x100A, "software version"), ident)


# ---------------------------------------------------------------------------- dump, restore


def boot_objects() -> list[tuple[int, int]]:
    """(index, sub) of every writable object the cia402 boot writes (its table and all eight
    PDOs' COB-ID, transmission type and mapping, sub 0..8), in boot order; without the target
    torque 0x6071 (a command, not a setting)."""
    from stickslip_fw.config import DrivesConfig
    from stickslip_fw.profiles.cia402 import PDO_NUMBERS, config_writes, default_torque_scale

    cfg = DrivesConfig()
    out = [(i, s) for i, s, _, _, _ in config_writes(cfg, 0.01, 1, default_torque_scale(cfg))
           if i != 0x6071]
    for kind, num in PDO_NUMBERS:
        comm = (0x1800 if kind == "tpdo" else 0x1400) + num - 1
        out += [(comm, 1), (comm, 2)] + [(comm + 0x200, k) for k in range(9)]
    return out


def dump(link: DriveLink, node: int) -> list[ObjectValue]:
    """Every object of :func:`boot_objects` read from ``node`` by SDO."""
    return [get_object(link, node, i, s) for i, s in boot_objects()]


def _key(index: int, sub: int) -> str:
    return f"0x{index:04X}:{sub:02X}"


def dump_toml(info: DeviceInfo, values: list[ObjectValue]) -> str:
    """The TOML text of a dump: the node, its identity in comments, one line per object."""
    i = info.identity

    def hx(v: int | None) -> str:
        return "-" if v is None else f"0x{v:08X}"

    lines = [
        f"# stickslip drives dump {info.node}: {info.wheel or 'node ' + str(info.node)}, "
        f"{info.device_name or '-'}, vendor {hx(i.vendor_id)}, product {hx(i.product_code)}, "
        f"revision {hx(i.revision)}, serial {hx(i.serial)}",
        "# every writable object the cia402 boot touches, as read by SDO;",
        "# `stickslip drives restore NODE FILE` writes back those that differ, read back",
        f"node = {info.node}",
        "",
        "[objects]",
    ]
    for v in values:
        val = (f"0x{v.value:0{2 * len(v.raw)}X}" if isinstance(v.value, int)
               and len(v.raw) == 4 and v.value >= 0 else str(v.value))
        lines.append(f'"{_key(v.index, v.sub)}" = {val}  # {v.name}')
    return "\n".join(lines) + "\n"


def parse_dump(text: str, node: int, where: str) -> dict[tuple[int, int], int]:
    """The objects of a dump file for ``node``: checked against :func:`boot_objects` and the
    EDS's types and ranges; ObjectError (one line, naming ``where``) otherwise."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ObjectError(f"{where}: not TOML ({exc})") from None
    if doc.get("node") != node:
        raise ObjectError(f"{where}: a dump of node {doc.get('node')!r}, not of node {node} "
                          "(its COB-IDs are that node's); nothing was written")
    objs = doc.get("objects")
    if not isinstance(objs, dict) or not objs:
        raise ObjectError(f"{where}: no [objects] table")
    allowed = set(boot_objects())
    out: dict[tuple[int, int], int] = {}
    for k, v in objs.items():
        a, _, b = k.partition(":")
        try:
            key = (int(a, 16), int(b or "0", 16))
        except ValueError:
            raise ObjectError(f"{where}: {k!r}: give objects as \"0xINDEX:SUB\"") from None
        if key not in allowed:
            raise ObjectError(f"{where}: {k}: not an object the boot writes (drives set "
                              "writes single objects); nothing was written")
        if not isinstance(v, int) or isinstance(v, bool):
            raise ObjectError(f"{where}: {k} = {v!r}: not an integer")
        out[key] = int(parse_value(_variable(node, *key), str(v)))
    return out


@dataclass(slots=True)
class RestoreResult:
    """What :func:`restore` wrote: (index, sub, old, new) per object that differed."""

    node: int
    written: list[tuple[int, int, int, int]]
    unchanged: int


def restore(link: DriveLink, node: int, wanted: dict[tuple[int, int], int], *,
            force: bool = False) -> RestoreResult:
    """Write the objects of ``wanted`` that differ from ``node``'s, read every one back.

    Refused (ObjectError, nothing written) if the drive is enabled, or, without ``force``, if
    an object that differs is one ``drives set`` refuses (:func:`guarded_reason`). A PDO
    whose configuration differs is rewritten the CiA 301 way: disabled (COB-ID bit 31), its
    map's count 0, the entries, the count, the transmission type, the COB-ID.
    """
    cur = {k: int(get_object(link, node, *k).value) for k in wanted}
    diff = {k: v for k, v in wanted.items() if cur[k] != v}
    if diff:
        st = _state_name(link.statusword(node))
        if st in _ENABLED:
            raise ObjectError(f"node {node}: refused, the drive is enabled ({st}); disable it "
                              "first (stickslip drives reset); nothing was written")
    if diff and not force:
        guarded = sorted({k[0] for k in diff if guarded_reason(link, node, k[0]) is not None})
        if guarded:
            raise ObjectError(f"node {node}: refused without --force: "
                              + ", ".join(f"0x{i:04X}" for i in guarded)
                              + " differ (objects that decide which frames the drive obeys "
                              "or its guard); nothing was written")
    written: list[tuple[int, int, int, int]] = []

    def write(k: tuple[int, int], v: int) -> None:
        link.download(node, k[0], k[1], _variable(node, *k).encode_raw(v), _key(*k))

    for k, v in diff.items():  # the plain objects first
        if k[0] not in _PDO_COMM and k[0] - 0x200 not in _PDO_COMM:
            write(k, v)
            written.append((*k, cur[k], v))
    for comm in _PDO_COMM:
        mine = [k for k in diff if k[0] in (comm, comm + 0x200)]
        if not mine:
            continue
        cob = wanted.get((comm, 1), cur.get((comm, 1), 0))
        live = int(get_object(link, node, comm, 1).value)
        if not live & 0x80000000:
            write((comm, 1), live | 0x80000000)
        write((comm + 0x200, 0), 0)
        for e in range(1, 9):
            if (comm + 0x200, e) in wanted:
                write((comm + 0x200, e), wanted[comm + 0x200, e])
        if (comm + 0x200, 0) in wanted:
            write((comm + 0x200, 0), wanted[comm + 0x200, 0])
        if (comm, 2) in wanted:
            write((comm, 2), wanted[comm, 2])
        write((comm, 1), cob)
        written += [(*k, cur[k], diff[k]) for k in sorted(mine)]
    for k, v in wanted.items():
        back = int(get_object(link, node, *k).value)
        if back != v:
            raise DriveError(node, f"{_key(*k)} reads back {back:#x} after the restore, "
                                   f"wanted {v:#x}")
    return RestoreResult(node, written, len(wanted) - len(diff))


# ------------------------------------------------------------------------------------ store


def storage_text(bits: int) -> str:
    """0x1010:1 as read (CiA 301): bit 0 saves on command, bit 1 saves autonomously."""
    parts = [t for b, t in ((0, "saves on command"), (1, "saves autonomously")) if bits >> b & 1]
    return ", ".join(parts) or "does not save"


def store(link: DriveLink, node: int) -> int:
    """0x1010:1 = "save": the drive stores all its parameters (active again after every
    reset and power cycle). Returns 0x1010:1 as read back: the storage capability bits."""
    link.download(node, 0x1010, 1, STORE_SIGNATURE.to_bytes(4, "little"),
                  'store parameters ("save")')
    bits = link._u(node, 0x1010, 1, "store parameters", "<I")
    assert bits is not None
    return bits


# -------------------------------------------------------------------------------------- NMT


@dataclass(slots=True)
class NmtResult:
    """An NMT command and the state the node's heartbeat says after it."""

    node: int
    command: str
    before: str | None
    after: str
    seconds: float
    node_id: int = 0  # the node's id after the command (a reset makes a stored 0x2000 active)


class _Beats:
    """Heartbeats (and boot-ups) of one node heard from now: (monotonic time, state byte)."""

    def __init__(self, link: DriveLink, node: int) -> None:
        self.link, self.cob, self.lock = link, 0x700 + node, threading.Lock()
        self.heard: list[tuple[float, int]] = []
        link.network.subscribe(self.cob, self._on)

    def _on(self, _id: int, data: bytearray, _t: float) -> None:
        if data:
            with self.lock:
                self.heard.append((time.monotonic(), data[0] & 0x7F))

    def after(self, t: float) -> list[int]:
        with self.lock:
            return [s for ts, s in self.heard if ts >= t]

    def close(self) -> None:
        self.link.network.unsubscribe(self.cob, self._on)


def nmt(link: DriveLink, node: int, verb: str, listen: float = 1.0, *,
        force: bool = False) -> NmtResult:
    """Send NMT ``verb`` (:data:`NMT_COMMANDS`) to ``node`` and confirm it by its heartbeat.

    ``start`` (NMT OPERATIONAL: the drive then obeys its RPDOs) is refused without ``force``
    (ObjectError, nothing sent), as ``drives set`` refuses the PDO objects. A reset is
    confirmed by the boot-up frame and a heartbeat in PRE-OPERATIONAL; a reset node of a
    drive whose 0x2000 (read first) holds another id is confirmed on that id, which it has
    from then on (``node_id``). DriveError (one line) if no heartbeat says the expected state
    within ``listen`` [s].
    """
    from canopen.nmt import NMT_COMMANDS as CODES
    from canopen.nmt import NMT_STATES

    name, want = NMT_COMMANDS[verb]
    if verb == "start" and not force:
        raise ObjectError(f"node {node}: NMT start refused without --force (in OPERATIONAL "
                          "the drive obeys its RPDOs; the daemon's boot starts it); nothing "
                          "was sent")
    rn = link._node(node)
    new = _stored_node_id(link, node) if verb == "reset" else node
    beats = _Beats(link, node)
    later = _Beats(link, new) if new != node else beats
    try:
        t0 = time.monotonic()
        while not beats.after(t0) and time.monotonic() < t0 + listen:
            time.sleep(0.005)
        heard = beats.after(t0)
        before = NMT_STATES.get(heard[-1]) if heard else None
        t1 = time.monotonic()
        rn.nmt.send_command(CODES[name])
        while True:
            got = later.after(t1)
            if verb.startswith("reset"):
                got = got[got.index(0) + 1:] if 0 in got else []
            if got and NMT_STATES.get(got[-1]) == want:
                return NmtResult(node, verb, before, want, time.monotonic() - t1, new)
            if time.monotonic() > t1 + listen:
                seen = NMT_STATES.get(got[-1], hex(got[-1])) if got else None
                what = ("no boot-up" if verb.startswith("reset") and not got
                        else f"its heartbeat says {seen}" if seen else "no heartbeat")
                as_new = f" as node {new} (its stored 0x2000)" if new != node else ""
                raise DriveError(node, f"NMT {verb} sent, {what}{as_new} within {listen:g} s "
                                       f"(wanted {want})")
            time.sleep(0.005)
    finally:
        beats.close()
        if later is not beats:
            later.close()


def _stored_node_id(link: DriveLink, node: int) -> int:
    """The node id ``node`` has after a reset node: its EPOS4 0x2000 (``node`` if it has no
    0x2000 or does not answer, e.g. STOPPED)."""
    try:
        v = link._u(node, 0x2000, 0, "node id", "<B", optional=True)
    except DriveError:
        return node
    return v if v is not None and 1 <= v <= 127 else node


# ------------------------------------------------------------------- node id and bit rate


def _write_store(link: DriveLink, node: int, index: int, value: int, what: str) -> int:
    var = _variable(node, index, 0)
    v = int(parse_value(var, str(value)))
    link.download(node, index, 0, var.encode_raw(v), what)
    back = int(get_object(link, node, index, 0).value)
    if back != v:
        raise DriveError(node, f"0x{index:04X} {what}: wrote {v}, reads back {back}")
    return store(link, node)


def set_node_id(link: DriveLink, node: int, new: int) -> int:
    """0x2000 = ``new``, read back, stored (active after a reset or power cycle). Refused
    (ObjectError, nothing written) if node ``new`` answers already. Returns 0x1010:1."""
    if new != node and any(h.sdo for h in link.scan([new])):
        raise ObjectError(f"node {node}: node {new} answers already (two nodes with one id "
                          "garble each other's answers); nothing was written")
    return _write_store(link, node, 0x2000, new, "node id")


def set_bitrate(link: DriveLink, node: int, kbit: str) -> int:
    """0x2001 = the EPOS4's code for ``kbit`` (:data:`BITRATES`), read back, stored (active
    after a reset or power cycle). Returns 0x1010:1."""
    return _write_store(link, node, 0x2001, BITRATES[kbit], "CAN bit rate")
