"""The drive/plant seam: one Plant behind all drives, stepped once per dt with every torque.

* :class:`IndependentWheels` is bit for bit the single-wheel plant stepped alone;
* a fake coupled plant (two wheels on one shared rotating mass) behind two drives through the
  emulator node: one ``plant.step`` per ``dt`` carrying both torques; HOLD on it;
* the watchdog at plant-step resolution;
* the lockstep runner on a plant with a body (body columns) and its ``until`` stop;
* the sim-side emulator configuration (one source of defaults, plant registry);
* the firmware owns no plant parameter.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import can
import pytest
from click.testing import CliRunner
from stickslip_fw.config import ConfigError, config_from_dict, load_config
from stickslip_fw.core.params import PIDParams
from stickslip_fw.node import WheelSetup
from stickslip_fw.runtime.trace import BODY_COLUMNS, SIM_COLUMNS
from stickslip_fw.wire.frames import MODE_HOLD, MODE_TORQUE, CanAdapter, Command, Sync
from stickslip_sim import config as simcfg
from stickslip_sim.config import (
    EmulatorConfig,
    PlantUnavailableError,
    build_drives,
    build_plant,
    emulator_config,
    emulator_config_of,
    own_step,
    register_plant,
)
from stickslip_sim.drives.model import DriveBank, DriveMode, DriveModel, DriveParams
from stickslip_sim.drives.native import DriveEmulatorNode
from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario, run_wheel
from stickslip_sim.plants.base import IndependentWheels, Plant, WheelTruth
from stickslip_sim.plants.friction import FrictionParams
from stickslip_sim.plants.wheel import NormalForce, QuarterVehicle, WheelParams, WheelPlant
from stickslip_sim.stairs.contact import PLANT_DT as STAIRS_DT

A = CanAdapter()
ROOT = Path(__file__).resolve().parents[1]


class SharedMass:
    """Fake coupled plant: every wheel drives one rotating mass (all wheels share its angle).

    ``J dw/dt = sum(tau) - load - B w`` (semi-implicit Euler). Records the torques of every
    step. With ``radius`` > 0 it is a "robot" whose body travels ``x = radius * theta``.
    """

    def __init__(self, nodes: tuple[int, ...] = (1, 2), inertia: float = 0.06,
                 damping: float = 0.0, load: float = 0.0, dt: float = 1e-3, omega: float = 0.0,
                 radius: float = 0.0) -> None:
        self.nodes = nodes
        self.dt = dt
        self.J, self.B, self.load, self.radius = inertia, damping, load, radius
        self._t = 0.0
        self.th = 0.0
        self.w = omega
        self.work = dict.fromkeys(nodes, 0.0)
        self.calls: list[dict[int, float]] = []

    @property
    def t(self) -> float:
        return self._t

    def theta(self, node: int) -> float:
        return self.th

    def omega(self, node: int) -> float:
        return self.w

    def step(self, torques: Mapping[int, float]) -> None:
        self.calls.append(dict(torques))
        total = sum(torques.get(n, 0.0) for n in self.nodes)
        w0 = self.w
        self.w += self.dt * (total - self.load - self.B * self.w) / self.J
        self.th += self.dt * self.w
        for n in self.nodes:
            self.work[n] += torques.get(n, 0.0) * 0.5 * (w0 + self.w) * self.dt
        self._t += self.dt

    def truth(self, node: int) -> WheelTruth:
        return WheelTruth(0.0, 0.0, 100.0, 70.0, 50.0, 0.0, 0.0, self.work[node],
                          self.radius * self.th, 0.06 * self.th)

    def body(self) -> tuple[float, float, float] | None:
        return (self.radius * self.th, 0.1, 0.0) if self.radius else None


def msg_sync(counter: int) -> can.Message:
    return A.to_message(Sync(counter))


def msg_cmd(node: int, torque: float, mode: int = MODE_TORQUE, enable: bool = True) -> can.Message:
    return A.to_message(Command(node, torque, enable, mode, 0))


def tick(emu: DriveEmulatorNode, k: int, cmds: Mapping[int, tuple[float, int]],
         period: float = 0.01) -> list[can.Message]:
    """One controller tick on the emulator node: SYNC, commands, then one period of plant."""
    t = k * period
    fb = emu.handle(msg_sync(k & 0xFF), t)
    for n, (tau, mode) in cmds.items():
        emu.handle(msg_cmd(n, tau, mode), t)
    emu.advance_to((k + 1) * period)
    return fb


# --------------------------------------------------------------------------- protocol


def test_both_plants_satisfy_the_protocol() -> None:
    assert isinstance(IndependentWheels(WheelPlant(), (1, 2)), Plant)
    assert isinstance(SharedMass(), Plant)
    assert IndependentWheels(WheelPlant(), (1,)).body() is None


def test_independent_wheels_equal_stepping_each_wheel_alone_bit_for_bit() -> None:
    """Six wheels, six torque histories: every state equals the lone WheelPlant's, exactly."""
    plant = WheelPlant(WheelParams(), FrictionParams(), NormalForce(), QuarterVehicle())
    nodes = (1, 2, 3, 4, 5, 6)
    starts = {n: plant.initial_state(omega=0.5 * n - 1.0, theta=0.1 * n) for n in nodes}
    wheels = IndependentWheels(plant, nodes, 1e-3, states=starts)
    alone = dict(starts)

    def tau(n: int, k: int) -> float:
        return (n - 3.5) * 2.0 * math.sin(0.013 * k * n) + (k % 50) * 0.05

    for k in range(1500):
        torques = {n: tau(n, k) for n in nodes}
        wheels.step(torques)
        for n in nodes:
            # the old per-drive stepping: a step of dt, either API
            a = plant.step(alone[n], torques[n], 1e-3)
            assert a == plant.advance(alone[n], torques[n], 1e-3, 1e-3)
            alone[n] = a
    for n in nodes:
        assert wheels.state(n) == alone[n]
        tr = wheels.truth(n)
        s = alone[n]
        assert (tr.slip_velocity, tr.traction, tr.normal_force, tr.mu_s_n, tr.mu_k_n) == (
            s.slip_velocity, s.traction, s.normal_force, s.mu_s_n, s.mu_k_n)
        assert (tr.slip_distance, tr.contact_work, tr.work_in, tr.x) == (
            s.slip_distance, s.contact_loss, s.work_in, s.x)
        assert tr.arc == plant.params.r * s.theta
    assert wheels.t == alone[1].t


