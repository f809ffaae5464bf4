"""The drive emulator as a real-time process: six DriveModels on a CAN bus, wall clock.

What ``stickslip emulate`` runs. One :class:`~stickslip_sim.drive.DriveModel` per drive node,
each around its own single-wheel plant built from ``[emulator]``, behind a
:class:`~stickslip_sim.emulator.DriveEmulatorNode` (the same node the lockstep runner uses).

Timing: plant time starts at the first SYNC (as in lockstep, where t = 0 is the first tick;
until then the drives are PRE_OPERATIONAL in their heartbeats and their plants rest). From
then on the plants step in ``plant_dt`` (1 ms) steps of simulated time locked to the wall
clock: plant time 0 is placed half a step before the first SYNC's arrival, and once, after
the first few SYNCs, the step grid is re-centred on their median arrival, so that SYNC jitter
under 0.5 ms does not move a sample to another step. The process wakes at every step
boundary (or when a frame arrives), advances every plant by the whole steps elapsed, and then

* answers a SYNC at once: the drives sample at the plant time of that moment (so the sample
  is at SYNC time, to within one plant step) and apply their pending command (one-tick
  synchronous delay, done by the DriveModel);
* takes a DRIVE_COMMAND as the drive's pending command; only decodable, finite torque
  commands reach ``set_command`` and feed that drive's watchdog, which engages the
  configured timeout action (default HOLD) ``command_timeout`` after the last one;
* sends heartbeats every ``heartbeat_period``.

If the process falls behind by more than one step it catches up in one go (counted in
``catch_ups``). SIGTERM / SIGINT end the run cleanly with a summary.
"""

from __future__ import annotations

import gc
import logging
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import can

from stickslip_fw.shell.config import NODES, EmulatorConfig, RobotConfig
from stickslip_fw.shell.frames import CanAdapter, Heartbeat
from stickslip_fw.shell.node import RateLimitedLog
from stickslip_fw.shell.scheduler import LoopStats

from .drive import DriveMode, DriveModel, DriveParams
from .emulator import DriveEmulatorNode
from .friction import FrictionParams
from .wheel import BlockedWheel, NormalForce, QuarterVehicle, WheelParams, WheelPlant
from stickslip_fw.shell.stop import Stoppable

__all__ = ["HB_PRE_OPERATIONAL", "RealtimeEmulator", "build_drives", "build_plant"]

log = logging.getLogger(__name__)

HB_PRE_OPERATIONAL = 127  # DBC drive_state: waiting for the controller's first SYNC
_ANCHOR_SYNCS = 11  # SYNCs whose arrival phase centres the plant step grid


def build_plant(e: EmulatorConfig) -> WheelPlant:
    """The single-wheel plant of ``[emulator]`` (Sect. 4.1 defaults)."""
    body = (BlockedWheel() if e.body == "blocked"
            else QuarterVehicle(mass=e.mass, f_load=e.f_load, c_load=e.c_load))
    return WheelPlant(WheelParams(J=e.J, B=e.B, r=e.r),
                      FrictionParams(mu_s=e.mu_s, mu_k=e.mu_k, v_s=e.v_s, v_k=e.v_k),
                      NormalForce(N0=e.N0, amplitude=e.N_amplitude, f=e.N_freq), body)


def build_drives(e: EmulatorConfig, nodes: Iterable[int] = NODES) -> dict[int, DriveModel]:
    """One DriveModel, with its own plant, per node id."""
    params = DriveParams(
        command_timeout=e.command_timeout,
        timeout_action=DriveMode.HOLD if e.timeout_action == "hold" else DriveMode.FREEWHEEL,
        dt=e.plant_dt,
        torque_limit=e.torque_limit,
    )
    return {n: DriveModel(build_plant(e), params) for n in nodes}


