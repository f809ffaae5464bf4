"""Bring-up of CANopen CiA 402 drives (Maxon EPOS4): scan, status and fault reset over SDO.

The library behind ``stickslip drives``; built on the ``canopen`` package over any python-can
bus. This module never enables a drive and writes nothing but the reset sequence
(:meth:`DriveLink.reset`, on explicit request only: fault reset, disable voltage out of QUICK
STOP ACTIVE, an NMT reset for a latched error); ``drives jog``
(:mod:`stickslip_fw.bringup.jog`) is the one command that enables a drive, within limits.

- :meth:`DriveLink.scan`: canopen's node scanner (``network.scanner``, a
  :class:`canopen.network.NodeScanner`) finds the nodes: its SDO upload of 0x1000 (device
  type) to every node id, all at once, and every node it hears answer or send a heartbeat,
  TPDO or EMCY in the window. The scanner keeps node ids only; on top of it the scan keeps
  what the frames said: the device type of each 0x1000 answer (the CiA profile) and the NMT
  state of each heartbeat (a node in NMT STOPPED has its SDO server off, but still beats).
- :meth:`DriveLink.status`: identity 0x1018, device name 0x1008, producer heartbeat 0x1017,
  the NMT state from the heartbeat heard, the CiA 402 state from the statusword 0x6041, the
  mode display 0x6061, the error register 0x1001 and the last error code 0x603F, EMCY seen.
- :meth:`DriveLink.reset`: CiA 402 fault reset (controlword 0x6040 = 0x0000 then 0x0080, the
  rising edge of bit 7) of the nodes that are in FAULT, after checking every node answers;
  a node in QUICK STOP ACTIVE gets controlword 0x0000 (disable voltage); one with a latched
  error outside FAULT (0x1001 != 0, e.g. EMCY 0x8130 after a controller crash: its heartbeat
  consumer fired) an NMT reset node of that node, the CiA 301 way to clear it.

Every failure is a :class:`DriveError` whose ``str()`` is one line naming the node.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import can
import canopen
from canopen.profiles.p402 import OperationMode

from stickslip_fw.wire.emcy import error_code_text  # the shared table
from stickslip_fw.wire.epos4 import abort_text  # (re-exported: the bring-up's API)
from stickslip_fw.wire.nmt import STATE_NAMES as NMT_STATES  # heartbeat byte -> name

__all__ = [
    "ERROR_REGISTER_BITS",
    "MODES",
    "NMT_STATES",
    "WHEELS",
    "DriveError",
    "DriveLink",
    "DriveStatus",
    "Identity",
    "NoAnswerError",
    "ResetResult",
    "ScanHit",
    "SdoAbortError",
    "abort_text",
    "error_code_text",
    "error_register_text",
]

#: Node id -> wheel, as in the DBC (left/right x front/middle/rear).
WHEELS: dict[int, str] = {1: "left front", 2: "left middle", 3: "left rear",
                          4: "right front", 5: "right middle", 6: "right rear"}


#: Modes of operation display 0x6061 (CiA 402): canopen's names (``OperationMode``), lower case.
MODES: dict[int, str] = {code: name.lower() for code, name in OperationMode.CODE2NAME.items()}

#: Error register 0x1001 bits (CiA 301).
ERROR_REGISTER_BITS: dict[int, str] = {0: "generic", 1: "current", 2: "voltage",
                                       3: "temperature", 4: "communication",
                                       5: "device profile", 7: "manufacturer"}

#: Aborts that mean "this object is not in this device" (an optional object is then omitted).
_ABSENT = (0x06020000, 0x06090011, 0x060A0023, 0x08000024)

#: upload 0x1000:00, the request of canopen's ``NodeScanner.search`` (for a scan of some ids)
_SCAN_REQUEST = bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0])
#: [s] how long a send is retried on a full transmit queue (50 x 2 ms)
_SEND_RETRIES, _SEND_RETRY_S = 50, 0.002


def error_register_text(reg: int) -> str:
    """The set bits of error register 0x1001, e.g. "generic, current", or "none"."""
    bits = [ERROR_REGISTER_BITS.get(b, f"bit {b}") for b in range(8) if reg >> b & 1]
    return ", ".join(bits) if bits else "none"


class DriveError(Exception):
    """A bring-up step failed; ``str()`` is one line naming the node."""

    def __init__(self, node: int, message: str) -> None:
        super().__init__(f"node {node}: {message}")
        self.node = node


class NoAnswerError(DriveError):
    """The node did not answer an SDO request within the timeout."""


class SdoAbortError(DriveError):
    """The node aborted an SDO transfer."""

    def __init__(self, node: int, what: str, code: int) -> None:
        super().__init__(node, f"SDO abort {abort_text(code)} on {what}")
        self.code = code


@dataclass(frozen=True)
class ScanHit:
    """A node found by :meth:`DriveLink.scan`."""

    node: int
    wheel: str  # "" for a node id outside 1..6
    sdo: bool  # it answered the SDO upload of 0x1000
    device_type: int | None  # 0x1000 (None: aborted, or heartbeat only)
    profile: int | None  # the low 16 bits of 0x1000: 402 for a drive
    nmt: str | None  # NMT state from a heartbeat heard in the scan window


@dataclass(frozen=True)
class Identity:
    """Identity object 0x1018 (sub-indices 1..4; an absent one is None)."""

    vendor_id: int | None
    product_code: int | None
    revision: int | None
    serial: int | None


@dataclass
class DriveStatus:
    """What :meth:`DriveLink.status` read from one node."""

    node: int
    wheel: str
    device_type: int
    identity: Identity
    device_name: str | None
    heartbeat_ms: int | None  # producer heartbeat time 0x1017 (0 = off)
    nmt: str | None  # from the heartbeat heard; None = no heartbeat
    statusword: int
    state: str  # CiA 402 state name (stickslip_fw.wire.ds402.state_of)
    mode: int | None  # 0x6061
    mode_text: str
    error_register: int
    error_register_text: str
    error_code: int | None  # 0x603F
    error_text: str
    emcy: list[dict[str, Any]] = field(default_factory=list)  # EMCY heard meanwhile

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ResetResult:
    """The outcome of a fault reset of one node."""

    node: int
    before: str  # CiA 402 state before
    after: str  # CiA 402 state after
    statusword: int  # after
    reset_sent: bool  # False: nothing to clear (no FAULT, quick stop or latched error)
    error_code: int | None  # 0x603F after
    error_text: str
    error_register: int | None = None  # 0x1001 after (None: not read)
    how: str = "fault reset"  # or "disable voltage", "NMT reset node"

    @property
    def cleared(self) -> bool:
        if self.how == "fault reset":
            return self.after != "FAULT"
        return self.after not in ("FAULT", "QUICK STOP ACTIVE") and not self.error_register


def _state_name(statusword: int) -> str:
    """The CiA 402 state of a statusword, e.g. "SWITCH ON DISABLED"."""
    from stickslip_fw.wire.ds402 import state_of

    try:
        return state_of(statusword).name.replace("_", " ")
    except ValueError:
        return "INVALID STATUSWORD"


class _Network(canopen.Network):
    """canopen's network whose ``send_message`` (the hook canopen documents for this) retries
    for up to 0.1 s on a full transmit queue (``CanOperationError``: ENOBUFS on socketcan
    with the default ``txqueuelen`` 10). canopen's ``NodeScanner.search`` sends its 127
    requests back to back and fails on such a link (canopen issue #670, whose answer is
    ``txqueuelen 1000``); through this network its burst waits for the queue instead."""

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        for attempt in range(_SEND_RETRIES):
            try:
                super().send_message(can_id, data, remote)
                return
            except can.CanOperationError:
                if attempt == _SEND_RETRIES - 1:
                    raise
                time.sleep(_SEND_RETRY_S)


class DriveLink:
    """A canopen network over an open python-can bus, for SDO bring-up work.

    ``timeout``: seconds to wait for each SDO response. The bus is shut down by
    :meth:`close` (or leaving the ``with`` block).
    """

    def __init__(self, bus: can.BusABC, timeout: float = 0.5) -> None:
        self.timeout = timeout
        self.network: canopen.Network = _Network(bus)
        self.network.connect()
        self._nodes: dict[int, Any] = {}

    def __enter__(self) -> DriveLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the notifier and shut the bus down."""
        self.network.disconnect()

    # ---------------------------------------------------------------------------- helpers

    def _node(self, node: int) -> Any:
        import canopen

        if node not in self._nodes:
            rn = canopen.RemoteNode(
                node, canopen.ObjectDictionary())  # type: ignore[no-untyped-call]  # canopen: unannotated
            rn.sdo.RESPONSE_TIMEOUT = self.timeout
            self.network.add_node(rn)
            self._nodes[node] = rn
        return self._nodes[node]

    def upload(self, node: int, index: int, sub: int, what: str, *,
               optional: bool = False) -> bytes | None:
        """SDO upload; None for an absent optional object, else NoAnswerError / SdoAbortError."""
        from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

        try:
            return bytes(self._node(node).sdo.upload(index, sub))
        except SdoAbortedError as exc:
            if optional and exc.code in _ABSENT:
                return None
            raise SdoAbortError(node, f"reading 0x{index:04X}:{sub:02X} {what}", exc.code) from None
        except SdoCommunicationError as exc:
            if "No SDO response" in str(exc):
                raise NoAnswerError(node, f"does not answer (no SDO response to 0x{index:04X} "
                                     f"{what} within {self.timeout:g} s)") from None
            raise DriveError(node, f"bad SDO response to 0x{index:04X} {what}: {exc}") from None

    def _u(self, node: int, index: int, sub: int, what: str, fmt: str, *,
           optional: bool = False) -> int | None:
        raw = self.upload(node, index, sub, what, optional=optional)
        if raw is None:
            return None
        size = struct.calcsize(fmt)
        if len(raw) < size:
            raise DriveError(node, f"0x{index:04X}:{sub:02X} {what}: {len(raw)} bytes, "
                                   f"expected {size}")
        return int(struct.unpack_from(fmt, raw)[0])

    def download(self, node: int, index: int, sub: int, data: bytes, what: str) -> None:
        """SDO download (expedited); NoAnswerError / SdoAbortError on failure."""
        from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

        try:
            self._node(node).sdo.download(index, sub, data)
        except SdoAbortedError as exc:
            raise SdoAbortError(node, f"writing 0x{index:04X}:{sub:02X} {what}", exc.code) from None
        except SdoCommunicationError as exc:
            if "No SDO response" in str(exc):
                raise NoAnswerError(node, f"does not answer (no SDO response to writing "
                                     f"0x{index:04X} {what} within {self.timeout:g} s)") \
                    from None
            raise DriveError(node, f"bad SDO response writing 0x{index:04X} {what}: {exc}") \
                from None

    # ------------------------------------------------------------------------------- scan

    def scan(self, nodes: Iterable[int] = range(1, 128), listen: float = 0.0
             ) -> list[ScanHit]:
        """The nodes of ``nodes`` on the bus, sorted: the ones canopen's node scanner
        (``network.scanner``) hears from the probe until the answers are in (at most the
        timeout) and, with ``listen``, until ``listen`` [s] from the start have passed.

        The probe is the scanner's own (``NodeScanner.search``: an SDO upload of 0x1000 to
        every id 1..N) when ``nodes`` is 1..N, else the same request to the ids asked only
        (``search`` takes a limit, not a set). The scanner lists a node that answers or
        sends a heartbeat, TPDO or EMCY, by id; each hit adds what its frames said: the
        0x1000 answer (``sdo``, ``device_type``, ``profile``) and the last heartbeat's NMT
        state (``nmt``). A node heard only by heartbeat (NMT STOPPED) has ``sdo=False``.
        """
        ids = sorted(set(nodes))
        asked = set(ids)
        lock = threading.Lock()
        answers: dict[int, int | None] = {}
        beats: dict[int, int] = {}

        def on_sdo(can_id: int, data: bytearray, _t: float) -> None:
            d = bytes(data)
            if len(d) < 8 or d[1:4] != b"\x00\x10\x00":
                return
            n = can_id - 0x580
            with lock:
                if d[0] & 0xE0 == 0x40:  # upload response
                    answers[n] = struct.unpack_from("<I", d, 4)[0] if d[0] & 0x02 else None
                elif d[0] == 0x80:  # abort: the node is there all the same
                    answers.setdefault(n, None)

        def on_beat(can_id: int, data: bytearray, _t: float) -> None:
            if len(data) >= 1:
                with lock:
                    beats[can_id - 0x700] = data[0] & 0x7F

        scanner = self.network.scanner
        t0 = time.monotonic()
        for n in ids:
            self.network.subscribe(0x580 + n, on_sdo)
            self.network.subscribe(0x700 + n, on_beat)
        try:
            scanner.reset()  # type: ignore[no-untyped-call]  # canopen: unannotated
            if ids == list(range(1, ids[-1] + 1)):
                scanner.search(ids[-1])
            else:
                for n in ids:
                    self.network.send_message(0x600 + n, _SCAN_REQUEST)
            t_end = max(t0 + self.timeout, time.monotonic() + min(self.timeout, 0.05))
            while time.monotonic() < t_end:
                with lock:
                    if len(answers) == len(ids):
                        break
                time.sleep(0.005)
            time.sleep(max(0.0, t0 + listen - time.monotonic()))
        finally:
            for n in ids:
                self.network.unsubscribe(0x580 + n, on_sdo)
                self.network.unsubscribe(0x700 + n, on_beat)
        with lock:
            found = sorted(n for n in set(scanner.nodes) if n in asked)
            hits = []
            for n in found:
                dt = answers.get(n)
                nmt = NMT_STATES.get(beats[n], f"0x{beats[n]:02X}") if n in beats else None
                hits.append(ScanHit(n, WHEELS.get(n, ""), n in answers, dt,
                                    None if dt is None else dt & 0xFFFF, nmt))
            return hits

    # ----------------------------------------------------------------------------- status

    def status(self, nodes: Sequence[int], listen: float = 1.0
               ) -> list[DriveStatus | DriveError]:
        """Read the status of each node; a node that fails gives its :class:`DriveError`.

        ``listen``: seconds (from the start) to listen for heartbeats and EMCY, extended to
        1.5x a node's producer heartbeat time 0x1017 if that is longer (at most 10 s).
        """
        t0 = time.monotonic()
        rns = {n: self._node(n) for n in nodes}
        for rn in rns.values():  # listen from now on
            rn.nmt.timestamp = None
            rn.emcy.reset()
        out: dict[int, DriveStatus | DriveError] = {}
        for n in nodes:
            try:
                out[n] = self._read_status(n)
            except DriveError as exc:
                out[n] = exc
        wait = listen
        for s in out.values():
            if isinstance(s, DriveStatus) and s.heartbeat_ms:
                wait = max(wait, min(1.5 * s.heartbeat_ms / 1000.0, 10.0))
        time.sleep(max(0.0, wait - (time.monotonic() - t0)))  # heartbeats and EMCY
        for n, s in out.items():
            if not isinstance(s, DriveStatus):
                continue
            nmt = rns[n].nmt
            if nmt.timestamp is not None:
                st = nmt._state_received  # the byte as heard (0 = boot-up)
                s.nmt = NMT_STATES.get(st, f"0x{st:02X}") if st is not None else None
            s.emcy = [{"code": e.code, "register": e.register,
                       "text": error_code_text(e.code)} for e in rns[n].emcy.log]
        return [out[n] for n in nodes]

    def _read_status(self, n: int) -> DriveStatus:
        device_type = self._u(n, 0x1000, 0, "device type", "<I")
        assert device_type is not None
        ident = Identity(*(self._u(n, 0x1018, s, w, "<I", optional=True)
                           for s, w in ((1, "vendor id"), (2, "product code"),
                                        (3, "revision"), (4, "serial number"))))
        raw_name = self.upload(n, 0x1008, 0, "device name", optional=True)
        name = None if raw_name is None else raw_name.rstrip(b"\x00").decode("latin-1")
        hb = self._u(n, 0x1017, 0, "producer heartbeat time", "<H", optional=True)
        sw = self._u(n, 0x6041, 0, "statusword", "<H")
        assert sw is not None
        mode = self._u(n, 0x6061, 0, "modes of operation display", "<b", optional=True)
        reg = self._u(n, 0x1001, 0, "error register", "<B")
        assert reg is not None
        code = self._u(n, 0x603F, 0, "error code", "<H", optional=True)
        return DriveStatus(
            node=n, wheel=WHEELS.get(n, ""), device_type=device_type, identity=ident,
            device_name=name, heartbeat_ms=hb, nmt=None, statusword=sw,
            state=_state_name(sw), mode=mode,
            mode_text="-" if mode is None else MODES.get(mode, "manufacturer specific"),
            error_register=reg, error_register_text=error_register_text(reg),
            error_code=code, error_text="-" if code is None else error_code_text(code))

    # ------------------------------------------------------------------------------ reset

    def statusword(self, node: int) -> int:
        """Statusword 0x6041 of ``node``."""
        sw = self._u(node, 0x6041, 0, "statusword", "<H")
        assert sw is not None
        return sw

    def reset(self, nodes: Sequence[int], settle: float = 1.0) -> list[ResetResult]:
        """CiA 402 fault reset of those ``nodes`` in FAULT; the others are left alone.

        Every node's statusword is read first: if one does not answer, nothing is written
        (its :class:`NoAnswerError` is raised). Then controlword 0x6040 = 0x0000, 0x0080 per node
        in FAULT, and the statusword is polled until FAULT clears or ``settle`` s pass.
        """
        before = {n: self.statusword(n) for n in nodes}
        out = []
        for n in nodes:
            b = _state_name(before[n])
            if b != "FAULT":
                out.append(self._clear(n, b, settle))
                continue
            self.download(n, 0x6040, 0, b"\x00\x00", "controlword")
            self.download(n, 0x6040, 0, b"\x80\x00", "controlword (fault reset)")
            t_end = time.monotonic() + settle
            sw = self.statusword(n)
            while _state_name(sw) == "FAULT" and time.monotonic() < t_end:
                time.sleep(0.02)
                sw = self.statusword(n)
            out.append(self._result(n, b, sw, sent=True))
        return out

    def _clear(self, n: int, before: str, settle: float) -> ResetResult:
        """A node not in FAULT: QUICK STOP ACTIVE or enabled (SWITCHED ON, OPERATION ENABLED:
        e.g. left so by a forced ``drives set``) -> controlword 0x0000 (disable voltage); a
        latched error (0x1001 != 0) -> NMT reset node; else nothing is written."""
        reg = self._u(n, 0x1001, 0, "error register", "<B", optional=True)
        if reg:
            self.network.send_message(0x000, bytes([0x81, n]))  # NMT reset node: clears a
            #                                                     latched error
            how = "NMT reset node"
        elif before in ("QUICK STOP ACTIVE", "SWITCHED ON", "OPERATION ENABLED"):
            self.download(n, 0x6040, 0, b"\x00\x00", "controlword (disable voltage)")
            how = "disable voltage"
        else:
            return self._result(n, before, self.statusword(n), sent=False)
        t_end = time.monotonic() + settle
        while True:
            try:
                sw = self.statusword(n)
                reg = self._u(n, 0x1001, 0, "error register", "<B", optional=True)
            except NoAnswerError:  # (resetting)
                if time.monotonic() >= t_end:
                    raise
                continue
            if (_state_name(sw) not in ("QUICK STOP ACTIVE", "FAULT") and not reg) \
                    or time.monotonic() >= t_end:
                return self._result(n, before, sw, sent=True, how=how)
            time.sleep(0.02)

    def _result(self, n: int, before: str, sw: int, *, sent: bool,
                how: str = "fault reset") -> ResetResult:
        code = self._u(n, 0x603F, 0, "error code", "<H", optional=True)
        reg = self._u(n, 0x1001, 0, "error register", "<B", optional=True)
        return ResetResult(n, before, _state_name(sw), sw, sent, code,
                           "-" if code is None else error_code_text(code), reg, how)


# ------------------------------------------------------------------- scan with heartbeats


def eds_heartbeat_s() -> float:
    """[s] the producer heartbeat time 0x1017's default in the shipped EDS (0.1 s if absent)."""
    import canopen
    from stickslip_dbc import eds_path

    od = canopen.import_od(str(eds_path()))
    obj = od[0x1017] if 0x1017 in od else None
    ms = obj.default if isinstance(obj, canopen.objectdictionary.ODVariable) else None
    return float(ms) / 1000.0 if isinstance(ms, int) and ms > 0 else 0.1


def scan_listen(link: DriveLink, nodes: Iterable[int], listen: float) -> list[ScanHit]:
    """:meth:`DriveLink.scan` that keeps listening until ``listen`` [s] from the start have
    passed, so every node's NMT state is heard (the last heartbeat heard counts)."""
    return link.scan(nodes, listen)
