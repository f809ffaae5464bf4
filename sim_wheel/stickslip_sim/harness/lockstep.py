"""Lockstep runner: firmware controller + drive emulation + plant on a simulated clock.

Nothing sleeps. Each 10 ms tick does exactly what the real-time system does,
with frames still encoded and decoded through the DBC on an in-process
python-can bus (:mod:`stickslip_sim.harness.lockstep_bus`):

1. the controller node sends SYNC (sim time t_k);
2. the emulator samples every drive at SYNC (applying the command it received
   during the previous tick: one-tick synchronous delay) and answers feedback;
3. the controller decodes the feedback, steps its controllers, sends torque
   commands, telemetry and status;
4. the emulator takes the commands as pending; the plant advances one period
   (period / dt plant steps; per step every drive gives its torque, then the one
   plant steps all wheels together).

**The core-only path** (``LockstepRunner(..., frames=False)``, native drives only) runs the
same tick without building a frame: the same node (:meth:`ControllerNode.begin_tick`,
:meth:`~ControllerNode.take_feedback`, :meth:`~ControllerNode.compute_tick`: the code
``start_tick`` / ``handle`` / ``finish_tick`` run, less the encoding) and the same drive
models (:meth:`DriveEmulatorNode.sync_values`, :meth:`~DriveEmulatorNode.take_command`),
the torque command quantised as its DRIVE_COMMAND frame carries it (the codec's
:meth:`~stickslip_fw.wire.codec.FrameCodec.quantiser`: 1 mNm) and the feedback as its
frame carries it (every field an integer that fits its signal: unchanged). What it leaves
out changes nothing the node or the plant computes: the drives' heartbeats (the native
profile ignores them), the telemetry, status and rejects frames (reports only). So its
trace rows and figures are those of the frames path to the last bit (``tests/
test_lockstep_core.py``); it is the batch climbs' path (:mod:`stickslip_sim.stairs.compare`),
the frames path stays the default for single runs and the reference.

The trace row of tick k pairs the controller's view with the plant truth at
the SYNC sample t_k (``plant.truth(node)``), plus the body pose
(``body_x, body_z, body_pitch``) when the plant has a body. A run ends after a
duration or on a condition (``run(until=...)``, e.g. a finish line).
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from stickslip_fw.config import DrivesConfig
from stickslip_fw.core.params import DEFAULT_PERIOD, PIDParams, TractionParams, Variant
from stickslip_fw.node import ControllerNode, WheelSetup
from stickslip_fw.profiles.base import BootReport
from stickslip_fw.profiles.registry import DEFAULT_PROFILE
from stickslip_fw.runtime.scheduler import control_ticks
from stickslip_fw.runtime.trace import BODY_COLUMNS, ESTIMATE_COLUMNS, SIM_COLUMNS
from stickslip_fw.wire.frames import CanAdapter, Feedback

from stickslip_sim.drives.canopen_loopback import SyncLoopbackBus
from stickslip_sim.drives.model import DriveModel, DriveParams
from stickslip_sim.drives.protocol import CoreDriveNode, DriveNode, drive_protocol
from stickslip_sim.harness.lockstep_bus import LockstepChannel
from stickslip_sim.plants.base import PLANT_DT, IndependentWheels, Plant
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.plants.wheel import (
    BlockedWheel,
    NormalForce,
    QuarterVehicle,
    WheelParams,
    WheelPlant,
)

BodyKind = Literal["blocked", "vehicle"]
DEFAULT_MAX_DURATION = 600.0  # [s] longest run when it ends on a condition (``until``)
#: how a lockstep run connects controller and drives: "frames" (every frame encoded and
#: decoded through the DBC on an in-process bus: the reference) or "core" (no frames: the
#: same node and drive models, the same quantisation; identical results, faster)
LockstepPath = Literal["frames", "core"]
LOCKSTEP_PATHS: tuple[LockstepPath, ...] = ("frames", "core")


class SimClock:
    """Simulated time [s], advanced in integer ticks so it never drifts."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.tick = 0

    def __call__(self) -> float:
        return self.tick * self.period