def test_two_wheels_in_one_lockstep_run_are_bit_for_bit_two_lone_runs() -> None:
    scn = WheelScenario(duration=1.5)
    setups = [WheelSetup(2, "traction"), WheelSetup(3, "velocity")]
    both = LockstepRunner(setups, scn.wheels((2, 3)), DriveParams()).run(scn.duration)
    for s in setups:
        lone = run_wheel(s.kind, scn, node=s.node)  # type: ignore[arg-type]
        assert [r for r in both.rows if r[1] == s.node] == lone.rows
        assert both.metrics[s.node] == lone.metrics[s.node]


def test_independent_wheels_validation() -> None:
    with pytest.raises(ValueError, match=r"^nodes:"):
        IndependentWheels(WheelPlant(), (1, 1))
    with pytest.raises(ValueError, match=r"^dt:"):
        IndependentWheels(WheelPlant(), (1,), dt=0.0)
    with pytest.raises(ValueError, match=r"^states:"):
        IndependentWheels(WheelPlant(), (1,), states={2: WheelPlant().initial_state()})
    with pytest.raises(ValueError, match="no wheel in the plant"):
        DriveBank(IndependentWheels(WheelPlant(), (1,)), {2: DriveModel()})


# --------------------------------------------------------------------------- coupled plant


def test_coupled_plant_is_stepped_once_per_dt_with_both_torques() -> None:
    plant = SharedMass()
    emu = DriveEmulatorNode(plant, {1: DriveModel(), 2: DriveModel()})
    fb = tick(emu, 0, {1: (3.0, MODE_TORQUE), 2: (-1.0, MODE_TORQUE)})
    assert len(fb) == 2  # one feedback frame per drive
    # the commands act from the next SYNC on: this tick both drives were disabled (HOLD at
    # rest: 0 Nm), ten steps
    assert plant.calls == [{1: 0.0, 2: 0.0}] * 10
    plant.calls.clear()
    tick(emu, 1, {1: (3.0, MODE_TORQUE), 2: (-1.0, MODE_TORQUE)})
    assert plant.calls == [{1: 3.0, 2: -1.0}] * 10  # once per dt, both torques together
    assert plant.t == pytest.approx(0.02)
    # the shared mass saw the sum: J dw = (3 - 1) Nm * 10 ms
    assert plant.w == pytest.approx(2.0 * 0.01 / 0.06, rel=1e-12)
    # both encoders read the one angle
    fb = emu.handle(msg_sync(2), 0.02)
    c1, c2 = (A.from_message(m).count for m in fb)
    assert c1 == c2 == math.floor(plant.th * 160_000 / (2 * math.pi))


