"""The drive-profile plug-in (issue 25 item 2): the tools use each profile through its hooks,
never its name; a wrong profile against a log or live drives is one line and a failure; one
CiA 402 enable sequence for the daemon's boot and ``drives jog``."""

from __future__ import annotations

import dataclasses
import json
import re
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from click.testing import CliRunner
from stickslip_cli.main import cli
from stickslip_fw.buslog.logio import iter_log
from stickslip_fw.config import DrivesConfig
from stickslip_fw.profiles.registry import DEFAULT_PROFILE, PROFILES, plugin, plugins
from stickslip_fw.wire import ds402, epos4
from stickslip_fw.wire.frames import MODE_TORQUE
from stickslip_sim.config import build_drives, build_plant, emulator_config
from stickslip_sim.drives.protocol import drive_protocol
from test_drives_cli import FAST, Slaves
from test_profile_tools import _record

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("plugin_logs")
    out = {name: d / f"{name}.blf" for name in PROFILES}
    for name, p in out.items():
        assert _record(p, name) > 0
    return out


# -- no caller asks a profile's name -----------------------------------------------------

def test_no_profile_name_outside_the_registry() -> None:
    """The must-show of issue 25: ``grep -rn '"cia402"' tools firmware/stickslip_fw/buslog
    firmware/stickslip_fw/runtime`` finds nothing; buslog and runtime name no profile at all
    (the registry, firmware/stickslip_fw/profiles/registry.py, is the one place)."""
    names = "|".join(map(re.escape, PROFILES))
    any_name = re.compile(rf"""["']({names})["']""")
    cia = re.compile(r"""["']cia402["']""")
    bad = []
    for folder, pat in (("tools", cia), ("firmware/stickslip_fw/buslog", any_name),
                        ("firmware/stickslip_fw/runtime", any_name)):
        for p in sorted((ROOT / folder).rglob("*.py")):
            for i, line in enumerate(p.read_text().splitlines(), 1):
                if pat.search(line):
                    bad.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()}")
    assert bad == []
    assert PROFILES[0] == DEFAULT_PROFILE and {p.name for p in plugins()} == set(PROFILES)


# -- each hook, for every profile ------------------------------------------------------------

@pytest.mark.parametrize("name", PROFILES)
def test_each_profile_is_told_by_its_own_signs_and_by_no_other_profiles(
        logs: dict[str, Path], name: str) -> None:
    frames = [m for m in iter_log(logs[name])
              if not (m.is_error_frame or m.is_remote_frame or m.is_extended_id)]
    for pl in plugins():
        signs = pl.signs()
        told = next((k for k, m in enumerate(frames) if signs.feed(m)), None)
        if pl.name == name:
            assert told is not None and told < 200, (pl.name, told)
        else:
            assert told is None, (pl.name, name, told)


@pytest.mark.parametrize("name", PROFILES)
def test_each_profile_decodes_its_own_commands_through_its_torque_scale(name: str) -> None:
    """make -> command_message -> command_reader is the command back [Nm at the wheel], at the
    resolution of the profile's torque scale; the SYNC's counter is the commands' (or none)."""
    pl = plugin(name)
    drives = DrivesConfig()
    ad, prof = pl.make(drives, 0.01)
    scale = pl.torque_scale(drives)
    pl.prepare_replay(prof, drives, scale)
    node = prof.nodes[0]
    # a feedback frame that says the drive takes commands (cia402: OPERATION ENABLED)
    prof.decode_feedback(node, drive_protocol(name).feedback_frame(ad, node, 1234, 5))
    read = pl.command_reader(ad, scale)
    step = scale.wheel_per_mille if scale is not None else 1e-3  # [Nm] DRIVE_COMMAND: 1 mNm
    for torque in (1.234, -0.5, 0.0):
        cmd = read(prof.command_message(node, torque, True, MODE_TORQUE, 7))
        assert cmd.node == node and cmd.enable and cmd.mode == MODE_TORQUE
        assert abs(cmd.torque - torque) <= step / 2 + 1e-9
        counter = pl.sync_counter(ad, prof.sync_message(7, 0.0))
        assert counter == cmd.counter  # both 7 (native) or both -1 (no counter: cia402)
    off = read(prof.command_message(node, 0.0, False, MODE_TORQUE, 8))
    assert not off.enable
    with pytest.raises(ValueError):
        pl.sync_counter(ad, can.Message(arbitration_id=prof.sync_id, data=b"\x01\x02",
                                        is_extended_id=False))