@dataclass(frozen=True)
class WheelScenario:
    """The single-wheel plant of Sect. 4.1 and how long to run it (sim-side defaults)."""

    wheel: WheelParams = field(default_factory=WheelParams)
    friction: FrictionParams = field(default_factory=FrictionParams)
    normal: NormalForce = field(default_factory=NormalForce)
    body: BodyKind = "blocked"  # "blocked": eq. 1 alone (slip speed = r w); "vehicle": quarter car
    vehicle: QuarterVehicle = field(default_factory=QuarterVehicle)
    duration: float = 20.0  # [s]
    period: float = DEFAULT_PERIOD  # [s] controller tick
    plant_dt: float = PLANT_DT  # [s] dynamics step (Table 2)

    def plant(self) -> WheelPlant:
        """The single-wheel model."""
        body = BlockedWheel() if self.body == "blocked" else self.vehicle
        return WheelPlant(self.wheel, self.friction, self.normal, body)

    def wheels(self, nodes: Sequence[int]) -> IndependentWheels:
        """The plant behind the drives ``nodes``: one independent wheel each."""
        return IndependentWheels(self.plant(), nodes, self.plant_dt)


@dataclass
class WheelMetrics:
    """Figures of merit of one wheel over a run (plant truth)."""

    slip_distance: float  # [m] integral |v_slip| dt
    contact_work: float  # [J] dissipated at the contact, integral T v_slip dt
    work_in: float  # [J] drive work, integral tau w dt
    distance: float  # [m] body travel (0 for a blocked wheel)
    wheel_arc: float  # [m] r * theta
    time_in_band: float  # [s] ticks with mu_k N <= T <= mu_s N, times the period
    band_fraction: float  # time_in_band / duration
    mean_traction: float  # [N]
    mean_mu_s_n: float  # [N]

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


@dataclass
class LockstepResult:
    rows: list[tuple[object, ...]]
    columns: tuple[str, ...]
    metrics: dict[int, WheelMetrics]
    ticks: int
    frames: int
    dropped: int
    stop_reason: str = "duration"  # "duration" or "until" (the stop condition held)


