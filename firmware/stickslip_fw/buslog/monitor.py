"""The live per-wheel table of ``stickslip monitor``: :class:`MonitorModel` fed with
messages and an explicit ``now``, and :func:`run_monitor`, its recv-and-draw loop."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from stickslip_fw.wire.frames import (
    CanAdapter,
    CtrlRejects,
    CtrlStatus,
    FrameError,
    Heartbeat,
    Telemetry,
)
from stickslip_fw.wire.screen import BAD_DATA, BAD_ID, ERROR_FRAME, screen_frame

__all__ = ["MonitorModel", "run_monitor"]


@dataclass
class _WheelSeen:
    telemetry: Telemetry | None = None
    seen: float | None = None  # monitor clock of the last telemetry [s]
    frames: int = 0
    rate: float = 0.0  # [Hz] smoothed telemetry rate
    drive_state: int | None = None
    drive_seen: float | None = None


#: CiA 301 NMT states in a heartbeat
CIA_NMT_NAMES = {0: "BOOT", 4: "STOPPED", 5: "OPERATIONAL", 127: "PRE-OP"}


class MonitorModel:
    """Per-wheel view of CTRL_TELEMETRY (+ heartbeats) and the loop's CTRL_STATUS.

    Feed it messages with the monitor's own clock (``now`` [s], e.g. ``time.monotonic()`` at
    receipt; the frames' timestamps come from different clocks on different buses); ask for
    :meth:`rows` or :meth:`render` at any ``now``. A wheel whose last telemetry is older than
    ``stale_after`` [s] is marked OLD. Other frames are ignored; undecodable ones are counted.
    """

    COLUMNS = ("wheel", "kind", "omega", "alpha_hat", "state", "torque", "slip", "stale", "safe",
               "limit", "drive", "rate", "age")

    def __init__(self, adapter: CanAdapter, stale_after: float = 0.1) -> None:
        self.adapter = adapter
        self.stale_after = stale_after
        self.wheels: dict[int, _WheelSeen] = {n: _WheelSeen() for n in adapter.nodes}
        self.status: CtrlStatus | None = None
        self.status_seen: float | None = None
        self.frames = 0
        self.unknown = 0
        self.malformed = 0
        self.recv_errors = 0
        self.rejects: CtrlRejects | None = None
        tel = next(iter(adapter.telemetry.values())).name
        self._state_names = {v: k for k, v in adapter.choices(tel, "ramp_state").items()}
        self._kind_names = {v: k.lower() for k, v in adapter.choices(tel, "ctrl_kind").items()}
        hb = next(iter(adapter.heartbeat.values()), None)
        if hb is not None:  # native: DRIVE_HEARTBEAT
            self._drive_names = {v: k for k, v in adapter.choices(hb.name, "drive_state").items()}
            self._hb_ids = {fc.frame_id for fc in adapter.heartbeat.values()}
            self._cia_hb: dict[int, int] = {}
        else:  # cia402: the drives' CiA 301 heartbeats (0x700 + n, the NMT state)
            self._drive_names = dict(CIA_NMT_NAMES)
            self._cia_hb = {0x700 + n: n for n in (*adapter.nodes, *adapter.telemetry)}
            self._hb_ids = set(self._cia_hb)
        self._tel_ids = {fc.frame_id for fc in adapter.telemetry.values()}
        self._status_id = adapter.status.frame_id
        self._rejects_id = adapter.rejects.frame_id

    def feed(self, msg: can.Message, now: float) -> None:
        """Take one received message at monitor time ``now`` [s]. Never raises."""
        try:
            self._feed(msg, now)
        except Exception:  # whatever arrives, the monitor keeps running
            self.malformed += 1

    def _feed(self, msg: can.Message, now: float) -> None:
        self.frames += 1
        why = screen_frame(msg)
        if why in (BAD_ID, BAD_DATA, ERROR_FRAME):
            self.malformed += 1
            return
        if why is not None:  # remote frame, extended id: none of the DBC's frames
            self.unknown += 1
            return
        fid = msg.arbitration_id
        if fid == self._rejects_id:
            f = self.adapter.from_message(msg)
            if isinstance(f, CtrlRejects):
                self.rejects = f
            return
        if fid not in self._tel_ids and fid not in self._hb_ids and fid != self._status_id:
            if self.adapter.kind_of(fid) is None:
                self.unknown += 1
            return
        node = self._cia_hb.get(fid)
        if node is not None:
            if len(msg.data) != 1:
                self.malformed += 1
                return
            w = self.wheels.setdefault(node, _WheelSeen())
            w.drive_state, w.drive_seen = msg.data[0] & 0x7F, now
            return
        try:
            f = self.adapter.from_message(msg)
        except FrameError as exc:
            if exc.kind == "malformed":
                self.malformed += 1
            else:
                self.unknown += 1
            return
        if isinstance(f, Telemetry):
            w = self.wheels.setdefault(f.node, _WheelSeen())
            if w.seen is not None and now > w.seen:
                inst = 1.0 / (now - w.seen)
                w.rate = inst if w.frames < 2 else 0.9 * w.rate + 0.1 * inst
            w.telemetry, w.seen = f, now
            w.frames += 1
        elif isinstance(f, Heartbeat):
            w = self.wheels.setdefault(f.node, _WheelSeen())
            w.drive_state, w.drive_seen = f.state, now
        elif isinstance(f, CtrlStatus):
            self.status, self.status_seen = f, now

    def rows(self, now: float) -> list[dict[str, Any]]:
        """One dict per wheel (keys :attr:`COLUMNS`); values are None when never seen."""
        out = []
        for n in sorted(self.wheels):
            w = self.wheels[n]
            t = w.telemetry
            age = None if w.seen is None else max(now - w.seen, 0.0)
            row: dict[str, Any] = dict.fromkeys(self.COLUMNS)
            row["wheel"] = n
            row["age"] = age
            row["old"] = age is None or age > self.stale_after
            row["drive"] = (None if w.drive_state is None
                            else self._drive_names.get(w.drive_state, str(w.drive_state)))
            if t is not None:
                row.update(
                    kind=self._kind_names.get(t.kind, str(t.kind)), omega=t.omega,
                    alpha_hat=t.alpha_hat,
                    state=None if t.ramp_state == 0 else self._state_names.get(
                        t.ramp_state, str(t.ramp_state)),
                    torque=t.torque, slip=t.slip, stale=t.stale, safe=t.safe, limit=t.limit,
                    rate=w.rate,
                )
            out.append(row)
        return out

    def render(self, now: float) -> str:
        """The table as plain text (no ANSI), a header, one line per wheel, a status line."""
        def flag(v: bool | None, label: str) -> str:
            return "-" if v is None else (label if v else ".")

        hdr = (f"{'wheel':>5} {'kind':<8} {'omega':>8} {'alpha_hat':>9} {'state':<10} "
               f"{'torque':>7} {'slip':<4} {'stale':<5} {'safe':<4} {'limit':<5} "
               f"{'drive':<15} {'rate':>6} {'age':>8}")
        lines = [hdr]
        for r in self.rows(now):
            seen = r["kind"] is not None
            age = "never" if r["age"] is None else f"{r['age']:.2f}s"
            if r["age"] is not None and r["old"]:
                age += " OLD"
            omega = f"{r['omega']:.3f}" if seen else "-"
            alpha = f"{r['alpha_hat']:.2f}" if seen else "-"
            torque = f"{r['torque']:.3f}" if seen else "-"
            rate = f"{r['rate']:.0f}Hz" if seen else "-"
            lines.append(
                f"{r['wheel']:>5} {r['kind'] or '-':<8} {omega:>8} {alpha:>9} "
                f"{r['state'] or '-':<10} {torque:>7} "
                f"{flag(r['slip'], 'SLIP'):<4} {flag(r['stale'], 'STALE'):<5} "
                f"{flag(r['safe'], 'SAFE'):<4} {flag(r['limit'], 'LIM'):<5} "
                f"{r['drive'] or '-':<15} {rate:>6} {age:>8}"
            )
        lines.append(self.status_line(now))
        return "\n".join(lines)

    def status_line(self, now: float) -> str:
        s = self.status
        counts = (f"frames {self.frames}, unknown {self.unknown}, malformed {self.malformed}")
        r = self.rejects
        if r is not None:
            counts += (f" | controller rejects: malformed {r.malformed}, unknown {r.unknown}, "
                       f"error {r.error_frames}, feedback {r.feedback}, foreign {r.foreign}, "
                       f"tuning {r.tuning}, bus {r.bus_errors}")
            if r.drive_mismatch:
                bad = [str(n + 1) for n in range(6) if r.drive_mismatch >> n & 1]
                counts += f", drives not as commanded: {','.join(bad)}"
            if r.foreign_seen:
                counts += ", SECOND CONTROLLER SEEN"
            if r.safe_stop:
                counts += ", SAFE STOP"
        if s is None or self.status_seen is None:
            return f"loop: no CTRL_STATUS yet | {counts}"
        age = max(now - self.status_seen, 0.0)
        old = " OLD" if age > self.stale_after else ""
        return (f"loop: lateness {s.lateness_us} us, compute {s.compute_us} us, overruns "
                f"{s.overruns}, dropped {s.dropped}, age {age:.2f}s{old} | {counts}")


def run_monitor(
    bus: can.BusABC,
    model: MonitorModel,
    draw: Callable[[str], None],
    *,
    refresh: float = 0.1,
    duration: float | None = None,
    stop_event: threading.Event | None = None,
    once: bool = False,
    clock: Callable[[], float] = time.monotonic,
    on_frame: Callable[[can.Message], bool] | None = None,
) -> None:
    """Feed ``model`` from ``bus`` and call ``draw(model.render(now))`` every ``refresh`` [s]
    until ``duration`` [s] passed, ``stop_event`` is set or ``on_frame`` (each frame received)
    returns True. ``once``: draw only at the end.
    """
    stop = stop_event if stop_event is not None else threading.Event()
    start = clock()
    end = None if duration is None else start + duration
    next_draw = start + refresh
    while not stop.is_set():
        now = clock()
        if end is not None and now >= end:
            break
        if not once and now >= next_draw:
            draw(model.render(now))
            next_draw = max(next_draw + refresh, now)
        limit = end if once and end is not None else next_draw
        if end is not None:
            limit = min(limit, end)
        try:
            msg = bus.recv(max(min(limit - now, refresh), 0.0))
        except (can.CanError, OSError):
            model.recv_errors += 1
            time.sleep(min(refresh, 0.01))
            continue
        if msg is not None:
            model.feed(msg, clock())
            if on_frame is not None and on_frame(msg):
                break
    draw(model.render(clock()))