def test_hold_on_a_coupled_plant_stops_and_holds_the_shared_mass() -> None:
    # spinning at 8 rad/s against a 1.5 Nm load: both drives commanded HOLD brake, latch the
    # same angle and share the holding torque
    plant = SharedMass(load=1.5, omega=8.0, damping=0.01)
    drives = {1: DriveModel(), 2: DriveModel()}
    emu = DriveEmulatorNode(plant, drives)
    thetas = []
    for k in range(300):
        tick(emu, k, {1: (0.0, MODE_HOLD), 2: (0.0, MODE_HOLD)})
        thetas.append(plant.th)
    assert all(d.applied.mode is DriveMode.HOLD and not d.timed_out for d in drives.values())
    assert abs(plant.w) < 1e-6
    assert max(thetas) - thetas[-1] < 0.05  # stopped, not driven back to where it began
    assert thetas[-1] > 0.05  # it braked over a distance
    last = plant.calls[-1]
    assert last[1] == pytest.approx(last[2])  # both latched the same angle
    assert last[1] + last[2] == pytest.approx(1.5, rel=1e-6)  # together they hold the load


def test_watchdog_engages_at_the_first_plant_step_at_or_after_the_deadline() -> None:
    """Resolution: one plant step (the step grid is fixed at dt)."""
    for timeout, first_hold_step in ((0.035, 35), (0.0355, 36)):
        plant = SharedMass(nodes=(1,))
        drive = DriveModel(DriveParams(command_timeout=timeout))
        bank = DriveBank(plant, {1: drive})
        bank.command(1, 1.0, True, MODE_TORQUE)  # t = 0: the last valid command
        bank.sync()  # applied from now on
        engaged = []
        for _ in range(50):
            bank.step()
            engaged.append(drive.timed_out)
        assert engaged.index(True) == first_hold_step, timeout
        assert all(engaged[first_hold_step:])
        torques = [c[1] for c in plant.calls]
        assert torques[:first_hold_step] == [1.0] * first_hold_step
        assert torques[first_hold_step] < 0.0  # HOLD brakes the spinning mass


def test_a_plant_wheel_without_a_drive_gets_zero_torque() -> None:
    plant = SharedMass(nodes=(1, 2))
    bank = DriveBank(plant, {1: DriveModel()})
    bank.step(3)
    assert plant.calls == [{1: 0.0}] * 3


# --------------------------------------------------------------------------- runner


def robot_runner() -> LockstepRunner:
    pid = PIDParams(v_ref=0.06, radius=0.06)
    setups = [WheelSetup(n, "velocity", pid=pid) for n in (1, 2)]
    return LockstepRunner(setups, SharedMass(damping=0.05, load=0.3, radius=0.06), DriveParams())


def test_runner_ends_on_a_finish_line_and_adds_the_body_columns() -> None:
    runner = robot_runner()
    res = runner.run(10.0, until=lambda r: r.plant.body()[0] >= 0.03)  # type: ignore[index]
    assert res.stop_reason == "until"
    assert 50 < res.ticks < 1000  # ~0.5 s at 60 mm/s, not the 10 s maximum
    assert runner.plant.body()[0] >= 0.03  # type: ignore[index]
    assert res.columns == SIM_COLUMNS + BODY_COLUMNS
    assert all(len(r) == len(res.columns) for r in res.rows)
    assert {r[1] for r in res.rows} == {1, 2}
    xs = [r[res.columns.index("body_x")] for r in res.rows if r[1] == 1]
    assert xs[0] == 0.0 and xs[-1] > 0.02  # rows carry the body pose at each SYNC
    assert res.metrics[1].distance == pytest.approx(runner.plant.body()[0])  # type: ignore[index]


