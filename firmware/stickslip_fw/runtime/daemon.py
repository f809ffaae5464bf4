"""The real-time controller daemon: ControllerNode on a CAN bus, one tick per period.

The loop follows ros2_control's ``read(); update(); write();`` then ``sleep_until(next +=
period)``, with the CANopen-style timing of docs/daemon.md "One tick":

1. sleep to the absolute deadline (:class:`PeriodicScheduler`: overruns counted, skip-ahead);
2. send SYNC;
3. *read*: receive until every configured drive answered or ``collect_deadline`` after the
   SYNC; tuning requests are answered as they arrive; everything else goes to the node, which
   counts malformed frames, unknown ids and error frames;
4. *update + write*: ``finish_tick`` and send the six commands, six telemetry frames and the
   status frame (which carries this tick's lateness, the previous tick's compute time and the
   overrun count);
5. statistics, per-wheel stale/safe counters, the optional trace row.

A send that fails (``can.CanOperationError`` such as ENOBUFS or a full TX queue, bus-off,
any ``OSError``) is counted and logged rate-limited; the tick goes on. A failing ``recv``
ends that tick's collect phase (counted, logged). Nothing in the loop raises on bus trouble.

Real-time set-up (``[rt]``) is applied in :meth:`Daemon.run` from the loop's own thread:
SCHED_FIFO, CPU affinity, ``mlockall``; ``gc.freeze(); gc.disable()`` after ``warmup_ticks``
ticks. Steps that are not permitted are warnings, unless ``require_rt`` (then
:class:`~stickslip_fw.runtime.rt.RtError` before any frame is sent).

SIGTERM / SIGINT / SIGHUP (handlers installed by ``run`` when it runs in the main thread) set a stop
flag; the loop leaves at the next tick boundary, sends zero torque + disable to every drive
followed by one SYNC (a drive applies a command at the next SYNC), flushes the trace and
returns the summary.
"""

from __future__ import annotations

import gc
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from stickslip_fw.config import RobotConfig, wheel_setups
from stickslip_fw.core.params import Variant
from stickslip_fw.files import AtomicFile, check_target
from stickslip_fw.node import ControllerNode, RateLimitedLog, TickTiming
from stickslip_fw.profiles.base import BootReport, DriveProfile
from stickslip_fw.profiles.registry import make_profile
from stickslip_fw.runtime.rt import RtReport, freeze_gc, restore_gc, rt_config_of, rt_process
from stickslip_fw.runtime.scheduler import DurationStats, PeriodicScheduler, TickTimingStats
from stickslip_fw.runtime.sdnotify import SdNotifier
from stickslip_fw.runtime.stop import Stoppable
from stickslip_fw.runtime.trace import CONTROLLER_COLUMNS
from stickslip_fw.wire.drive_status import STATUS_ENABLED
from stickslip_fw.wire.frames import CanAdapter, FrameError

__all__ = ["Daemon"]

log = logging.getLogger(__name__)

_DRAIN_MAX = 16  # frames taken without waiting once every drive has answered
_PRE_SYNC_MAX = 256  # frames queued before a SYNC, taken (and judged) before sending it
#: rounds of the last shutdown step (and of the release) repeated while a drive has not
#: confirmed it, each waiting the shutdown wait (5 periods)
SHUTDOWN_RETRIES = 4
_RECV_ERRORS_MAX = 64  # consecutive receive errors that end a collect phase