def test_the_adapter_hook_takes_a_dbc_only_when_it_carries_the_profile() -> None:
    carried = {pl.name: pl.adapter() for pl in plugins()}
    for pl in plugins():
        assert pl.adapter(carried[pl.name]) is carried[pl.name]
        for other, ad in carried.items():
            if other != pl.name:
                assert pl.adapter(ad) is not ad  # the other's DBC: its own shipped one


# -- a wrong profile against live drives -------------------------------------------------

class NativeDrives(Slaves):
    """The native drive emulator on a virtual channel (Slaves' feeder thread)."""

    def __init__(self, nodes: tuple[int, ...]) -> None:
        import uuid

        self.channel = f"test-native-{uuid.uuid4().hex[:8]}"
        self.nodes = nodes
        cfg = emulator_config({})
        self.emu = drive_protocol("native").drive_node(  # type: ignore[assignment]
            build_plant(cfg, nodes), build_drives(cfg, nodes), drives_cfg=DrivesConfig())
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.lock = threading.Lock()
        self.hooks: list[Callable[[can.Message], None]] = []
        self.cw_writes = {n: [] for n in nodes}
        self._wall0 = time.time()
        self._t_emu = 0.0
        self._stop = threading.Event()
        with self.lock:
            self._send(self.emu.power_on(0.0))
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()


def test_the_cia402_profile_against_native_drives_fails_naming_the_profile(
        tmp_path: Path) -> None:
    s = NativeDrives((1, 2, 3, 4, 5, 6))
    try:
        cfg = tmp_path / "robot.toml"
        cfg.write_text('[drives]\nprofile = "cia402"\nboot_timeout = 0.5\n')
        r = CliRunner().invoke(cli, ["run", "--config", str(cfg), "-i", "virtual", "-c",
                                     s.channel, "--no-rt", "--duration", "1"])
        assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
        assert r.exit_code == 1, r.output
        err = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
        assert err == ["Error: drive profile cia402: drive(s) 1, 2, 3, 4, 5, 6 beat heartbeats "
                       "but sent no boot-up after NMT reset communication (not CANopen "
                       "drives): wrong drive profile for these drives (native drives: "
                       "--profile native); no drive was enabled"], r.output
    finally:
        s.close()


@pytest.mark.parametrize("asked", PROFILES)
def test_monitor_of_another_profiles_bus_fails_in_one_line(logs: dict[str, Path],
                                                           asked: str) -> None:
    """Frames of the other profile on the bus (a recorded run played onto it) end the
    monitor with one line naming both profiles, exit 1."""
    other = next(n for n in PROFILES if n != asked)
    channel = f"plugin-mon-{asked}"
    frames = list(iter_log(logs[other]))
    bus = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()

    def play() -> None:
        while not stop.is_set():
            for m in frames[:400]:
                if stop.is_set():
                    return
                bus.send(can.Message(arbitration_id=m.arbitration_id, data=m.data,
                                     is_extended_id=m.is_extended_id))
                time.sleep(0.0005)

    t = threading.Thread(target=play, daemon=True)
    t.start()
    try:
        r = CliRunner().invoke(cli, ["monitor", "--profile", asked, "-i", "virtual", "-c",
                                     channel, "--once", "--duration", "5"])
    finally:
        stop.set()
        t.join(2)
        bus.shutdown()
    assert r.exit_code == 1, r.output
    err = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
    assert err == [f"Error: the bus: a {other} bus ({plugin(other).evidence}); --profile "
                   f"{asked} would misread it (use --profile {other} for these drives)"], \
        r.output