class LockstepRunner:
    """Run a ControllerNode against drives in front of one :class:`Plant`, in lockstep.

    ``drives``: the DriveModels per node, or the DriveParams to build one per setup node
    (default ``DriveParams()``). Every drive node needs a wheel in ``plant``. The plant is
    ``self.plant`` (read it during or after a run); the drive side is ``self.emu``.
    """

    def __init__(
        self,
        setups: Sequence[WheelSetup],
        plant: Plant,
        drives: Mapping[int, DriveModel] | DriveParams | None = None,
        period: float = DEFAULT_PERIOD,
        adapter: CanAdapter | None = None,
        profile: str = DEFAULT_PROFILE,
        drives_cfg: DrivesConfig | None = None,
        sample_offset: Callable[[int], float] | None = None,
        frames: bool = True,
    ) -> None:
        """``sample_offset(k)`` [s] >= 0: how late the drives sample the plant at tick
        ``k``'s SYNC (SYNC jitter; on the plant's step grid; None: on time)."""
        self._offset = sample_offset
        cfg = drives_cfg if drives_cfg is not None else DrivesConfig(profile=profile)
        cpr = cfg.counts_per_rev  # [counts/rev] the one definition, for both ends
        if drives is None:
            drives = DriveParams(counts_per_rev=cpr)
        if isinstance(drives, DriveParams):
            params = drives
            drives = {s.node: DriveModel(params, plant.t) for s in setups}
        for n, d in drives.items():
            if d.params.counts_per_rev != cpr:
                raise ValueError(f"drive {n}: counts_per_rev {d.params.counts_per_rev} differs "
                                 f"from the config's {cpr} (encoder_lines x quadrature x "
                                 "gear_ratio)")
        self.clock = SimClock(period)
        self.channel = LockstepChannel(self.clock)
        self.ctrl_bus = self.channel.bus()
        self.drive_bus = self.channel.bus()
        self.profile = profile
        proto = drive_protocol(profile)
        self.adapter, prof = proto.master(cfg, period, adapter)
        self.node = ControllerNode(setups, self.adapter, period, cpr, profile=prof)
        #: True: frames through the DBC on the in-process bus; False: the core-only path
        self.frames = frames
        self._quantise: dict[int, Callable[[float], float]] = {}
        self.emu: DriveNode
        if frames:
            self.emu = proto.drive_node(plant, drives, drives_cfg=cfg, adapter=self.adapter)
        else:  # the same drive end, driven without frames (ValueError if it cannot be)
            self._core_emu = proto.core_drive_node(plant, drives, drives_cfg=cfg,
                                                   adapter=self.adapter)
            self.emu = self._core_emu
            self._quantise = {n: proto.command_quantiser(self.adapter, n)
                              for n in self.node.wheels}
        self.boot_report: BootReport | None = None
        self._boot()
        self.plant = plant
        self.drives = self.emu.drives
        self.period = period
        self.has_body = plant.body() is not None
        #: a selfcal traction wheel: its friction estimates in the trace (else unchanged)
        self.estimates = any(s.kind == "traction" and s.traction.variant is Variant.SELFCAL
                             for s in setups)
        cols = SIM_COLUMNS + ESTIMATE_COLUMNS if self.estimates else SIM_COLUMNS
        self.columns = cols + BODY_COLUMNS if self.has_body else cols
        self.rows: list[tuple[object, ...]] = []
        self._band = dict.fromkeys(self.drives, 0)
        self._sum_t = dict.fromkeys(self.drives, 0.0)
        self._sum_mus = dict.fromkeys(self.drives, 0.0)
        #: the trace's truth columns of a node (the plant's own tuple if it has one)
        self._truth: Callable[[int], tuple[float, ...]] = getattr(
            plant, "trace_truth", self._plant_truth)

    def _boot(self) -> None:
        """Power the drives on and boot them (the profile's boot: CiA 402 NMT and SDO; none
        for native) over a synchronous loopback (the canopen master's blocking SDO client
        finds each answer queued)."""
        emu = self.emu
        t = self.clock()
        emu.power_on(t)
        bus = SyncLoopbackBus(emu, self.clock)
        try:
            self.boot_report = self.node.profile.boot(
                bus, tuple(self.node.wheels), clock=time.monotonic, sleep=time.sleep)
        finally:
            bus.shutdown()
        self.boot_frames = len(bus.seen)

    def tick(self) -> None:
        """One controller period (through frames, or the core-only path: ``frames``)."""
        if self.frames:
            self._tick_frames()
        else:
            self._tick_core()

    def _tick_frames(self) -> None:
        t = self.clock()
        off = self._offset
        te = t if off is None else t + off(self.clock.tick)  # when the drives sample
        node, emu, cb, db = self.node, self.emu, self.ctrl_bus, self.drive_bus
        cb.send(node.start_tick(t))
        for m in db.drain():
            for r in emu.handle(m, te):
                db.send(r)
        for r in emu.heartbeats(te):
            db.send(r)
        for m in cb.drain():
            for r in node.handle(m):
                cb.send(r)
        for m in node.finish_tick(t):
            cb.send(m)
        for m in db.drain():
            for r in emu.handle(m, te):  # (SDO answers: the node takes them next tick)
                db.send(r)
        self._record(t)
        self.clock.tick += 1
        emu.advance_to(self.clock() if off is None else self.clock() + off(self.clock.tick))

    _core_emu: CoreDriveNode

    def _tick_core(self) -> None:
        """:meth:`_tick_frames` without the frames: SYNC, every drive's answer, the node's
        commands (quantised as their frames carry them), the plant's period."""
        t = self.clock()
        off = self._offset
        te = t if off is None else t + off(self.clock.tick)  # when the drives sample
        node, emu = self.node, self._core_emu
        counter = node.begin_tick()
        wheels = node.wheels
        take = node.take_feedback
        for n, (count, ts, status) in emu.sync_values(te).items():
            if n in wheels:
                take(Feedback(n, count, ts, status, counter), t)  # (its frame's stamp: t)
        q = self._quantise
        now = self.plant.t  # the commands are received now, as their frames are
        for w, torque, mode in node.compute_tick(t):
            n = w.setup.node
            emu.take_command(n, q[n](torque), True, mode, now)
        self._record(t)
        self.clock.tick += 1
        emu.advance_to(self.clock() if off is None else self.clock() + off(self.clock.tick))

    def _record(self, t: float) -> None:
        """This tick's trace rows (the node's records with the plant truth at SYNC)."""
        rows = self.rows
        plant = self.plant
        pose = plant.body() if self.has_body else None
        body: tuple[float, ...] = () if pose is None else pose
        truth = self._truth
        est = self.estimates
        band, sum_t, sum_mus = self._band, self._sum_t, self._sum_mus
        for rec in self.node.records():
            n = rec.node
            tr = truth(n)
            extra = (rec.friction_s, rec.friction_k) if est else ()
            rows.append((t, n, rec.omega, rec.alpha_hat, rec.state, rec.torque, *tr, *extra,
                         *body))
            traction, mu_s_n = tr[1], tr[3]
            if tr[4] <= traction <= mu_s_n:
                band[n] += 1
            sum_t[n] += traction
            sum_mus[n] += mu_s_n

    def _plant_truth(self, node: int) -> tuple[float, float, float, float, float, float, float]:
        """The trace's truth columns from :meth:`Plant.truth` (plants without
        ``trace_truth``)."""
        s = self.plant.truth(node)
        return (s.slip_velocity, s.traction, s.normal_force, s.mu_s_n, s.mu_k_n,
                s.slip_distance, s.contact_work)

    def run(
        self,
        duration: float | None = None,
        until: Callable[[LockstepRunner], bool] | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> LockstepResult:
        """Run ticks until ``until(self)`` holds (checked after each tick) or ``duration`` [s].

        With ``until`` the duration is the maximum (default ``DEFAULT_MAX_DURATION``);
        without it ``duration`` is required. ``progress(done, total)`` every 100 ticks.
        """
        if duration is None:
            if until is None:
                raise ValueError("run: give a duration, an until condition, or both")
            duration = DEFAULT_MAX_DURATION
        if not duration >= 0.0:
            raise ValueError(f"duration: must be >= 0 s, got {duration!r}")
        # the daemon's control ticks of this duration (the deadlines before its end)
        total = control_ticks(duration, round(self.period * 1e9))
        reason = "duration"
        # no cyclic garbage collection during the run (restored after): the trace's rows and
        # the tick's short-lived tuples made it scan ~5 % of a climb's time; a tick makes no
        # reference cycles worth collecting before the run ends
        collect = gc.isenabled()
        gc.disable()
        try:
            for k in range(total):
                self.tick()
                if progress is not None and (k % 100 == 99 or k == total - 1):
                    progress(k + 1, total)
                if until is not None and until(self):
                    reason = "until"
                    break
        except BaseException:
            self.close()  # the run ends here (an unstable plant, Ctrl-C): release the buses
            raise
        finally:
            if collect:
                gc.enable()
        return self.result(reason)

    def close(self) -> None:
        """Shut the in-process buses down (idempotent; :meth:`result` does it too)."""
        self.ctrl_bus.shutdown()
        self.drive_bus.shutdown()

    def result(self, stop_reason: str = "duration") -> LockstepResult:
        ticks = self.clock.tick
        metrics = {}
        for n in self.drives:
            s = self.plant.truth(n)
            band = self._band[n] * self.period
            dur = max(ticks * self.period, 1e-12)
            metrics[n] = WheelMetrics(
                slip_distance=s.slip_distance, contact_work=s.contact_work, work_in=s.work_in,
                distance=s.x, wheel_arc=s.arc, time_in_band=band,
                band_fraction=band / dur, mean_traction=self._sum_t[n] / max(ticks, 1),
                mean_mu_s_n=self._sum_mus[n] / max(ticks, 1),
            )
        self.close()
        return LockstepResult(self.rows, self.columns, metrics, ticks, self.channel.frames,
                              self.node.dropped, stop_reason)


def run_wheel(
    controller: Literal["traction", "velocity"] = "traction",
    scenario: WheelScenario | None = None,
    traction: TractionParams | None = None,
    pid: PIDParams | None = None,
    node: int = 2,
    progress: Callable[[int, int], None] | None = None,
    profile: str = DEFAULT_PROFILE,
    path: LockstepPath = "frames",
) -> LockstepResult:
    """Lockstep run of one wheel (drive ``node``) on the single-wheel plant; ``path`` as
    :func:`stickslip_sim.stairs.scenario.run_stairs`'s (``"core"``: no frames, same result)."""
    if path not in LOCKSTEP_PATHS:
        raise ValueError(f"path: must be one of {', '.join(LOCKSTEP_PATHS)}, got {path!r}")
    scn = scenario if scenario is not None else WheelScenario()
    setup = WheelSetup(
        node, controller,
        traction if traction is not None else TractionParams(period=scn.period),
        pid if pid is not None else PIDParams(period=scn.period, radius=scn.wheel.r),
    )
    runner = LockstepRunner([setup], scn.wheels((node,)), DriveParams(), scn.period,
                            profile=profile, frames=path == "frames")
    return runner.run(scn.duration, progress=progress)
