"""The drive emulator as a real-time process: six DriveModels and one plant on a CAN bus.

What ``stickslip emulate`` runs. One :class:`~stickslip_sim.drives.model.DriveModel` per drive node,
all in front of one plant (:func:`~stickslip_sim.config.build_plant` of ``[emulator] plant``:
independent single wheels, or the robot), behind a
:class:`~stickslip_sim.drives.native.DriveEmulatorNode` (the same node the lockstep runner uses).

Timing: plant time starts at the first SYNC (as in lockstep, where t = 0 is the first tick;
until then the drives are PRE_OPERATIONAL in their heartbeats and the plant rests). From
then on the plant steps in ``plant_dt`` (1 ms) steps of simulated time locked to the wall
clock: plant time 0 is placed half a step before the first SYNC's arrival, and once, after
the first few SYNCs, the step grid is re-centred on their median arrival, so that SYNC jitter
under 0.5 ms does not move a sample to another step. The process wakes at every step
boundary (or when a frame arrives), advances the plant by the whole steps elapsed, and then

* answers a SYNC at once: the drives sample at the plant time of that moment (so the sample
  is at SYNC time, to within one plant step; native drives report that step's time in
  ``sample_time``, CiA 402 drives, which report no time, give the angle extrapolated to the
  SYNC's arrival, see ``Cia402DriveEmulatorNode.sample_lead``) and apply their pending
  command (one-tick synchronous delay, done by the DriveModel);
* takes a DRIVE_COMMAND as the drive's pending command; only decodable, finite torque
  commands reach ``set_command`` and feed that drive's watchdog, which engages the
  configured timeout action (default HOLD) ``command_timeout`` after the last one;
* sends heartbeats every ``heartbeat_period``.

If the process falls behind by more than one step it catches up in one go (counted in
``catch_ups``; ``step_us`` is the wall time of each plant advance). SIGTERM / SIGINT end the
run cleanly with a summary.

A plant with a body (the robot on the stairs) adds its pose and the climb to the summary:
body x, z, pitch, whether the rear axle passed the finish line, and, with a
:class:`FinishRule` (``stickslip emulate --until-finish``), the emulator stops itself at the
finish line or when the robot is stuck, with the rule of the lockstep climbs
(:func:`stickslip_sim.stairs.scenario.run_stairs`), checked at each SYNC on plant time.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import can
import numpy as np
from stickslip_fw.config import NODES, RobotConfig
from stickslip_fw.node import RateLimitedLog
from stickslip_fw.profiles.registry import DEFAULT_PROFILE
from stickslip_fw.runtime.rt import RtConfig, RtReport, rt_process
from stickslip_fw.runtime.scheduler import DurationStats
from stickslip_fw.runtime.stop import Stoppable
from stickslip_fw.wire.ds402 import TorqueScale
from stickslip_fw.wire.frames import CanAdapter

from stickslip_sim.config import EmulatorConfig, build_drives, build_plant, emulator_config_of
from stickslip_sim.drives.model import SyncGate
from stickslip_sim.drives.native import HB_PRE_OPERATIONAL
from stickslip_sim.drives.protocol import DriveNode, drive_protocol
from stickslip_sim.plants.base import Plant
from stickslip_sim.plants.climb import ClimbWatch, FinishRule

__all__ = ["HB_PRE_OPERATIONAL", "ClimbWatch", "FinishRule",
           "RealtimeEmulator", "build_drives", "build_plant", "finish_line"]

log = logging.getLogger(__name__)

_ANCHOR_SYNCS = 11  # SYNCs whose arrival phase centres the plant step grid
_KERNEL_RX_MAX = 500_000_000  # [ns] older receive timestamps are not trusted (clock steps);
#                                   younger ones place frames queued during a stall of up to 0.5 s


def finish_line(plant: Plant) -> float | None:
    """[m] rear-axle x of the plant's finish line (last riser + wheel radius), None if none.

    For the shipped robot and stairs this is ``StairsScenario().finish_x``.
    """
    stairs = getattr(plant, "stairs", None)
    geometry = getattr(plant, "geometry", None)
    if stairs is None or geometry is None or plant.body() is None:
        return None
    return float(stairs.last_riser + geometry.r)


class RealtimeEmulator(Stoppable):
    """Play the drives on ``bus`` against the wall clock.

    Args:
        cfg: the robot configuration (``[emulator]`` is used, validated here).
        bus: an open python-can bus (owned by the caller).
        clock: monotonic clock, integer nanoseconds.
        nodes: drive node ids to play (default 1..6).
        adapter: CAN adapter (DBC).
        silence: fault injection: ``(node, t_from, t_to)`` windows [s since start] in which
            that drive's feedback frames are not sent (the drive still samples and applies
            commands at SYNC, as if its answers were lost on the bus).
        emulator: the emulator configuration to use instead of ``cfg``'s ``[emulator]``.
        plant: the plant to play (default: built from the emulator configuration); it needs
            a wheel for every played node.
        until: stop the run when this climb rule decides (needs a plant with a body);
            ``stop_reason`` is then ``"top"``, ``"stuck"`` or ``"timeout"``.
        kernel_rx_time: (default on) take a frame's arrival from its receive timestamp (kernel's,
            CLOCK_REALTIME, as socketcan and udp_multicast give it) instead of the moment this
            process reads it, so that the process being descheduled while a SYNC waits in the
            socket does not move the sample to a later plant step; back from a stall, frames
            waiting in the socket are read (each placed at its own time) before the plant
            catches up to now. Used only with the real clock and when the timestamp is at
            most ``_KERNEL_RX_MAX`` old (``kernel_rx_used`` counts the SYNCs it placed;
            ``answer_us`` then includes the time the SYNC waited in the socket).

        profile: the drive protocol, a name of the registry's
            (:data:`stickslip_fw.profiles.registry.PROFILES`; default its first): ``native``
            (the DBC's frames) or ``cia402`` (CANopen CiA 301 + 402 CST:
            :class:`~stickslip_sim.drives.cia402.Cia402DriveEmulatorNode`; the drives power on
            at start with their boot-up frames, answer SDO and NMT and heartbeat on the wall
            clock before the first SYNC, and the plant starts at the first SYNC as in native;
            ``silence`` drops the drive's TPDOs 0x180/0x280/0x380/0x480 + node).
        scale: cia402 torque units (default: the EDS's 0x6076 under ``cfg``'s ``[drives]``,
            :func:`~stickslip_fw.profiles.cia402.default_torque_scale`: 0.177 Nm, 80:1, 0.9).

    The plant is ``self.plant``; ``self.drives`` the DriveModels.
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
        emulator: EmulatorConfig | None = None,
        plant: Plant | None = None,
        until: FinishRule | None = None,
        kernel_rx_time: bool = True,
        profile: str = DEFAULT_PROFILE,
        scale: TorqueScale | None = None,
        truth: bool = True,
    ) -> None:
        self.cfg = cfg
        self.bus = bus
        self.clock = clock
        e = self.emulator = emulator if emulator is not None else emulator_config_of(cfg)
        played = tuple(NODES if nodes is None else nodes)
        self.plant = plant if plant is not None else build_plant(e, played)
        self.drives = build_drives(e, played)
        proto = drive_protocol(profile)  # ValueError naming the known ones
        self.profile = profile
        self.adapter = adapter if adapter is not None else CanAdapter()
        self.node: DriveNode = proto.drive_node(
            self.plant, self.drives, drives_cfg=cfg.drives, adapter=self.adapter,
            heartbeat_period=e.heartbeat_period, scale=scale)
        # simulation only: after each SYNC's feedback, the plant truth per drive (PLANT_TRUTH,
        # where the protocol's DBC has it), so that a HIL bus log alone gives Fig. 13
        self.truth = bool(truth)
        windows = list(silence)
        for n, a, b in windows:
            if n not in self.drives or not 0 <= a < b:
                raise ValueError(f"silence: need a played node and 0 <= from < to, got "
                                 f"{n}@{a}-{b}")
        self.silence = [(f, round(a * 1e9), round(b * 1e9))
                        for n, a, b in windows for f in self.node.feedback_ids(n)]
        self.silenced = 0  # feedback frames not sent (fault injection)
        body = self.plant.body()
        if until is not None and body is None:
            raise ValueError(f"until-finish: plant {e.plant!r} has no body to reach a finish line "
                             f"(use the stairs plant)")
        self.finish_x = until.finish_x if until is not None else finish_line(self.plant)
        self.watch = ClimbWatch(until, body[0], self.plant.t, self._heights()) if (
            until is not None and body is not None) else None
        self.kernel_rx_time = bool(kernel_rx_time) and clock is time.monotonic_ns
        self.kernel_rx_used = 0  # SYNCs placed by their kernel receive time
        self.syncs_sampled_late = 0  # SYNCs that found the plant past their arrival
        self.kernel_rx_shift = DurationStats()  # how much earlier than read, ns
        self.dt = self.plant.dt
        self._dt_ns = round(self.dt * 1e9)
        self.steps = 0  # plant steps done; plant time = steps * dt
        self.catch_ups = 0  # wake-ups that had to advance more than one step
        self.max_steps_behind = 0
        self.step_time = DurationStats()  # wall time of each plant advance
        self.anchor_shift_us = 0.0  # how far the step grid was moved to centre the SYNCs
        self.frames_sent = 0
        self.send_errors = 0
        self.recv_errors = 0
        self.answer_time = DurationStats()  # SYNC received -> last feedback sent
        self.sample_lag = DurationStats()  # SYNC phase within the plant step (plant lag)
        self._stop = False
        self.stop_reason: str | None = None
        self.rt_report: RtReport | None = None
        self._rlog = RateLimitedLog(log, 1000)
        self._t0 = 0
        self._sync_gate = SyncGate(cfg.loop.period_ns)
        self._recv_error_run = 0
        self._last_arrival = 0

    def _heights(self) -> list[float]:
        """The wheels' axle z [m] for the stuck rule (none if the plant has no wheels)."""
        fn = getattr(self.plant, "wheel_heights", None)
        return list(fn()) if fn is not None else []

    @property
    def syncs_ignored(self) -> int:
        """SYNCs not answered (sooner than a quarter period after the last one)."""
        return self._sync_gate.ignored

    @property
    def plant_time(self) -> float:
        """Simulated time of the plant [s]."""
        return self.plant.t

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            self._rlog.warn("send", self.steps, f"send 0x{msg.arbitration_id:03X} failed: {exc}")
        else:
            self.frames_sent += 1

    def _reply(self, msg: can.Message, t: float, since_ns: int) -> None:
        """Hand ``msg`` to the node at node time ``t``; send its answers but the silenced."""
        for r in self.node.handle(msg, t):
            if self.silence and self._silenced(r.arbitration_id, since_ns):
                self.silenced += 1
                continue
            self._send(r)

    def _silenced(self, frame_id: int, since_ns: int) -> bool:
        return any(f == frame_id and a <= since_ns < b for f, a, b in self.silence)

    def _advance_to(self, now_ns: int) -> None:
        """Step the plant by the whole ``dt`` steps elapsed up to ``now_ns`` (since start)."""
        k = now_ns // self._dt_ns - self.steps
        if k <= 0:
            return
        if k > 1:
            self.catch_ups += 1
            if k > self.max_steps_behind:
                self.max_steps_behind = k
        c0 = self.clock()
        self.node.step(k)
        self.step_time.record(self.clock() - c0)
        self.steps += k

    def run(self, duration: float | None = None, stop_event: threading.Event | None = None,
            rt: RtConfig | None = None) -> dict[str, Any]:
        """Serve until ``duration`` [s], ``stop_event`` or SIGTERM/SIGINT; the summary.

        ``rt``: real-time settings for the run (:func:`~stickslip_fw.runtime.rt.rt_process`,
        as the daemon's; what was applied is ``self.rt_report``). The start-up gc freeze is
        always done.
        """
        if duration is not None and not duration > 0:
            raise ValueError(f"duration: must be > 0 s, got {duration!r}")
        with rt_process(rt, on_stop=self.request_stop, freeze=True) as self.rt_report:
            self._loop(duration, stop_event)
        return self.summary()

    def _loop(self, duration: float | None, stop_event: threading.Event | None) -> None:
        clock = self.clock
        node = self.node
        bus = self.bus
        send = self._send
        dt_ns = self._dt_ns
        answer_time, sample_lag = self.answer_time, self.sample_lag
        watch = self.watch
        plant = self.plant
        kernel_rx = self.kernel_rx_time
        t0 = self._t0 = clock()  # wall start: --duration and --silence count from here
        end = None if duration is None else round(duration * 1e9)
        p0: int | None = None  # clock reading at plant time 0 (set by the first SYNC)
        phases: list[int] = []  # first SYNCs: arrival - nominal plant time [ns]
        first_rx: int | None = None
        period_ns = self.cfg.loop.period_ns
        polled = False  # after a stall, the socket was read empty: catch up now
        idle_due: int | None = None  # before the first SYNC: when the drives' next idle is due
        for m in node.power_on(0.0):  # the drives switch on with the emulator
            send(m)
        while True:
            if self._stop:
                break
            if stop_event is not None and stop_event.is_set():
                self.request_stop("stop_event")
                break
            now = clock()
            behind = False
            was_polled, polled = polled, False
            if p0 is not None:
                if kernel_rx and not was_polled and (now - p0) // dt_ns - self.steps > 1:
                    # back from a stall: first read what waits in the socket (each frame is
                    # placed at its kernel receive time), then catch up to now
                    behind = True
                else:
                    self._advance_to(now - p0)
            if end is not None and now - t0 >= end:
                self.request_stop("duration")
                break
            if p0 is not None:
                for m in node.heartbeats(node.time_at(plant.t)):
                    send(m)
                wake = p0 + (self.steps + 1) * dt_ns  # the next plant step
            elif kernel_rx and not was_polled and idle_due is not None and now > idle_due + dt_ns:
                # before the first SYNC, back from a stall of ours: first the frames that wait
                # in the socket (a master's heartbeat among them, at its receive time), then
                # the drives' timeouts, or a consumer would see a heartbeat late that was not
                behind = True
                wake = now
            else:  # before the first SYNC the drives run on the wall clock
                frames, again = node.idle((now - t0) * 1e-9)
                for m in frames:
                    send(m)
                wake = idle_due = t0 + round(again * 1e9)
            if end is not None:
                wake = min(wake, t0 + end)
            if behind:
                wake = now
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
                polled = behind  # nothing was waiting: catch up at the top
                continue
            t_rx = clock()
            is_sync = node.is_sync(msg)
            if kernel_rx and msg.timestamp:
                # the kernel's receive time on our clock (CLOCK_REALTIME -> monotonic)
                k_rx = round(msg.timestamp * 1e9) - (time.time_ns() - clock())
                if t_rx - _KERNEL_RX_MAX <= k_rx <= t_rx:
                    if is_sync:
                        self.kernel_rx_used += 1
                        self.kernel_rx_shift.record(t_rx - k_rx)
                    t_rx = k_rx
            t_rx = max(t_rx, self._last_arrival)  # never before the previous frame
            self._last_arrival = t_rx
            if is_sync and not self._sync_gate.accept(t_rx):
                self._rlog.warn("sync", self.steps, "SYNC sooner than a quarter period after "
                                "the last one: ignored (a second SYNC source?)")
                continue
            if p0 is None and is_sync:
                # Plant time 0 is the first SYNC (as in lockstep), offset by half a step so
                # that SYNC jitter below +-0.5 ms always samples at the same whole step.
                p0 = t_rx - dt_ns // 2
                node.start_plant((p0 - t0) * 1e-9)
            if p0 is not None:
                # Bring the plant to the arrival time: a SYNC samples them then, and a
                # command feeds the watchdog at that plant time.
                self._advance_to(t_rx - p0)
                if is_sync and (t_rx - p0) // dt_ns < self.steps:
                    # the plant is past the SYNC's arrival already (stepped while the SYNC
                    # waited): it samples late, at the plant's time
                    self.syncs_sampled_late += 1
            t_node = node.time_at(plant.t) if p0 is not None else (t_rx - t0) * 1e-9
            if not is_sync:  # commands; SDO, NMT, heartbeats of a CANopen master
                self._reply(msg, t_node, t_rx - t0)
                continue
            assert p0 is not None
            phase = (t_rx - p0) - self.steps * dt_ns  # SYNC arrival within its plant step
            # Drives without a clock of their own (CiA 402) sample at the SYNC's arrival: the
            # grid puts the SYNC mid-step (the arrivals' median, half a step after the step
            # the sample is at, as in lockstep), so a SYNC off the middle by jitter samples
            # that much off the step, not at the step itself.
            node.sample_lead = (phase - dt_ns // 2) * 1e-9
            self._reply(msg, t_node, t_rx - t0)
            node.sample_lead = 0.0
            t_done = clock()
            if self.truth:
                for m in node.plant_truth():
                    send(m)
            if len(phases) < _ANCHOR_SYNCS:
                # arrival against the SYNC's nominal plant time (i loop periods after the
                # first), not just within its step: a first SYNC off by more than half a step
                # must not leave every later sample a whole step off
                if first_rx is None:
                    first_rx = t_rx
                i = round((t_rx - first_rx) / period_ns)
                phases.append((t_rx - p0) - i * period_ns)
                if len(phases) == _ANCHOR_SYNCS:
                    # Re-centre the step grid once on the typical SYNC arrival (the first SYNC
                    # is often late or early by a few hundred us): from now on arrivals sit
                    # mid-step, and each sample is at the same whole step as in lockstep,
                    # with room for +-0.5 ms of jitter.
                    shift = int(np.median(phases)) - dt_ns // 2  # _ANCHOR_SYNCS odd: exact
                    p0 += shift
                    node.start_plant((p0 - t0) * 1e-9)
                    self.anchor_shift_us = shift / 1e3
            else:
                answer_time.record(t_done - t_rx)
                sample_lag.record(phase)
            if watch is not None:
                outcome = watch.update(plant.t, plant.body()[0],  # type: ignore[index]
                                       self._heights())
                if outcome is not None:
                    self.request_stop(outcome)
                    break

    def summary(self) -> dict[str, Any]:
        """Counters and the final drive states (JSON-serialisable)."""
        n = self.node
        p = self.plant
        wall = (self.clock() - self._t0) * 1e-9 if self._t0 else 0.0
        drives: dict[str, dict[str, Any]] = {}
        for k, d in self.drives.items():
            s = p.truth(k)
            drives[str(k)] = {
                "omega": p.omega(k), "theta": p.theta(k), "slip_distance": s.slip_distance,
                "contact_work": s.contact_work, "work_in": s.work_in, "distance": s.x,
                "timed_out": d.timed_out, "status": d.status(),
                "rejected_commands": d.rejected_commands,
            }
            drives[str(k)].update(n.drive_report(k))
        body = p.body()
        if body is not None:
            for key in drives:
                extra = p.truth(int(key))
                for f in ("motor_energy", "slip_distance_sliding", "z", "in_contact"):
                    if hasattr(extra, f):
                        drives[key][f] = getattr(extra, f)
        climb: dict[str, Any] | None = None
        if body is not None and self.finish_x is not None:
            w = self.watch
            climb = {"finish_x": self.finish_x, "passed_finish": body[0] >= self.finish_x,
                     "outcome": w.outcome if w is not None else None,
                     "time": w.time if w is not None else None,
                     "best_x": w.best_x if w is not None else None}
        steps = self.step_time.us() if len(self.step_time) else None
        return {
            "stop_reason": self.stop_reason,
            "profile": self.profile,
            "wall_s": round(wall, 6),
            "plant_time_s": round(self.plant_time, 6),
            "plant_steps": self.steps,
            "catch_ups": self.catch_ups,
            "max_steps_behind": self.max_steps_behind,
            "step_us": steps,  # wall time per plant advance (one step unless catching up)
            "anchor_shift_us": self.anchor_shift_us,
            "kernel_rx_used": self.kernel_rx_used,
            "syncs_sampled_late": self.syncs_sampled_late,
            "kernel_rx_shift_us": (self.kernel_rx_shift.us()
                                   if len(self.kernel_rx_shift) else None),
            "syncs_answered": n.syncs,
            "syncs_ignored": self.syncs_ignored,
            "commands_taken": n.commands,
            "dropped": n.dropped,
            **n.counters(),
            "frames_sent": self.frames_sent,
            "silenced": self.silenced,
            "send_errors": self.send_errors,
            "recv_errors": self.recv_errors,
            "answer_us": self.answer_time.us(),
            "sample_lag_us": self.sample_lag.us(),
            "drives": drives,
            **({"body": dict(zip(("x", "z", "pitch"), body, strict=True))}
               if body is not None else {}),
            **({"climb": climb} if climb is not None else {}),
            "bus": getattr(self.bus, "channel_info", type(self.bus).__name__),
        }