# -- one enable sequence ------------------------------------------------------------------

class _Drive:
    """A CiA 402 state machine (the firmware's table) behind a statusword and a controlword."""

    def __init__(self, state: ds402.State, stuck: bool = False) -> None:
        self.state, self.stuck, self.prev = state, stuck, 0
        self.written: list[int] = []

    def read(self) -> int:
        return ds402.statusword(self.state)

    def write(self, cw: int) -> None:
        self.written.append(cw)
        if not self.stuck:
            self.state = ds402.transition(self.state, cw, self.prev)
        self.prev = cw


def test_enable_operation_walks_shutdown_switch_on_enable_and_refuses_a_fault() -> None:
    d = _Drive(ds402.State.SWITCH_ON_DISABLED)
    assert epos4.enable_operation(d.read, d.write, timeout=0.1) is ds402.State.OPERATION_ENABLED
    assert d.written == [ds402.CW_SHUTDOWN, ds402.CW_SWITCH_ON, ds402.CW_ENABLE_OPERATION]
    f = _Drive(ds402.State.FAULT)
    with pytest.raises(epos4.EnableFaultError):
        epos4.enable_operation(f.read, f.write, timeout=0.1)
    assert f.written == []  # never a fault reset
    t = [0.0]

    def clock() -> float:
        return t[0]

    def sleep(dt: float) -> None:
        t[0] += dt

    s = _Drive(ds402.State.SWITCH_ON_DISABLED, stuck=True)
    with pytest.raises(epos4.EnableTimeoutError) as exc:
        epos4.enable_operation(s.read, s.write, timeout=0.05, clock=clock, sleep=sleep)
    assert str(exc.value) == "still SWITCH_ON_DISABLED 0.05 s after controlword 0x0006"


@pytest.fixture
def spy(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[str]]:
    """Each call of :func:`stickslip_fw.wire.epos4.enable_operation`, by its caller's module."""
    import inspect

    calls: list[str] = []
    real = epos4.enable_operation

    def spied(*a: Any, **kw: Any) -> ds402.State:
        frame = inspect.stack()[1]
        calls.append(frame.frame.f_globals["__name__"])
        return real(*a, **kw)

    monkeypatch.setattr(epos4, "enable_operation", spied)
    yield calls


def test_the_boot_and_drives_jog_enable_with_the_one_sequence(spy: list[str]) -> None:
    from stickslip_fw.config import default_config, wheel_setups
    from stickslip_sim.drives.model import DriveParams
    from stickslip_sim.harness.lockstep import LockstepRunner, WheelScenario

    cfg = default_config()
    setups = wheel_setups(cfg)[:2]
    scn = WheelScenario()
    r = LockstepRunner(setups, scn.wheels(tuple(su.node for su in setups)), DriveParams(),
                       cfg.loop.period, profile="cia402",
                       drives_cfg=dataclasses.replace(cfg.drives, profile="cia402"))
    try:
        assert r.boot_report is not None
        assert spy == ["stickslip_fw.profiles.cia402.boot"] * 2
    finally:
        r.close()
    spy.clear()
    s = Slaves((2,))
    try:
        res = CliRunner().invoke(cli, ["drives", "jog", "2", "--torque", "1", "--seconds",
                                       "0.2", "--listen", "0.2", "--json", *FAST, "-i",
                                       "virtual", "-c", s.channel])
        assert res.exit_code == 0, res.output
        assert json.loads(res.output)["enabled"]
        assert s.cw_writes[2][:3] == [ds402.CW_SHUTDOWN, ds402.CW_SWITCH_ON,
                                      ds402.CW_ENABLE_OPERATION]
    finally:
        s.close()
    assert spy == ["stickslip_fw.bringup.jog"]