class RealtimeEmulator(Stoppable):
    """Play the drives on ``bus`` against the wall clock.

    Args:
        cfg: the robot configuration (``[emulator]`` is used).
        bus: an open python-can bus (owned by the caller).
        clock: monotonic clock, integer nanoseconds.
        nodes: drive node ids to play (default 1..6).
        adapter: CAN adapter (DBC).
        silence: fault injection: ``(node, t_from, t_to)`` windows [s since start] in which
            that drive's feedback frames are not sent (the drive still samples and applies
            commands at SYNC, as if its answers were lost on the bus).
    """

    def __init__(
        self,
        cfg: RobotConfig,
        bus: can.BusABC,
        clock: Callable[[], int] = time.monotonic_ns,
        *,
        nodes: Iterable[int] | None = None,
        adapter: CanAdapter | None = None,
        silence: Iterable[tuple[int, float, float]] = (),
    ) -> None:
        self.cfg = cfg
        self.bus = bus
        self.clock = clock
        e = cfg.emulator
        self.drives = build_drives(e, NODES if nodes is None else nodes)
        self.node = DriveEmulatorNode(self.drives, adapter, e.heartbeat_period)
        self.adapter = self.node.adapter
        self._sync_id = self.adapter.sync.frame_id
        windows = list(silence)
        for n, a, b in windows:
            if n not in self.drives or not 0 <= a < b:
                raise ValueError(f"silence: need a played node and 0 <= from < to, got "
                                 f"{n}@{a}-{b}")
        self.silence = [(self.adapter.feedback[n].frame_id, round(a * 1e9), round(b * 1e9))
                        for n, a, b in windows]
        self.silenced = 0  # feedback frames not sent (fault injection)
        self.dt = e.plant_dt
        self._dt_ns = round(e.plant_dt * 1e9)
        self.steps = 0  # plant steps done; plant time = steps * dt
        self.catch_ups = 0  # wake-ups that had to advance more than one step
        self.max_steps_behind = 0
        self.anchor_shift_us = 0.0  # how far the step grid was moved to centre the SYNCs
        self.frames_sent = 0
        self.send_errors = 0
        self.recv_errors = 0
        self.answer_stats = LoopStats()  # SYNC received -> last feedback sent, and plant lag
        self._stop = False
        self.stop_reason: str | None = None
        self._rlog = RateLimitedLog(log, 1000)
        self._t0 = 0
        # A drive answers at most one SYNC per quarter loop period (its configured cycle,
        # with room for jitter): a second SYNC source, or a SYNC flood, is not amplified
        # into feedback frames.
        self._min_sync_ns = round(cfg.loop.period * 1e9) // 4
        self.syncs_ignored = 0
        self._recv_error_run = 0
        self._last_arrival = 0



    @property
    def plant_time(self) -> float:
        """Simulated time of the plants [s]."""
        return self.steps * self.dt

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            self._rlog.warn("send", self.steps, f"send 0x{msg.arbitration_id:03X} failed: {exc}")
        else:
            self.frames_sent += 1

    def _poll(self, bus: can.BusABC) -> can.Message | None:
        """A frame already queued (non-blocking), or None."""
        try:
            return bus.recv(0.0)
        except (can.CanError, OSError) as exc:
            self.recv_errors += 1
            self._rlog.warn("recv", self.steps, f"receive failed: {exc}")
            return None

    def _arrival(self, msg: can.Message, now: int) -> int:
        """Clock reading [ns] when ``msg`` arrived: from its receive timestamp (kernel,
        CLOCK_REALTIME) if that is recent, else ``now``; never before the previous one."""
        age = time.time() - msg.timestamp if msg.timestamp else -1.0
        t = now - round(age * 1e9) if 0.0 < age < 0.5 else now
        t = max(t, self._last_arrival)
        self._last_arrival = t
        return t

    def _silenced(self, frame_id: int, since_ns: int) -> bool:
        return any(f == frame_id and a <= since_ns < b for f, a, b in self.silence)

    def _advance_to(self, now_ns: int) -> None:
        """Step every plant by the whole ``dt`` steps elapsed up to ``now_ns`` (since start)."""
        k = now_ns // self._dt_ns - self.steps
        if k <= 0:
            return
        if k > 1:
            self.catch_ups += 1
            if k > self.max_steps_behind:
                self.max_steps_behind = k
        self.node.advance(k * self.dt)
        self.steps += k

    def run(self, duration: float | None = None,
            stop_event: threading.Event | None = None) -> dict[str, Any]:
        """Serve until ``duration`` [s], ``stop_event`` or SIGTERM/SIGINT; the summary."""
        if duration is not None and not duration > 0:
            raise ValueError(f"duration: must be > 0 s, got {duration!r}")
        old = self._install_signals()
        # What is alive now is never garbage: keep the collector from rescanning it (a full
        # collection over the loaded DBC and libraries stalls the loop for milliseconds).
        gc.collect()
        gc.freeze()
        try:
            self._loop(duration, stop_event)
        finally:
            gc.unfreeze()
            self._restore_signals(old)
        return self.summary()

    def _loop(self, duration: float | None, stop_event: threading.Event | None) -> None:
        clock = self.clock
        node = self.node
        bus = self.bus
        send = self._send
        dt_ns = self._dt_ns
        sync_id = self._sync_id
        stats = self.answer_stats
        hb_ns = round(self.cfg.emulator.heartbeat_period * 1e9)
        t0 = self._t0 = clock()  # wall start: --duration and --silence count from here
        end = None if duration is None else round(duration * 1e9)
        p0: int | None = None  # clock reading at plant time 0 (set by the first SYNC)
        phases: list[int] = []
        next_pre_hb = 0
        last_sync: int | None = None
        sync_len = self.adapter.sync.length
        while True:
            if self._stop:
                break
            if stop_event is not None and stop_event.is_set():
                self.request_stop("stop_event")
                break
            now = clock()
            msg = None
            if p0 is not None:
                # Frames that queued up while this process did not run (a stall) are taken
                # first, each at its arrival time, before the plants are brought to "now":
                # otherwise a stalled emulator would trip its own watchdogs although the
                # commands arrived in time.
                msg = self._poll(bus)
                if msg is None:
                    self._advance_to(now - p0)
            if end is not None and now - t0 >= end:
                self.request_stop("duration")
                break
            if msg is not None:
                pass
            elif p0 is not None:
                for m in node.heartbeats(self.plant_time):
                    send(m)
                wake = p0 + (self.steps + 1) * dt_ns  # the next plant step
            else:
                if now - t0 >= next_pre_hb:
                    for n in self.drives:
                        send(self.adapter.to_message(Heartbeat(n, HB_PRE_OPERATIONAL)))
                    next_pre_hb += hb_ns
                wake = t0 + next_pre_hb
            if msg is None:
                if end is not None:
                    wake = min(wake, t0 + end)
                try:
                    msg = bus.recv(max(wake - now, 0) * 1e-9)
                except (can.CanError, OSError) as exc:
                    self.recv_errors += 1
                    self._rlog.warn("recv", self.steps, f"receive failed: {exc}")
                    self._recv_error_run += 1
                    if self._recv_error_run > 10:  # a failing socket, not one bad frame
                        time.sleep(self.dt)
                    continue
                self._recv_error_run = 0
                if msg is None:
                    continue
            t_rx = self._arrival(msg, clock())
            is_sync = (msg.arbitration_id == sync_id and not msg.is_error_frame
                       and not msg.is_remote_frame and not msg.is_extended_id
                       and len(msg.data) == sync_len)
            if is_sync:
                if last_sync is not None and t_rx - last_sync < self._min_sync_ns:
                    self.syncs_ignored += 1
                    self._rlog.warn("sync", self.steps, "SYNC sooner than a quarter period after "
                                    "the last one: ignored (a second SYNC source?)")
                    continue
                last_sync = t_rx
            if p0 is None and is_sync:
                # Plant time 0 is the first SYNC (as in lockstep), offset by half a step so
                # that SYNC jitter below +-0.5 ms always samples at the same whole step.
                p0 = t_rx - dt_ns // 2
            if p0 is not None:
                # Bring the plants to the arrival time: a SYNC samples them then, and a
                # command feeds the watchdog at that plant time.
                self._advance_to(t_rx - p0)
            if is_sync:
                since = t_rx - t0
                for r in node.handle(msg, self.plant_time):
                    if self.silence and self._silenced(r.arbitration_id, since):
                        self.silenced += 1
                        continue
                    send(r)
                t_done = clock()
                assert p0 is not None
                phase = (t_rx - p0) - self.steps * dt_ns  # SYNC arrival within its plant step
                if len(phases) < _ANCHOR_SYNCS:
                    phases.append(phase)
                    if len(phases) == _ANCHOR_SYNCS:
                        # Re-centre the step grid once on the typical SYNC arrival (the first
                        # SYNC is often late or early by a few hundred us): from now on
                        # arrivals sit mid-step, and each sample is at the same whole step
                        # as in lockstep, with room for +-0.5 ms of jitter.
                        p0 += sorted(phases)[_ANCHOR_SYNCS // 2] - dt_ns // 2
                        self.anchor_shift_us = (sorted(phases)[_ANCHOR_SYNCS // 2]
                                                - dt_ns // 2) / 1e3
                else:
                    stats.record(t_done - t_rx, phase)
            else:
                node.handle(msg, self.plant_time)

    def summary(self) -> dict[str, Any]:
        """Counters and the final drive states (JSON-serialisable)."""
        n = self.node
        wall = (self.clock() - self._t0) * 1e-9 if self._t0 else 0.0
        drives = {}
        for k, d in self.drives.items():
            s = d.plant_state
            drives[str(k)] = {
                "omega": s.omega, "theta": s.theta, "slip_distance": s.slip_distance,
                "contact_work": s.contact_loss, "work_in": s.work_in, "distance": s.x,
                "timed_out": d.timed_out, "status": d.status(),
                "rejected_commands": d.rejected_commands,
            }
        return {
            "stop_reason": self.stop_reason,
            "wall_s": round(wall, 6),
            "plant_time_s": round(self.plant_time, 6),
            "plant_steps": self.steps,
            "catch_ups": self.catch_ups,
            "max_steps_behind": self.max_steps_behind,
            "anchor_shift_us": self.anchor_shift_us,
            "syncs_answered": n.syncs,
            "syncs_ignored": self.syncs_ignored,
            "commands_taken": n.commands,
            "dropped": n.dropped,
            "frames_sent": self.frames_sent,
            "silenced": self.silenced,
            "send_errors": self.send_errors,
            "recv_errors": self.recv_errors,
            "answer_us": self.answer_stats.lateness_us(),
            "sample_lag_us": self.answer_stats.compute_us(),
            "drives": drives,
            "bus": getattr(self.bus, "channel_info", type(self.bus).__name__),
        }
