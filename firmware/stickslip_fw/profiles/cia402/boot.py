"""The boot (canopen: network, NMT, SDO client, PDO maps): reset, configure with
read-back, start, enable."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from typing import Any, TypeVar

import can
from stickslip_dbc import eds_path

from stickslip_fw.profiles.base import BootError, BootReport
from stickslip_fw.profiles.cia402 import guard
from stickslip_fw.profiles.cia402.objects import (
    _PDOS,
    PDO_NUMBERS,
    RATED_TORQUE_NM,
    _masked,
    config_writes,
    pdo_expected,
)
from stickslip_fw.profiles.cia402.verify import Verify
from stickslip_fw.wire import epos4, nmt
from stickslip_fw.wire.ds402 import (
    CW_SHUTDOWN,
    State,
    TorqueScale,
)
from stickslip_fw.wire.emcy import error_text  # shared with the bring-up tools

log = logging.getLogger(__name__)

#: times a boot step is tried again after an SDO answer that did not fit
BOOT_SDO_RETRIES = 3
#: SDO aborts another client on the channel can cause (toggle, command specifier, timeout)
_RETRY_ABORTS = (0x05030000, 0x05040001, 0x05040000)
_T = TypeVar("_T")
#: [s] longest the boot's handover heartbeat runs before the loop's first tick takes it over
HANDOVER_MAX_S = 2.0

class Cia402Boot:
    """One boot of the cia402 drives on a bus (canopen: network, NMT, SDO, PDO maps)."""

    def __init__(self, profile: Verify, bus: can.BusABC, nodes: tuple[int, ...],
                 clock: Callable[[], float], sleep: Callable[[float], None]) -> None:
        self.p = profile
        self.cfg = profile.cfg
        self.bus = bus
        self.nodes = tuple(nodes)
        self.clock = clock
        self.sleep = sleep
        self.info: dict[int, dict[str, Any]] = {n: {} for n in self.nodes}
        self._bootup: dict[int, float] = {}
        self._nmt: dict[int, int] = {}
        self._filters: dict[int, guard.SdoAnswerFilter] = {}

    def _retry(self, n: int, step: Callable[[], _T]) -> _T:
        """``step`` (idempotent SDO writes and reads of drive ``n``), again up to
        :data:`BOOT_SDO_RETRIES` times when an answer does not fit (another SDO client on the
        drive's channel: a mismatched answer, a toggle or command-specifier abort)."""
        import canopen

        for attempt in range(BOOT_SDO_RETRIES + 1):
            try:
                return step()
            except (canopen.SdoCommunicationError, canopen.SdoAbortedError) as exc:
                code = getattr(exc, "code", None)
                silent = "No SDO response" in str(exc)  # a drive gone: not a mismatch
                if attempt == BOOT_SDO_RETRIES or silent or (code is not None
                                                             and code not in _RETRY_ABORTS):
                    raise
                self.info[n]["sdo_retries"] = self.info[n].get("sdo_retries", 0) + 1
                log.warning("cia402 boot: drive node %d: %s; again (%d of %d)", n, exc,
                            attempt + 1, BOOT_SDO_RETRIES)
        raise AssertionError("unreachable")

    def run(self) -> BootReport:
        import canopen

        t0 = self.clock()
        net = canopen.Network(bus=self.bus)
        # A lockstep loopback answers inside send() and delivers to the network itself.
        threaded = not getattr(self.bus, "delivers_synchronously", False)
        attach = getattr(self.bus, "attach_network", None)
        if attach is not None:
            attach(net)
        if threaded:
            net.notifier = can.Notifier(self.bus, net.listeners, 0.02)
        enabled: list[Any] = []
        try:
            for n in self.nodes:
                net.subscribe(0x700 + n, self._on_heartbeat)
            net.send_message(0x000, bytes([nmt.RESET_COMMUNICATION, 0]))
            self._wait(lambda: all(n in self._bootup for n in self.nodes),
                       self.cfg.boot_timeout)
            missing = [n for n in self.nodes if n not in self._bootup]
            beating = [n for n in missing if n in self._nmt]
            if missing and beating == missing:
                # heartbeats, yet no boot-up after NMT reset communication: no CANopen drive
                # (a CiA 301 node always answers it with its boot-up)
                raise BootError(
                    f"drive profile cia402: drive(s) {', '.join(map(str, missing))} beat "
                    "heartbeats but sent no boot-up after NMT reset communication (not "
                    "CANopen drives): wrong drive profile for these drives (native drives: "
                    "--profile native); no drive was enabled")
            if missing:
                raise BootError(
                    f"drive node{'s' if len(missing) > 1 else ''} "
                    f"{', '.join(map(str, missing))}: no boot-up within "
                    f"{self.cfg.boot_timeout:g} s after NMT reset communication; "
                    "no drive was enabled")
            remote = {}
            for n in self.nodes:
                rn = canopen.RemoteNode(n, canopen.import_od(str(eds_path()), n))
                rn.sdo.RESPONSE_TIMEOUT = self.cfg.step_timeout
                rn.sdo.MAX_RETRIES = 1
                self._filters[n] = guard.SdoAnswerFilter(rn.sdo)  # before it subscribes
                net.add_node(rn)
                remote[n] = rn
                self._retry(n, functools.partial(self._configure, n, rn))
            # (OPERATIONAL is checked by the loop: a drive whose heartbeat says otherwise,
            # or that sends no TPDO, is down and gets its wheel's safe action)
            net.send_message(0x000, bytes([nmt.START, 0]))
            for n in self.nodes:
                enabled.append(remote[n])
                self.info[n]["state"] = self._retry(
                    n, functools.partial(self._enable, n, remote[n])).name
            # the drives consume our heartbeat from now on; the loop keeps it going from its
            # first tick, and until then (the real-time set-up between: up to 0.5 s on a
            # loaded host, longer than the consumer time) a handover producer sends it
            self._start_handover(net, threaded)
        except BootError:
            self._disable(enabled)
            raise
        except canopen.SdoAbortedError as exc:
            self._disable(enabled)
            raise BootError(f"boot: SDO abort: {exc}; no drive left enabled") from None
        except canopen.SdoCommunicationError as exc:
            self._disable(enabled)
            raise BootError(f"boot: {exc}; no drive left enabled") from None
        finally:
            if threaded and net.notifier is not None:
                net.notifier.stop(1.0)
            for n in self.nodes:
                net.unsubscribe(0x700 + n)
            for n, f in self._filters.items():  # counted as foreign, with their service
                self.info[n]["foreign_sdo"] = f.foreign
                if f.foreign:
                    fd = self.p.drives[n].foreign
                    fd["sdo"] = fd.get("sdo", 0) + f.foreign
                    log.warning("cia402 boot: drive node %d: %d foreign SDO frames ignored",
                                n, f.foreign)
        for n in self.nodes:
            d = self.p.drives[n]
            d.state = State.OPERATION_ENABLED
            d.nmt = nmt.OPERATIONAL
            d.heartbeat_t = None
        secs = self.clock() - t0
        log.info("cia402 boot: %d drives OPERATION ENABLED in %.3f s", len(self.nodes), secs)
        return BootReport(self.nodes, secs, self.info)

    def _start_handover(self, net: Any, threaded: bool) -> None:
        """Our first heartbeat (the drives' consumers start on it), then, on a threaded bus,
        the same every ``heartbeat_ms`` (python-can's ``send_periodic``) until the loop's first
        tick takes it over (:meth:`ProfileState.end_handover`) or :data:`HANDOVER_MAX_S` has
        passed: a daemon that never reaches its loop is then lost to the drives, as any.
        On a lockstep bus (delivers synchronously) the first tick comes without a gap."""
        msg = can.Message(arbitration_id=0x700 + self.cfg.controller_id, is_extended_id=False,
                          data=bytes([nmt.OPERATIONAL]))
        if not threaded:
            net.send_message(msg.arbitration_id, msg.data)
            return
        try:
            task = self.bus.send_periodic(msg, self.cfg.heartbeat_ms * 1e-3,
                                          duration=HANDOVER_MAX_S, store_task=False)
        except (can.CanError, NotImplementedError) as exc:  # a bus without cyclic sends
            log.warning("cia402 boot: no handover heartbeat (%s): the loop's first tick must "
                        "come within the consumer time", exc)
            net.send_message(msg.arbitration_id, msg.data)
            return
        self.p.handover = task

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        n = can_id - 0x700
        if not data:
            return
        if data[0] == nmt.INITIALISING:
            self._bootup[n] = self.clock()
        self._nmt[n] = data[0] & 0x7F

    def _wait(self, done: Callable[[], bool], timeout: float) -> None:
        end = self.clock() + timeout
        while not done() and self.clock() < end:
            self.sleep(0.005)

    def _configure(self, n: int, rn: Any) -> None:
        """SDO configuration in PRE-OPERATIONAL; every written value read back."""
        c = self.cfg
        info = self.info[n]
        ident = rn.sdo[0x1018]
        info["identity"] = {k: int(ident[i].raw) for i, k in
                            ((1, "vendor"), (2, "product"), (3, "revision"), (4, "serial"))}
        rated_raw = int(rn.sdo[0x6076].raw)
        rated_nm = rated_raw * c.rated_torque_unit
        lo, hi = RATED_TORQUE_NM
        if not lo <= rated_nm <= hi:
            raise BootError(f"drive node {n}: motor rated torque 0x6076 = {rated_raw} "
                            f"({rated_nm:.3g} Nm with rated_torque_unit "
                            f"{c.rated_torque_unit:g}) is not plausible ({lo:g}..{hi:g} Nm); "
                            "no drive was enabled")
        scale = TorqueScale(rated_nm, c.gear_ratio, c.efficiency)
        try:
            writes = config_writes(c, self.p.period, n, scale)
        except ValueError as exc:
            raise BootError(f"drive node {n}: {exc}; no drive was enabled") from None
        self.p.drives[n].scale = scale
        info["rated_torque_nm"] = scale.rated_torque
        for idx, sub, value, _, _ in writes:
            self._sdo(rn, idx, sub).raw = value
        # every PDO with canopen's maps (disable, map, transmission type 1, enable the used
        # ones): TPDO1 statusword + position, RPDO1 controlword + target torque, the others
        # disabled with empty maps
        for (kind, num), (_, cob, entries) in zip(PDO_NUMBERS, _PDOS, strict=True):
            pdo_map = getattr(rn, kind)[num]
            pdo_map.clear()
            for e in entries:
                pdo_map.add_variable(e >> 16, (e >> 8) & 0xFF)
            pdo_map.cob_id, pdo_map.trans_type, pdo_map.enabled = cob + n, 1, bool(entries)
            pdo_map.save()
        disable_option = int(rn.sdo[0x605C].raw)  # (not written: read back as found)
        checked = {}
        for idx, sub, value, _, what in writes + pdo_expected(n):
            got = _masked(idx, sub, int(self._sdo(rn, idx, sub).raw))
            if got != value:
                raise BootError(f"drive node {n}: {what} 0x{idx:04X}:{sub} read back "
                                f"{got:#x}, wrote {value:#x}; no drive was enabled")
            checked[f"0x{idx:04X}:{sub}"] = got
        self.p.set_expected(n, scale, rated_raw, disable_option)
        self.p.drives[n].max_pm = writes[2][2]
        info["read_back"] = checked

    @staticmethod
    def _sdo(rn: Any, idx: int, sub: int) -> Any:
        obj = rn.sdo[idx]
        return obj[sub] if sub or not hasattr(obj, "raw") else obj

    def _enable(self, n: int, rn: Any) -> State:
        """Walk the CiA 402 state machine to OPERATION ENABLED by controlword (SDO):
        :func:`~stickslip_fw.wire.epos4.enable_operation`, the sequence ``drives jog`` uses."""
        def write(cw: int) -> None:
            rn.sdo[0x6040].raw = cw

        try:
            return epos4.enable_operation(lambda: int(rn.sdo[0x6041].raw), write,
                                          timeout=self.cfg.step_timeout, clock=self.clock,
                                          sleep=self.sleep)
        except epos4.EnableFaultError as exc:
            code = int(rn.sdo[0x603F].raw)
            raise BootError(f"drive node {n}: in {exc.state.name} (error {error_text(code)}); "
                            f"reset it with `stickslip drives reset {n}`") from None
        except epos4.EnableTimeoutError as exc:
            raise BootError(f"drive node {n}: still {exc.state.name} "
                            f"{self.cfg.step_timeout:g} s after controlword "
                            f"0x{exc.controlword:04X}; no drive left enabled") from None
        except epos4.EnableError as exc:
            raise BootError(f"drive node {n}: did not reach OPERATION_ENABLED (now "
                            f"{exc.state.name})") from None

    def _disable(self, nodes: list[Any]) -> None:
        for rn in nodes:
            try:
                rn.sdo[0x6040].raw = CW_SHUTDOWN
            except Exception as exc:  # best effort on the way out
                log.error("drive node %d: could not disable after a failed boot: %s", rn.id,
                          exc)
