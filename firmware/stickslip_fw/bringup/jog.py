"""Jog one wheel of a CiA 402 drive by SDO, limited, guarded by the drive: ``stickslip drives jog``.

The sequence (:func:`jog`): refuse a torque above ``[drives] max_torque`` or a time above
:data:`MAX_JOG_S`; listen first, sending nothing, for another master (a SYNC, NMT, SDO or RPDO
frame, the daemon's heartbeat: :func:`~stickslip_fw.bringup.guard.check_only_master`, at least
two of its heartbeat periods) and refuse at the first one heard (our SYNC would interleave with
its SYNC and its RPDOs would fight the jog's setpoint; a booting daemon would enable the
drives under us); refuse a drive in FAULT, and refuse if another drive of 1..6 is enabled (our
SYNC would make it apply its target torque). Then arm the drive's own guard
(:class:`~stickslip_fw.bringup.guard.DriveGuard`: heartbeat consumer 0x1016:1 of our heartbeat,
0x6007 = disable voltage), so a jog killed with SIGKILL leaves no drive enabled; write 0x6060 =
10 (CST) and 0x6071 = 0, then controlword shutdown, switch on, enable operation (each
confirmed by the statusword: :func:`stickslip_fw.wire.epos4.enable_operation`, the daemon's
boot's sequence); write 0x6071 = the torque in per mille (0x6076 of the drive x
``rated_torque_unit`` x gear x efficiency) and hold it for the time asked while sending SYNC
(the drive applies a CST setpoint at SYNC; we are the only master) and reading position 0x6064
and torque 0x6077 about every 0.1 s; a master frame of anyone else meanwhile ends the jog.
Then, always (also on an exception or the stop event: try/finally), 0x6071 = 0 and controlword
shutdown, confirmed by the statusword (READY TO SWITCH ON or SWITCH ON DISABLED), and the drive
restored as found, read back: 0x6060, 0x6071 (0 if it was not: a setpoint is never left
behind), 0x1016:1 and 0x6007, before our heartbeat stops.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from stickslip_fw.bringup.drives import WHEELS, DriveError, DriveLink, _state_name
from stickslip_fw.bringup.guard import DriveGuard, MasterError, check_only_master, listen_floor
from stickslip_fw.config import DrivesConfig
from stickslip_fw.core.params import DEFAULT_PERIOD
from stickslip_fw.wire import ds402, epos4

__all__ = ["MAX_JOG_S", "JogError", "JogResult", "JogSample", "check_jog", "check_listen", "jog",
           "listen_for_sync"]

#: [s] the longest jog
MAX_JOG_S = 10.0
#: [s] between position / torque reads
SAMPLE_S = 0.1
SYNC_ID = 0x080
#: plausible motor rated torque 0x6076 [Nm] (as the daemon's boot checks it)
_RATED_NM = (0.005, 20.0)
_DISABLED = ("READY TO SWITCH ON", "SWITCH ON DISABLED")
_ENABLED = ("SWITCHED ON", "OPERATION ENABLED", "QUICK STOP ACTIVE")


class JogError(ValueError):
    """A jog refused before anything was written (one line)."""


@dataclass(frozen=True, slots=True)
class JogSample:
    """One read during the jog: ``t`` [s] from the torque write, position 0x6064 [counts],
    torque actual 0x6077 [per mille] and in [Nm] at the wheel."""

    t: float
    position: int
    torque_per_mille: int
    torque_nm: float


@dataclass
class JogResult:
    """What :func:`jog` did; ``ok`` only if every step was confirmed."""

    node: int
    wheel: str
    torque_nm: float  # [Nm] asked, at the wheel
    per_mille: int  # 0x6071 written
    seconds: float  # [s] asked
    enabled: bool = False  # OPERATION ENABLED in CST confirmed
    disabled: bool = False  # shutdown confirmed at the end
    final_state: str = "-"
    stopped_early: bool = False  # Ctrl-C / SIGTERM
    guarded: bool = False  # the drive's heartbeat consumer of our heartbeat armed
    restored: bool = False  # 0x6060, 0x6071, 0x1016:1, 0x6007 as found, read back
    error: str | None = None
    restore_errors: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    samples: list[JogSample] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.enabled and self.disabled and self.restored and self.error is None

    @property
    def moved(self) -> int:
        """[counts] position change over the jog (0 without two samples)."""
        return self.samples[-1].position - self.samples[0].position if len(self.samples) > 1 \
            else 0

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["ok"], d["moved"] = self.ok, self.moved
        return d


def check_jog(torque: float, seconds: float, drives: DrivesConfig) -> None:
    """JogError unless |torque| <= ``drives.max_torque`` [Nm] and 0 < seconds <= MAX_JOG_S."""
    if not abs(torque) <= drives.max_torque:
        raise JogError(f"--torque {torque:g} Nm: beyond the [drives] max_torque "
                       f"{drives.max_torque:g} Nm")
    if not 0 < seconds <= MAX_JOG_S:
        raise JogError(f"--seconds {seconds:g}: must be > 0 and <= {MAX_JOG_S:g} s")


def listen_for_sync(link: DriveLink, seconds: float) -> float | None:
    """Listen for a SYNC (0x080) of another producer for at most ``seconds`` [s]: the time
    [s] until the first one was heard (the listen ends there), None if none was."""
    heard = threading.Event()

    def on_sync(_id: int, _data: bytearray, _t: float) -> None:
        heard.set()

    t0 = time.monotonic()
    link.network.subscribe(SYNC_ID, on_sync)
    try:
        return time.monotonic() - t0 if heard.wait(seconds) else None
    finally:
        link.network.unsubscribe(SYNC_ID, on_sync)


def _write(link: DriveLink, node: int, index: int, fmt: str, value: int, what: str) -> None:
    link.download(node, index, 0, struct.pack(fmt, value), what)


def _read(link: DriveLink, node: int, index: int, fmt: str, what: str) -> int:
    raw = link.upload(node, index, 0, what)
    assert raw is not None
    if len(raw) < struct.calcsize(fmt):
        raise DriveError(node, f"0x{index:04X} {what}: {len(raw)} bytes")
    return int(struct.unpack_from(fmt, raw)[0])


def _step(link: DriveLink, node: int, cw: int, want: tuple[str, ...], timeout: float,
          what: str) -> str:
    """Write controlword ``cw``, poll the statusword until its state is one of ``want``."""
    _write(link, node, 0x6040, "<H", cw, f"controlword ({what})")
    t_end = time.monotonic() + timeout
    while True:
        st = _state_name(link.statusword(node))
        if st in want or time.monotonic() >= t_end:
            break
        time.sleep(0.01)
    if st not in want:
        raise DriveError(node, f"{what}: statusword says {st}, not {' or '.join(want)} "
                               f"within {timeout:g} s")
    return st


def _enable(link: DriveLink, node: int, timeout: float) -> None:
    """Shutdown, switch on, enable operation, each confirmed by the statusword within
    ``timeout`` [s]: :func:`~stickslip_fw.wire.epos4.enable_operation`, the daemon's boot's
    sequence."""
    try:
        epos4.enable_operation(
            lambda: link.statusword(node),
            lambda cw: _write(link, node, 0x6040, "<H", cw, "controlword (enable)"),
            timeout=timeout, poll=0.01)
    except epos4.EnableError as exc:
        raise DriveError(node, f"enable: {exc}") from None


def _scale(link: DriveLink, node: int, drives: DrivesConfig) -> ds402.TorqueScale:
    rated = _read(link, node, 0x6076, "<I", "motor rated torque") * drives.rated_torque_unit
    if not _RATED_NM[0] <= rated <= _RATED_NM[1]:
        raise DriveError(node, f"0x6076 motor rated torque {rated:g} Nm is not plausible "
                               f"({_RATED_NM[0]:g}..{_RATED_NM[1]:g} Nm; check "
                               "rated_torque_unit)")
    return ds402.TorqueScale(rated, drives.gear_ratio, drives.efficiency)


def _others_enabled(link: DriveLink, node: int) -> list[tuple[int, str]]:
    """The drives of 1..6 other than ``node`` that answer and are enabled (switched on or
    beyond): our SYNC would make them apply their target torque."""
    hits = [h.node for h in link.scan(n for n in WHEELS if n != node) if h.sdo]
    out = []
    for n in hits:
        st = _state_name(link.statusword(n))
        if st in _ENABLED:
            out.append((n, st))
    return out


def jog(link: DriveLink, node: int, torque: float, seconds: float, drives: DrivesConfig, *,
        sync_period: float = DEFAULT_PERIOD, listen: float = 0.3,
        stop: threading.Event | None = None,
        on_sample: Callable[[JogSample], None] | None = None) -> JogResult:
    """Jog ``node`` with ``torque`` [Nm at the wheel] for ``seconds`` [s] (module doc).

    JogError (nothing sent on the bus) for a limit or another master; (nothing written) for a
    drive in FAULT or another drive enabled; otherwise a JogResult whose ``error`` names the
    first step not confirmed (the drive is still shut down and restored after it).
    ``sync_period`` [s]: our SYNC while the torque is applied; ``listen`` [s]: for another
    master first (at least :func:`~stickslip_fw.bringup.guard.listen_floor`).
    """
    check_jog(torque, seconds, drives)
    check_listen(listen, drives)
    try:
        check_only_master(link, listen, drives)  # before anything is sent
    except MasterError as exc:
        raise JogError(str(exc)) from None
    before = _state_name(link.statusword(node))
    if before == "FAULT":
        raise JogError(f"node {node}: in FAULT; clear it first (stickslip drives reset "
                       f"{node})")
    if before in _ENABLED:
        raise JogError(f"node {node}: already {before} (someone else enabled it); nothing "
                       f"was written (stickslip drives reset {node} disables it)")
    others = _others_enabled(link, node)
    if others:
        n, st = others[0]
        raise JogError(f"node {n}: {st}: this jog's SYNC would make it apply its target "
                       f"torque; nothing was written (stickslip drives reset {n} disables it)")
    scale = _scale(link, node, drives)
    pm = scale.to_per_mille(torque)
    res = JogResult(node, WHEELS.get(node, ""), torque, pm, seconds)
    step_t = drives.step_timeout
    found = {"mode": _read(link, node, 0x6060, "<b", "modes of operation"),
             "target": _read(link, node, 0x6071, "<h", "target torque")}
    guard = DriveGuard(link, node, drives.controller_id)
    try:
        try:
            guard.arm()  # before the drive is enabled
            res.guarded = True
            _write(link, node, 0x6071, "<h", 0, "target torque")
            _write(link, node, 0x6060, "<b", ds402.MODE_CST, "modes of operation")
            _enable(link, node, step_t)
            mode = _read(link, node, 0x6061, "<b", "modes of operation display")
            if mode != ds402.MODE_CST:
                raise DriveError(node, f"0x6061 reads mode {mode}, not {ds402.MODE_CST} (CST)")
            res.enabled = True
            _write(link, node, 0x6071, "<h", pm, "target torque")
            t0 = time.monotonic()
            next_sample = t0
            while (now := time.monotonic()) < t0 + seconds:
                if stop is not None and stop.is_set():
                    res.stopped_early = True
                    break
                if (what := guard.foreign()) is not None:
                    raise DriveError(node, f"another master appeared during the jog ({what}); "
                                           "stopped")
                link.network.send_message(SYNC_ID, b"")
                if now >= next_sample:
                    next_sample += SAMPLE_S
                    s = _sample(link, node, scale, now - t0)
                    res.samples.append(s)
                    if on_sample is not None:
                        on_sample(s)
                    st = _state_name(link.statusword(node))
                    if st != "OPERATION ENABLED":
                        raise DriveError(node, f"left OPERATION ENABLED during the jog ({st})")
                time.sleep(sync_period)
            link.network.send_message(SYNC_ID, b"")
            s = _sample(link, node, scale, time.monotonic() - t0)
            res.samples.append(s)
            if on_sample is not None:
                on_sample(s)
        except DriveError as exc:
            res.error = str(exc)
        except BaseException:
            res.stopped_early = True
            raise
        finally:
            _disable(link, node, res, step_t, before)
    finally:
        _restore(link, node, res, found)
        guard.release()
        res.restore_errors.extend(guard.errors)
        res.restored = not res.restore_errors
    return res


def check_listen(listen: float, drives: DrivesConfig) -> None:
    """JogError if ``listen`` [s] is below :func:`~stickslip_fw.bringup.guard.listen_floor`."""
    floor = listen_floor(drives)
    if not listen >= floor:
        raise JogError(f"--listen {listen:g}: below the floor of {floor:g} s (two heartbeat "
                       f"periods of the daemon's producer, [drives] heartbeat_ms = "
                       f"{drives.heartbeat_ms})")


def _restore(link: DriveLink, node: int, res: JogResult, found: dict[str, int]) -> None:
    """0x6060 and 0x6071 as found (0x6071: 0 if it was not; a setpoint is never left), read
    back; failures go to ``res.restore_errors``."""
    for index, fmt, what, value in ((0x6060, "<b", "modes of operation", found["mode"]),
                                    (0x6071, "<h", "target torque", 0)):
        try:
            _write(link, node, index, fmt, value, f"{what} (restore)")
            back = _read(link, node, index, fmt, f"{what} (restore)")
            if back != value:
                res.restore_errors.append(f"node {node}: 0x{index:04X} {what}: wrote {value}, "
                                          f"reads back {back}")
        except DriveError as exc:
            res.restore_errors.append(str(exc))
    if found["target"]:
        res.notes.append(f"0x6071 target torque was {found['target']} before the jog; left 0")


def _sample(link: DriveLink, node: int, scale: ds402.TorqueScale, t: float) -> JogSample:
    pos = _read(link, node, 0x6064, "<i", "position actual value")
    tq = _read(link, node, 0x6077, "<h", "torque actual value")
    return JogSample(round(t, 3), pos, tq, scale.to_wheel(tq))


def _disable(link: DriveLink, node: int, res: JogResult, timeout: float,
             found: str = "READY TO SWITCH ON") -> None:
    """0x6071 = 0, controlword shutdown, confirmed; then, for a drive found in SWITCH ON
    DISABLED, disable voltage back to it, confirmed. Failures go to ``res.error``."""
    errors: list[str] = []
    try:
        _write(link, node, 0x6071, "<h", 0, "target torque")
    except DriveError as exc:
        errors.append(str(exc))
    try:
        res.final_state = _step(link, node, ds402.CW_SHUTDOWN, _DISABLED, timeout,
                                "shutdown at the end")
        res.disabled = True
        if found == "SWITCH ON DISABLED" and res.final_state != found:
            res.final_state = _step(link, node, ds402.CW_DISABLE_VOLTAGE, (found,), timeout,
                                    "disable voltage at the end")
    except DriveError as exc:
        errors.append(str(exc))
    if errors and res.error is None:
        res.error = "; ".join(errors)