class Daemon(Stoppable):
    """The controller loop around a :class:`ControllerNode`.

    Args:
        cfg: the robot configuration (``[loop]``, ``[rt]``, controllers, ``[wheels]``).
        bus: an open python-can bus (owned by the caller, not shut down here).
        clock: monotonic clock, integer nanoseconds.
        sleep: relative sleep in seconds (the scheduler's).
        controller: ``None``/``"traction"`` = ``[wheels]`` as configured, ``"velocity"`` = all
            wheels PID (see :func:`~stickslip_fw.config.wheel_setups`).
        adapter: CAN adapter (DBC); default: the shipped DBC.
        trace: per-tick trace CSV path; default ``[loop] trace`` (None/"" = no trace).
        rt: attempt the ``[rt]`` set-up at all (``--no-rt`` passes False).
        require_rt: raise RtError if a requested real-time step is not permitted.
        warmup_ticks: ticks before the gc is frozen (``[rt] gc_freeze``).
        rate_limit_ticks: a repeated warning is logged at most once per this many ticks.
        notifier: systemd notifications (default: from $NOTIFY_SOCKET / $WATCHDOG_USEC).
        profile: the drive profile; default: ``[drives] profile`` of the config.
    """

    def __init__(
        self,
        cfg: RobotConfig,
        bus: can.BusABC,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
        *,
        controller: str | None = None,
        adapter: CanAdapter | None = None,
        trace: str | Path | None = None,
        rt: bool = True,
        require_rt: bool = False,
        warmup_ticks: int = 50,
        rate_limit_ticks: int = 100,
        force: bool = False,
        wall: Callable[[], float] = time.time,
        notifier: SdNotifier | None = None,
        profile: DriveProfile | None = None,
    ) -> None:
        self.cfg = cfg
        #: systemd notifications (READY after the first tick, WATCHDOG from the loop,
        #: STOPPING at shutdown); a no-op without $NOTIFY_SOCKET
        self.notifier = notifier if notifier is not None else SdNotifier()
        self.bus = bus
        self.clock = clock
        self.sleep = sleep
        if profile is None:
            adapter, profile = make_profile(cfg, adapter)
        self.node = ControllerNode(wheel_setups(cfg, controller), adapter, cfg.loop.period,
                                   cfg.drives.counts_per_rev,
                                   rate_limit_ticks=rate_limit_ticks,
                                   tuning=cfg.tuning.policy(),
                                   integrity=cfg.integrity_policy(), profile=profile)
        self.profile = self.node.profile
        self.boot_report: BootReport | None = None
        self.wall = wall
        self.adapter = self.node.adapter
        self.scheduler = PeriodicScheduler(cfg.loop.period_ns, clock=clock, sleep=sleep,
                                           spin_ns=cfg.loop.spin_us * 1000)
        self.stats = TickTimingStats()
        self.sync_to_command = DurationStats()  # SYNC -> last frame of the tick sent
        self.sync_to_collected = DurationStats()  # SYNC -> end of the feedback collection
        if trace is None:
            self.trace_path = cfg.trace_path()
        else:
            self.trace_path = Path(trace) if str(trace) else None
        self.force = force
        if self.trace_path is not None:
            check_target(self.trace_path, force)  # before anything runs
        self.rt = rt
        self.require_rt = require_rt
        self.warmup_ticks = warmup_ticks
        self._rlog = RateLimitedLog(log, rate_limit_ticks)
        self._collect_ns = round(cfg.loop.collect_deadline * 1e9)
        # At shutdown nothing is time-critical: wait longer for the drives' confirmations.
        self._shutdown_wait_ns = max(self._collect_ns, 5 * cfg.loop.period_ns)
        self._stop = False
        self.stop_reason: str | None = None
        self.ticks = 0  # ticks run (a deadline reached just as the loop stops is not one)
        self.frames_sent = 0
        self.send_errors = 0
        self.recv_errors = 0
        self.trace_rows = 0
        self.gc_frozen = False
        self.rt_report: RtReport | None = None
        self.stale_ticks = dict.fromkeys(self.node.wheels, 0)
        self.safe_ticks = dict.fromkeys(self.node.wheels, 0)
        self.shutdown_info: dict[str, Any] = {}
        self._shutdown_syncs: set[int] = set()  # SYNC counters the shutdown sent
        self._late_loop_answers = 0
        #: what makes the run fail (non-zero exit) though it ran: a drive not confirmed
        #: disabled at shutdown, the profile's supervision problems (see summary)
        self.problems: list[str] = []
        self._trace: AtomicFile | None = None
        self._trace_file: AtomicFile | None = None
        self.trace_errors = 0
        self.trace_complete = True
        self.gaps = 0
        self.gap_max_s = 0.0  # [s] the longest gap between two SYNCs beyond stale_limit
        self.skipped_past_end = 0  # deadlines a stall skipped from the end of --duration on
        self._last_sync_ns: int | None = None
        self._t0_ns = 0

    # -- control -------------------------------------------------------------


    # -- I/O helpers ---------------------------------------------------------
    def _send(self, msg: can.Message) -> bool:
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            self._rlog.warn("send", self.node.tick,
                            f"send 0x{msg.arbitration_id:03X} failed: {exc} "
                            f"({self.send_errors} send errors so far)")
            return False
        self.frames_sent += 1
        return True

    def _recv(self, timeout: float) -> tuple[can.Message | None, bool]:
        """(message or None, ok); ok False after a receive error."""
        try:
            return self.bus.recv(timeout), True
        except (can.CanError, OSError) as exc:
            self.recv_errors += 1
            self._rlog.warn("recv", self.node.tick,
                            f"receive failed: {exc} ({self.recv_errors} receive errors so far)")
            return None, False

    def _collect(self, t_sync: int) -> int:
        """Read until every drive answered or the collect deadline; returns the clock then."""
        node = self.node
        clock = self.clock
        end = t_sync + self._collect_ns
        missing = node.missing_feedback()
        drained = 0
        errors = 0
        now = clock()
        while True:
            if missing:
                if now >= end:
                    break
                timeout = (end - now) * 1e-9
            else:
                if now >= end or drained >= _DRAIN_MAX:
                    break
                timeout = 0.0
                drained += 1
            msg, ok = self._recv(timeout)
            if not ok:
                # transport trouble ends nothing early: keep reading until the deadline,
                # unless the bus is failing on every call
                errors += 1
                if errors >= _RECV_ERRORS_MAX:
                    break
                now = clock()
                continue
            errors = 0
            if msg is None:
                if not missing:
                    break
                now = clock()
                continue
            for reply in node.handle(msg):
                self._send(reply)
            missing = node.missing_feedback()
            now = clock()
        return now

    def _pre_sync_drain(self) -> None:
        """Take what queued up since the last collect phase, before the next SYNC is sent.

        Feedback among it was sent before that SYNC (it can answer nothing: early or late);
        tuning requests are answered; everything is judged by the node. Bounded, so junk
        cannot delay the SYNC by more than ``_PRE_SYNC_MAX`` cheap receives.
        """
        node = self.node
        for _ in range(_PRE_SYNC_MAX):
            msg, ok = self._recv(0.0)
            if not ok or msg is None:
                return
            for reply in node.handle(msg):
                self._send(reply)

    # -- trace ---------------------------------------------------------------
    def _open_trace(self) -> None:
        if self.trace_path is None:
            return
        self._trace_file = AtomicFile(self.trace_path, force=self.force, buffering=1 << 18,
                                      encoding="ascii", partial=True)
        self._trace = self._trace_file
        self._trace_write(",".join(CONTROLLER_COLUMNS) + "\n", 0)

    def _trace_write(self, text: str, rows: int) -> bool:
        """Write ``rows`` trace rows; a failure (ENOSPC, EIO) stops tracing, never the loop.

        The trace keeps the whole rows that reached the disk (:class:`AtomicFile`, partial).
        """
        f = self._trace
        if f is None:
            return False
        try:
            f.write(text, rows)
        except (OSError, ValueError) as exc:
            self._trace_failed(exc)
            return False
        return True

    def _trace_failed(self, exc: BaseException) -> None:
        self.trace_errors += 1
        self.trace_complete = False
        self._trace = None  # no more trace rows; the loop goes on
        tf = self._trace_file
        landed = tf.records if tf is not None else self.trace_rows
        log.error("trace %s: write failed (%s); tracing stopped, the loop goes on; "
                  "%d rows are on the disk", self.trace_path,
                  getattr(exc, "strerror", None) or exc, landed)

    def _trace_tick(self, t: float) -> None:
        rows = []
        for r in self.node.records():
            # Same formatting as trace.write_trace: 9 significant digits, PID state empty.
            rows.append(f"{t:.9g},{r.node},{r.omega:.9g},{r.alpha_hat:.9g},"
                        f"{r.state or ''},{r.torque:.9g}\n")
        if self._trace_write("".join(rows), len(rows)):
            self.trace_rows += len(rows)  # buffered; the rows on the disk at _close_trace

    def _close_trace(self) -> None:
        """Commit the trace: what reached the disk (whole rows) is kept, ``trace_rows`` is
        the number of rows in the file; nothing at all written: no file, no temporary."""
        tf = self._trace_file
        f, self._trace = self._trace, None
        if tf is None:
            return
        self._trace_file = None
        try:
            if f is not None:
                tf.flush()
        except OSError as exc:
            self._trace_failed(exc)
        try:
            tf.commit()
        except OSError as exc:
            if self.trace_errors == 0:
                self.trace_errors += 1
                self.trace_complete = False
            log.error("trace %s: %s", self.trace_path, exc)
            self.trace_rows = 0
            return
        self.trace_rows = tf.records

    # -- the loop ------------------------------------------------------------
    def run(self, duration: float | None = None,
            stop_event: threading.Event | None = None) -> dict[str, Any]:
        """Run until ``duration`` [s] of ticks, ``stop_event``, SIGTERM/SIGINT/SIGHUP; the summary.

        Raises RtError (before anything is sent) if ``require_rt`` and RT is not permitted.
        """
        if duration is not None and not duration > 0:
            raise ValueError(f"duration: must be > 0 s, got {duration!r}")
        # The drives first (CiA 402: NMT, SDO configuration, enable); BootError = nothing on.
        self.boot_report = self.profile.boot(
            self.bus, tuple(self.node.wheels), clock=lambda: self.clock() * 1e-9,
            sleep=self.sleep)
        rt_cfg = rt_config_of(self.cfg.rt) if self.rt else None
        with rt_process(rt_cfg, require=self.require_rt,
                        on_stop=self.request_stop) as self.rt_report:
            gc_was_enabled = True
            try:
                self._open_trace()
                try:
                    gc_was_enabled = self._loop(duration, stop_event)
                finally:
                    self._shutdown()
                    self._close_trace()
            finally:
                if self.gc_frozen:
                    restore_gc(gc_was_enabled)
                else:
                    gc.unfreeze()  # undo the start-up freeze (no-op if there was none)
        return self.summary()

    def _loop(self, duration: float | None, stop_event: threading.Event | None) -> bool:
        node = self.node
        sched = self.scheduler
        clock = self.clock
        stats = self.stats
        to_command, to_collected = self.sync_to_command, self.sync_to_collected
        send = self._send
        wall = self.wall
        sync_sent = self.profile.sync_sent
        # Below stale_limit a late SYNC is an ordinary missed sample (the encoder span logic
        # handles it); beyond it the drives ran without us (watchdog, clock wrap): a gap.
        gap_ns = max(3 * self.cfg.loop.period_ns // 2, round(self.cfg.loop.stale_limit * 1e9))
        notifier = self.notifier
        freeze_at = self.warmup_ticks if (self.rt and self.cfg.rt.gc_freeze) else -1
        gc_was_enabled = True
        stale, safe = self.stale_ticks, self.safe_ticks
        if freeze_at >= 0:
            # Move everything alive at start-up to the permanent generation now, so the
            # collection inside freeze_gc() after warm-up scans only the warm-up's objects
            # (a full collection there takes ~10 ms: an overrun).
            gc.collect()
            gc.freeze()
        # Tick 0 is due one millisecond from now: anchored at "now", it would already be
        # past when wait_next() looks, and the scheduler would count an overrun.
        sched.start(clock() + 1_000_000)
        t0 = sched.start_ns
        assert t0 is not None
        self._t0_ns = t0
        end_ns = None if duration is None else t0 + round(duration * 1e9)
        prev_compute_ns = 0
        while True:
            if self._stop:
                break
            if stop_event is not None and stop_event.is_set():
                self.request_stop("stop_event")
                break
            nxt = sched.next_deadline_ns
            if end_ns is not None and nxt is not None and nxt >= end_ns:
                self.request_stop("duration")
                break
            tick = sched.wait_next()
            if self._stop:
                break
            if end_ns is not None and tick.deadline_ns >= end_ns:  # skipped past the end
                # the deadlines it skipped from the end on are not the run's (docs/daemon.md,
                # "The end of a run": ticks + skipped = the run's control ticks)
                self.skipped_past_end = min(tick.skipped, (tick.deadline_ns - end_ns)
                                            // self.cfg.loop.period_ns)
                self.request_stop("duration")
                break
            t = (tick.deadline_ns - t0) * 1e-9
            timing = TickTiming(tick.lateness_ns // 1000, prev_compute_ns // 1000,
                                sched.overruns, self.send_errors + self.recv_errors)
            self._pre_sync_drain()
            sync = node.start_tick(t, not_before=wall())
            send(sync)
            t_sync = clock()
            sync_sent((t_sync - t0) * 1e-9)  # the sample time of drives without a clock
            # A gap between two SYNCs longer than stale_limit (skipped deadlines, or a stall
            # anywhere in the loop, e.g. SIGSTOP between the wake-up and the SYNC).
            last = self._last_sync_ns
            if last is not None and t_sync - last > gap_ns:
                self.gaps += 1
                self.gap_max_s = max(self.gap_max_s, (t_sync - last) * 1e-9)
                node.note_gap((t_sync - last) * 1e-9)
            self._last_sync_ns = t_sync
            t_read = self._collect(t_sync)
            for m in node.finish_tick(t, timing):
                send(m)
            t_sent = clock()
            compute_ns = (t_sync - tick.woke_ns) + (t_sent - t_read)
            stats.record(tick.lateness_ns, compute_ns)
            to_command.record(t_sent - t_sync)
            to_collected.record(t_read - t_sync)
            prev_compute_ns = compute_ns
            self.ticks += 1
            if notifier.enabled:
                if self.ticks == 1:
                    notifier.ready(f"running: {len(node.wheels)} wheels, period "
                                   f"{self.cfg.loop.period * 1e3:g} ms")
                notifier.tick(t_sent)
            for r in node.records():
                stale[r.node] += r.stale
                # in its safe action: stale past the limit, or its drive down (fault, lost
                # heartbeat or NMT state, drift)
                safe[r.node] += r.safe
            if self._trace is not None:
                self._trace_tick(t)
            if self.ticks == freeze_at:
                gc_was_enabled = freeze_gc()
                self.gc_frozen = True
        return gc_was_enabled

    def _shutdown(self) -> None:
        """Zero torque + disable to every drive, each followed by a SYNC.

        A drive applies a command at the next SYNC and reports the status of the period
        before it, so: disable, SYNC (the drives apply it), disable again, SYNC (their
        answers confirm it: status bit 0 clear).
        """
        node = self.node
        self.notifier.stopping(f"stopping ({self.stop_reason or 'stop'}): zero torque and "
                               "disable to every drive")
        t = (self.clock() - self._t0_ns) * 1e-9 if self._t0_ns else 0.0
        sent = 0
        statuses: dict[int, int] = {}
        confirmed_set: set[int] = set()
        syncs = 0
        last_sync = self._last_sync_ns
        n_steps = len(self.profile.shutdown_steps)
        # the steps in order; a profile whose shutdown must be confirmed (cia402: a drive
        # not confirmed is a fault of the run) repeats the last one (bounded) while a drive
        # has not confirmed: a host that starves the drives for longer than one wait delays
        # their answers, it does not make a disabled drive enabled
        must_confirm = self.profile.confirms_shutdown
        for step in range(n_steps + (SHUTDOWN_RETRIES if must_confirm else 0)):
            if step >= n_steps and set(node.wheels) <= confirmed_set:
                break
            sent += sum(self._send(m) for m in node.shutdown_messages(t, min(step,
                                                                               n_steps - 1)))
            # SYNCs at least one period apart, as in the loop (drives ignore a SYNC that comes
            # much sooner than their cycle)
            if last_sync is not None:
                due = last_sync + self.cfg.loop.period_ns
                while (now := self.clock()) < due:
                    self.sleep((due - now) * 1e-9)
            last_sync = self.clock()
            if not self._send(node.start_tick(t)):
                continue
            syncs += 1
            self._shutdown_syncs.add(node.counter)
            statuses = self._await_feedback(node.counter)
            if step >= n_steps - 1:
                confirmed_set |= {n for n, st in statuses.items() if not st & STATUS_ENABLED}
        confirmed = sorted(confirmed_set)
        released = self._release()
        self.shutdown_info = {
            "commands_sent": sent,
            "drives": len(self.profile.nodes),
            "syncs_sent": syncs,
            "disabled_confirmed": confirmed,
            # answers to loop SYNCs that arrived only during the shutdown (a starved host):
            # late feedback the loop never saw (its ticks were stale)
            "late_loop_answers": self._late_loop_answers,
        }
        if released is not None:
            self.shutdown_info["consumer_stopped_confirmed"] = released
        missing = sorted(set(node.wheels) - set(confirmed))
        if missing and released is not None:  # (a profile that confirms its drives: cia402)
            self.problems.append(f"shutdown: drive{'s' if len(missing) > 1 else ''} "
                                 f"{', '.join(map(str, missing))} not confirmed disabled")
            log.error("%s", self.problems[-1])
        log.info("shutdown: zero torque + disable sent (%d frames), drives %s confirmed disabled",
                 sent, confirmed)

    def _release(self) -> list[int] | None:
        """After the disable, the profile's release frames (CiA 402: heartbeat consumers
        off, 0x1016:1 = 0) before our last heartbeat; the drives that confirmed it."""
        if not self.profile.confirms_shutdown:
            return None
        msgs, released = self.profile.release_messages, self.profile.released
        got: set[int] = set()
        for _ in range(1 + SHUTDOWN_RETRIES):  # again (bounded) while a drive has not answered
            if set(self.node.wheels) <= got:
                break
            for m in msgs():
                self._send(m)
            end = self.clock() + self._shutdown_wait_ns
            while not set(self.node.wheels) <= got:
                now = self.clock()
                if now >= end:
                    break
                msg, ok = self._recv((end - now) * 1e-9)
                if not ok:
                    break
                if msg is not None:
                    n = released(msg)
                    if n is not None:
                        got.add(n)
        missing = sorted(set(self.node.wheels) - got)
        if missing:
            self.problems.append(f"shutdown: heartbeat consumer of drive(s) "
                                 f"{', '.join(map(str, missing))} not confirmed stopped "
                                 "(they may latch EMCY 0x8130)")
        return sorted(got)

    def _await_feedback(self, counter: int) -> dict[int, int]:
        """Status bits of the drives answering SYNC ``counter``, until all or a deadline."""
        node = self.node
        fb_ids = node.feedback_ids
        out: dict[int, int] = {}
        end = self.clock() + self._shutdown_wait_ns
        while len(out) < len(node.wheels):
            now = self.clock()
            if now >= end:
                break
            msg, ok = self._recv((end - now) * 1e-9)
            if not ok:
                break
            if msg is None or msg.arbitration_id not in fb_ids:
                continue
            try:
                fb = self.profile.decode_feedback(fb_ids[msg.arbitration_id], msg)
            except FrameError:
                continue
            if fb.sync == counter:
                out[fb.node] = fb.status
            elif fb.sync not in self._shutdown_syncs:
                self._late_loop_answers += 1
        return out

    # -- results -------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Loop statistics and counters (JSON-serialisable)."""
        node = self.node
        sched = self.scheduler
        rt: dict[str, Any] = {}
        if self.rt_report is not None:
            rt = {s.name: {"applied": s.applied, "detail": s.detail}
                  for s in self.rt_report.steps if s.requested}
        rt["gc_freeze"] = {"applied": self.gc_frozen,
                           "detail": f"after {self.warmup_ticks} ticks" if self.gc_frozen
                           else "not applied"}
        report = self.profile.report()  # (one pass over the drives' supervision)
        # the selfcal wheels' friction estimates [Nm] at the end (only with such wheels)
        friction = {str(n): {"friction_s": w.rec.friction_s, "friction_k": w.rec.friction_k,
                             "cycles": w.rec.cal_cycles}
                    for n, w in node.wheels.items()
                    if w.setup.kind == "traction" and w.setup.traction.variant is Variant.SELFCAL}
        extra: dict[str, Any] = {"friction_estimates": friction} if friction else {}
        return {
            "ticks": self.ticks,
            "period_s": self.cfg.loop.period,
            "stop_reason": self.stop_reason,
            "controllers": {str(s.node): s.kind for s in node.setups()},
            "overruns": sched.overruns - self.skipped_past_end,
            "skipped": sched.skipped - self.skipped_past_end,
            "lateness_us": self.stats.lateness_us(),
            "compute_us": self.stats.compute_us(),
            "sync_to_command_us": self.sync_to_command.us(),
            "collect_us": self.sync_to_collected.us(),
            "frames_sent": self.frames_sent,
            "send_errors": self.send_errors,
            "recv_errors": self.recv_errors,
            "dropped_frames": node.dropped,
            "dropped_malformed": node.dropped_malformed,
            "dropped_unknown": node.dropped_unknown,
            "error_frames": node.error_frames,
            "late_feedback": node.late_feedback,
            "rejected": dict(node.rejected),
            "foreign_controller_frames": node.foreign_seen,
            "safe_stop": node.safe_stop_reason,
            "drive_mismatch_ticks": {str(n): w.mismatch_ticks for n, w in node.wheels.items()},
            "gaps": self.gaps,
            "tune_changes": node.tune_changes,
            "tuning_enabled": node.tuning.enabled,
            "stale_ticks": {str(n): v for n, v in self.stale_ticks.items()},
            "safe_ticks": {str(n): v for n, v in self.safe_ticks.items()},
            "tune_requests": node.tune_requests,
            "rt": rt,
            "shutdown": self.shutdown_info,
            "profile": self.profile.name,
            "boot": None if self.boot_report is None else {
                "seconds": self.boot_report.seconds, "nodes": list(self.boot_report.nodes),
                "info": {str(n): dict(v) for n, v in self.boot_report.info.items()}},
            "drive_events": node.drive_events,
            "drive_supervision": {k: v for k, v in report.items()
                                  if k not in ("problems", "warnings")},
            "problems": self.problems + self._run_problems() + [str(p) for p in _list(report)],
            "warnings": self._run_warnings() + [str(w) for w in _list(report, "warnings")],
            "trace": str(self.trace_path) if self.trace_path is not None else None,
            "trace_rows": self.trace_rows,
            "trace_errors": self.trace_errors,
            "trace_complete": self.trace_complete,
            "bus": getattr(self.bus, "channel_info", type(self.bus).__name__),
            **extra,
        }


    def _run_problems(self) -> list[str]:
        """The loop's own problems (docs/daemon.md "Exit code"): another controller's frames,
        the latched safe stop, a stall the drives' heartbeat consumers saw."""
        out = []
        sup = self.node.supervisor
        if sup.foreign_control:
            what = ", ".join(f"{n} {k}" for k, n in sorted(sup.foreign_control.items()))
            act = ("safe stop latched" if sup.policy.foreign_controller == "safe_stop" else
                   "NOT acted on: [integrity] foreign_controller = \"warn\"")
            out.append(f"another controller on the bus: {what} ({act})")
        if self.node.safe_stop_reason is not None:
            out.append(f"safe stop: {self.node.safe_stop_reason}; every wheel held")
        consumer = self.profile.consumer_timeout
        if consumer is not None and self.gap_max_s > consumer:
            out.append(f"loop stalled: {self.gap_max_s * 1e3:.0f} ms between two SYNCs, longer "
                       f"than the drives' heartbeat consumer time ({consumer * 1e3:.0f} ms): "
                       "they lost our heartbeat and took their abort connection action "
                       "(0x6007, quick stop)")
        return out

    def _run_warnings(self) -> list[str]:
        """What the loop did that does not fail the run, said: the ``warn`` opt-in, gaps,
        wheels in their safe action."""
        out = []
        if self.node.supervisor.policy.foreign_controller == "warn":
            out.append("[integrity] foreign_controller = \"warn\" (an explicit opt-in): "
                       "another controller's frames are counted, not acted on")
        if self.gaps:
            out.append(f"{self.gaps} loop gap(s), the longest {self.gap_max_s * 1e3:.0f} ms: "
                       "encoders re-primed, the drives may have held")
        for n, v in self.safe_ticks.items():
            if v:
                out.append(f"wheel {n}: {v} ticks in its safe action")
        return out


def _list(report: dict[str, Any], key: str = "problems") -> list[Any]:
    p = report.get(key, [])
    return list(p) if isinstance(p, list) else []