def test_runner_until_never_true_runs_the_duration_and_needs_a_bound(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    res = robot_runner().run(0.2, until=lambda r: False)
    assert res.stop_reason == "duration" and res.ticks == 20
    res = run_wheel("traction", WheelScenario(duration=0.3))
    assert res.stop_reason == "duration" and res.columns == SIM_COLUMNS
    with pytest.raises(ValueError, match="duration"):
        robot_runner().run()
    import stickslip_sim.harness.lockstep as ls

    monkeypatch.setattr(ls, "DEFAULT_MAX_DURATION", 0.05)
    assert robot_runner().run(until=lambda r: False).ticks == 5


# --------------------------------------------------------------------------- configuration


def test_one_source_of_defaults() -> None:
    e = EmulatorConfig()
    assert emulator_config({}) == e
    assert e.vehicle == QuarterVehicle() == WheelScenario().vehicle
    assert (e.vehicle.mass, e.vehicle.f_load, e.vehicle.c_load) == (5.5, 20.0, 400.0)
    assert e.wheel == WheelParams() == WheelScenario().wheel
    assert e.friction == FrictionParams() and e.normal == NormalForce()
    assert e.drive == DriveParams() and e.plant_dt is None  # unset: each plant's own step
    assert e.step(1.0) == 1.0 and own_step("wheel") == WheelScenario().plant_dt
    assert (e.plant, e.body, e.heartbeat_period) == ("wheel", "blocked", 0.1)


def test_flat_keys_map_onto_the_parameter_classes() -> None:
    e = emulator_config({"J": 0.02, "N_amplitude": 10.0, "N_freq": 0.5, "f_load": 15.0,
                         "timeout_action": "freewheel", "command_timeout": 0.08, "v_k": 0.03})
    assert e.wheel.J == 0.02 and e.normal.amplitude == 10.0 and e.normal.f == 0.5
    assert e.vehicle.f_load == 15.0 and e.vehicle.c_load == QuarterVehicle().c_load
    assert e.drive.timeout_action is DriveMode.FREEWHEEL and e.drive.command_timeout == 0.08
    assert e.friction.v_k == 0.03 and e.friction.mu_s == FrictionParams().mu_s


def test_emulator_errors_name_the_file_and_key(tmp_path: Path) -> None:
    p = tmp_path / "robot.toml"
    p.write_text("[emulator]\nmu_s = -1\n")
    with pytest.raises(ConfigError) as ei:
        emulator_config_of(load_config(p))
    assert str(ei.value) == f"{p.resolve()}: [emulator] mu_s: must be in [0, 5], got -1"
    with pytest.raises(ConfigError, match=r"^<config>: \[emulator\] plant_dt: must be <= the loop"):
        emulator_config_of(config_from_dict({"emulator": {"plant_dt": 0.02}}))


def test_stairs_kind_builds_the_robot_behind_six_drives() -> None:
    """``plant = "stairs"`` builds the coupled robot plant for the six drive nodes."""
    e = emulator_config({"plant": "stairs"})
    plant = build_plant(e)
    assert plant.nodes == (1, 2, 3, 4, 5, 6)
    assert plant.body() is not None and plant.dt == STAIRS_DT  # its own converged step
    drives = build_drives(e)
    for _ in range(20):  # one plant step for all wheels, torques from every drive
        plant.step({n: d.torque(plant.t, plant.theta(n), plant.omega(n))
                    for n, d in drives.items()})
    assert plant.t == pytest.approx(20 * STAIRS_DT)


def test_the_stairs_plant_owns_its_step_and_an_explicit_plant_dt_wins() -> None:
    """The shipped config leaves plant_dt unset: the stairs plant runs at the contact's
    converged step (0.5 ms), the wheel plant at Table 2's 1 ms; a plant_dt set wins."""
    shipped = emulator_config_of(load_config(ROOT / "config" / "robot.toml"))
    assert shipped.plant_dt is None
    assert build_plant(replace(shipped, plant="stairs")).dt == STAIRS_DT == 5e-4
    assert build_plant(shipped).dt == WheelScenario().plant_dt == 1e-3
    e = emulator_config({"plant": "stairs", "plant_dt": 0.001})
    assert build_plant(e).dt == 0.001


def test_emulate_reports_its_plant_step(tmp_path: Path) -> None:
    from click.testing import CliRunner
    from stickslip_cli.main import cli

    for toml, dt, source, note in (
            ("", 5e-4, "the stairs plant's own", ""),
            ("[emulator]\nplant_dt = 0.001\n", 1e-3, "[emulator] plant_dt",
             "emulate: plant 'stairs' steps at 1 ms, set by [emulator] plant_dt (its own "
             "step: 0.5 ms)\n")):
        c = tmp_path / f"c{dt}.toml"
        c.write_text(toml)
        r = CliRunner().invoke(cli, ["emulate", "--plant", "stairs", "--config", str(c),
                                     "-i", "virtual", "-c", f"plant-dt-{dt}",
                                     "--duration", "0.05"])
        assert r.exit_code == 0, r.output
        assert r.stderr == note
        d = json.loads(r.stdout)
        assert (d["plant_dt_s"], d["plant_dt_from"]) == (dt, source)


def test_cli_emulate_unknown_plant_is_one_clear_line() -> None:
    from stickslip_cli.main import cli

    r = CliRunner().invoke(cli, ["emulate", "--plant", "robot", "--interface", "virtual",
                                 "--duration", "0.1"])
    assert r.exit_code == 2
    assert "robot" in r.output and "Traceback" not in r.output


def test_plants_are_built_by_name_from_the_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(simcfg, "_REGISTRY", dict(simcfg._REGISTRY))
    register_plant("shared", lambda cfg, nodes: SharedMass(nodes=nodes, dt=cfg.plant_dt))
    e = EmulatorConfig(plant="shared", plant_dt=5e-4)
    p = build_plant(e, (1, 2, 3))
    assert isinstance(p, SharedMass) and p.nodes == (1, 2, 3) and p.dt == 5e-4
    assert isinstance(build_plant(EmulatorConfig(), (4,)), IndependentWheels)
    with pytest.raises(PlantUnavailableError, match="unknown"):
        build_plant(EmulatorConfig(plant="nope"))


# --------------------------------------------------------------------------- firmware


PLANT_WORDS = re.compile(
    r"\bmu_s\b|\bmu_k\b|\bv_s\b|\bv_k\b|\bf_load\b|\bc_load\b|\bN_amplitude\b|\bN_freq\b"
    r"|\bplant_dt\b|EmulatorConfig|QuarterVehicle|WheelPlant|stickslip_sim"
)


def test_the_firmware_owns_no_plant_parameter() -> None:
    hits = []
    for f in sorted((ROOT / "firmware").rglob("*.py")):
        for i, line in enumerate(f.read_text().splitlines(), 1):
            if PLANT_WORDS.search(line):
                hits.append(f"{f.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not hits, "\n".join(hits)
    from stickslip_fw import config

    assert not hasattr(config, "EmulatorConfig")


def test_importing_the_firmware_does_not_import_the_simulator() -> None:
    code = ("import sys, stickslip_fw.runtime.daemon, stickslip_fw.config, "
            "stickslip_fw.runtime.trace; "
            "print(sorted(m for m in sys.modules if m.startswith('stickslip_sim')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


class ProtocolOnly:
    """An IndependentWheels seen through the bare Plant protocol (no ``step_held``)."""

    def __init__(self, inner: IndependentWheels) -> None:
        self.inner = inner
        self.nodes = inner.nodes
        self.dt = inner.dt

    @property
    def t(self) -> float:
        return self.inner.t

    def theta(self, node: int) -> float:
        return self.inner.theta(node)

    def omega(self, node: int) -> float:
        return self.inner.omega(node)

    def step(self, torques: Mapping[int, float]) -> None:
        self.inner.step(torques)

    def truth(self, node: int) -> WheelTruth:
        return self.inner.truth(node)

    def body(self) -> None:
        return None


def test_the_held_torque_fast_path_is_bit_for_bit_stepping_one_by_one() -> None:
    plant = WheelPlant(body=QuarterVehicle())
    runs = []
    for fast in (True, False):
        wheels = IndependentWheels(plant, (1, 2, 3), dt=1e-3)
        p: Plant = wheels if fast else ProtocolOnly(wheels)
        drives = {n: DriveModel(DriveParams(command_timeout=0.0355)) for n in (1, 2, 3)}
        emu = DriveEmulatorNode(p, drives)
        fbs = []
        for k in range(120):
            cmds: dict[int, tuple[float, int]] = {}
            if k < 30 or 60 <= k < 90:
                cmds[1] = (12.0, MODE_TORQUE)  # clamped at 10 Nm; silent 30..59: timeout hold
            cmds[2] = (3.0 if k < 50 else 0.0, MODE_TORQUE if k < 50 else 2)  # then freewheel
            if k % 7:
                cmds[3] = (-4.0, MODE_TORQUE if k < 100 else MODE_HOLD)  # every 7th missing
            if k == 70:
                drives[2].inject_fault()
            fbs.append([A.from_message(m) for m in tick(emu, k, cmds)])
        runs.append((fbs, [wheels.state(n) for n in (1, 2, 3)], wheels.t,
                     [(d.timed_out, d.status(), d.last_torque) for d in drives.values()]))
    assert runs[0] == runs[1]
    fbs = runs[0][0]
    assert any(f.status & 4 for f in fbs[45])  # drive 1 did time out (hold) in its silence


def test_wheel_plant_steps_are_bit_for_bit_single_steps() -> None:
    plant = WheelPlant()
    a = b = plant.initial_state(omega=1.0)
    for tau, n in ((2.0, 10), (7.5, 3), (-1.0, 25)):
        a = plant.steps(a, tau, n, 1e-3)
        for _ in range(n):
            b = plant.step(b, tau, 1e-3)
        assert a == b
    assert plant.steps(a, 1.0, 0) is a
    with pytest.raises(ValueError, match=r"^n:"):
        plant.steps(a, 1.0, -1)
