"""Robot config (TOML): defaults, the example file, one clear error per bad value, save_tuning."""

from __future__ import annotations

import os
import stat
from dataclasses import replace
from pathlib import Path

import pytest
from stickslip_fw.config import (
    DEFAULT_CHANNELS,
    ConfigError,
    DrivesConfig,
    RobotConfig,
    default_config,
    load_config,
    save_tuning,
    wheel_setups,
)
from stickslip_fw.core.params import PIDParams, TractionParams
from stickslip_sim.config import EMULATOR_KEYS, emulator_config_of

EXAMPLE = Path(__file__).resolve().parents[1] / "config" / "robot.toml"


def write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_defaults() -> None:
    c = default_config()
    assert c.bus.interface == "udp_multicast" and c.bus.channel == DEFAULT_CHANNELS["udp_multicast"]
    assert (c.loop.period, c.loop.collect_deadline, c.loop.stale_limit) == (0.01, 0.006, 0.05)
    assert (c.loop.safe_action, c.loop.spin_us, c.loop.trace) == ("hold", 200, "")
    assert (c.rt.priority, c.rt.cpus, c.rt.mlockall, c.rt.gc_freeze) == (80, (1,), True, True)
    # the robot's shipped controllers (docs/controller.md), not the paper's class defaults
    from stickslip_fw.config import ROBOT_TRACTION, ROBOT_VELOCITY

    assert c.traction == ROBOT_TRACTION and c.traction.variant.value == "governed"
    assert c.velocity == ROBOT_VELOCITY and c.velocity.v_ref == 0.06
    assert TractionParams().variant.value == "literal"  # Table 2 stays the class default
    assert (PIDParams().kp, PIDParams().ki) == (3.0, 30.0)
    assert dict(c.wheels) == {1: "velocity", 2: "traction", 3: "traction", 4: "velocity",
                              5: "traction", 6: "traction"}
    assert dict(c.emulator) == {}  # the simulator's table, kept as read (tests/test_plant_seam.py)
    from stickslip_fw.runtime.rt import rt_config_of

    rt = rt_config_of(c.rt)
    assert (rt.priority, rt.cpus, rt.mlockall, rt.gc_freeze) == (80, (1,), True, False)


def test_empty_file_is_the_defaults(tmp_path: Path) -> None:
    c = load_config(write(tmp_path, "# nothing\n"))
    assert replace(c, source=None) == default_config()
    assert c.source == (tmp_path / "robot.toml").resolve()


def test_example_config_loads_and_documents_the_defaults() -> None:
    c = load_config(EXAMPLE)
    assert replace(c, source=None, emulator={}) == default_config()
    # the example's [emulator] values are the simulator's dataclass defaults
    assert emulator_config_of(c) == emulator_config_of(default_config())
    text = EXAMPLE.read_text()
    # every key of every section appears in the example, with a comment
    from stickslip_fw import config as m

    for section, keys in (("bus", m._BUS), ("loop", m._LOOP), ("rt", m._RT),
                          ("traction", m.TRACTION_KEYS), ("velocity", m.VELOCITY_KEYS),
                          ("emulator", EMULATOR_KEYS)):
        assert f"[{section}]" in text
        for k in keys:
            # a key without a default value is shown commented out ("# bitrate = ...")
            lines = [ln for ln in text.splitlines()
                     if ln.lstrip("# ").split("=")[0].strip() == k]
            assert lines, f"[{section}] {k} not in the example config"
            assert "#" in lines[0] or section == "bus", f"[{section}] {k} has no comment"


def test_channel_default_follows_the_interface(tmp_path: Path) -> None:
    for iface in ("socketcan", "virtual", "udp_multicast"):
        c = load_config(write(tmp_path, f'[bus]\ninterface = "{iface}"\n'))
        assert c.bus.channel == DEFAULT_CHANNELS[iface]
    c = load_config(write(tmp_path, '[bus]\ninterface = "socketcan"\nchannel = "vcan0"\n'))
    assert c.bus.channel == "vcan0"


def test_values_are_read(tmp_path: Path) -> None:
    c = load_config(write(tmp_path, """
[loop]
period = 0.005
collect_deadline = 0.003
stale_limit = 0.02
safe_action = "zero"
trace = "out/trace.csv"
[rt]
priority = 0
cpus = []
[traction]
k_i = 2.5
switch = "immediate"
[velocity]
v_ref = 0.1
[wheels]
1 = "traction"
[emulator]
body = "vehicle"
timeout_action = "freewheel"
"""))
    assert c.loop.period == 0.005 and c.traction.period == 0.005 and c.velocity.period == 0.005
    assert c.traction.k_i == 2.5 and c.traction.switch.value == "immediate"
    assert c.velocity.v_ref == 0.1
    assert c.wheels[1] == "traction" and c.wheels[4] == "velocity"
    assert c.rt.priority == 0 and c.rt.cpus == ()
    assert c.trace_path() == (tmp_path / "out" / "trace.csv").resolve()
    assert dict(c.emulator) == {"body": "vehicle", "timeout_action": "freewheel"}
    e = emulator_config_of(c)
    assert e.body == "vehicle" and e.drive.timeout_action.name == "FREEWHEEL"
    s = wheel_setups(c)
    assert [w.safe_action for w in s] == ["zero"] * 6 and s[0].stale_limit == 0.02


def test_wheel_setups_and_the_velocity_override() -> None:
    c = default_config()
    s = wheel_setups(c)
    assert [w.node for w in s] == [1, 2, 3, 4, 5, 6]
    assert [w.kind for w in s] == ["velocity", "traction", "traction", "velocity", "traction",
                                   "traction"]
    assert all(w.traction == c.traction and w.pid == c.velocity for w in s)
    assert [w.kind for w in wheel_setups(c, "traction")] == [w.kind for w in s]
    assert {w.kind for w in wheel_setups(c, "velocity")} == {"velocity"}
    with pytest.raises(ValueError, match="controller"):
        wheel_setups(c, "pid")


BAD = [
    ("[loop]\nperod = 0.01\n", "[loop] perod: unknown key"),
    ("[traction]\nperiod = 0.02\n", "[traction] period: unknown key"),
    ("[nonsense]\na = 1\n", "unknown table [nonsense]"),
    ("[traction]\nalpha_max = -1.0\n", "[traction] alpha_max: must be > alpha_min (-0.7)"),
    ("[traction]\nalpha_max = 0.5\nalpha_min = 0.5\n", "[traction] alpha_max: must be > alpha_min"),
    ("[traction]\nk_i = 0\n", "[traction] k_i: must be > 0"),
    ("[traction]\nk_d = \"fast\"\n", "[traction] k_d: must be a number"),
    ("[traction]\ntau_min = 20.0\n", "[traction] tau_min: must be < tau_max"),
    ("[traction]\nswitch = \"sometimes\"\n", "[traction] switch: must be one of"),
    ("[velocity]\nkp = -1.0\n", "[velocity] kp: must be >= 0"),
    ("[velocity]\nradius = 0\n", "[velocity] radius: must be > 0"),
    ("[wheels]\n7 = \"traction\"\n", "[wheels] 7: not a drive node id (1..6)"),
    ("[wheels]\n0 = \"traction\"\n", "[wheels] 0: not a drive node id (1..6)"),
    ("[wheels]\nleft = \"traction\"\n", "[wheels] left: not a drive node id (1..6)"),
    ("[wheels]\n2 = \"pid\"\n", "[wheels] 2: must be one of 'traction', 'velocity'"),
    ("[bus]\ninterface = \"can\"\n", "[bus] interface: must be a python-can interface "
     "(socketcan, udp_multicast, virtual, pcan"),
    ("[bus]\nbitrate = 0\n", "[bus] bitrate: must be in 1..10000000 bit/s"),
    ("[bus]\nchannel = 3\n", "[bus] channel: must be a string"),
    ("[loop]\nperiod = 0\n", "[loop] period: must be > 0"),
    ("[loop]\nperiod = true\n", "[loop] period: must be a number"),
    ("[loop]\ncollect_deadline = 0.01\n", "[loop] collect_deadline: must be < period (0.01)"),
    ("[loop]\nstale_limit = 0.005\n", "[loop] stale_limit: must be >= period"),
    ("[loop]\nsafe_action = \"coast\"\n", "[loop] safe_action: must be one of 'hold', 'zero'"),
    ("[loop]\nspin_us = -1\n", "[loop] spin_us: must be >= 0"),
    ("[loop]\nspin_us = 0.5\n", "[loop] spin_us: must be an integer"),
    ("[loop]\ntrace = 1\n", "[loop] trace: must be a string"),
    ("[rt]\npriority = 100\n", "[rt] priority: must be 0 (none) or a SCHED_FIFO priority 1..99"),
    ("[rt]\ncpus = 1\n", "[rt] cpus: must be a list"),
    ("[rt]\ncpus = [1, 1]\n", "[rt] cpus: lists a CPU twice"),
    ("[rt]\nmlockall = \"yes\"\n", "[rt] mlockall: must be true or false"),
    ("[emulator]\nv_k = 0.001\n", "[emulator] v_k: must be > v_s"),
    ("[emulator]\nN_amplitude = 150.0\n", "[emulator] N_amplitude: must be <= N0"),
    ("[emulator]\nJ = -0.1\n", "[emulator] J: must be in (0, 100] kg m^2, got -0.1"),
    ("[emulator]\nplant = \"robot\"\n", "[emulator] plant: must be one of 'wheel', 'stairs'"),
    ("[emulator]\nbody = \"floating\"\n", "[emulator] body: must be one of 'blocked', 'vehicle'"),
    ("[emulator]\ntimeout_action = \"torque\"\n", "[emulator] timeout_action: must be one of"),
    ("[emulator]\ncommand_timeout = 0.001\n", "[emulator] command_timeout: must be >= the loop"),
    ("[emulator]\nplant_dt = 0.1\n", "[emulator] plant_dt: must be <= the loop period"),
    ("[emulator]\nfoo = 1\n", "[emulator] foo: unknown key"),
    ("[emulator]\nN0 = 20.0\n", "[emulator] N_amplitude: must be <= N0 (20.0)"),
    ("[emulator]\nN_freq = -1\n", "[emulator] N_freq: must be in [0, 100] Hz, got -1"),
    ("[emulator]\nmass = \"heavy\"\n", "[emulator] mass: must be a number"),
    ("[emulator]\nplant_dt = 0\n", "[emulator] plant_dt: must be > 0"),
    ("[drives]\nprofile = \"canopen\"\n", "[drives] profile: must be one of 'native', 'cia402'"),
    ("[drives]\nefficiency = 1.2\n", "[drives] efficiency: must be <= 1"),
    ("[drives]\nmax_torque = 40.0\n", "[drives] max_torque: must be <= 32.767 Nm"),
    ("[drives]\nconsumer_ms = 100\n", "[drives] consumer_ms: must be longer than heartbeat_ms"),
    ("[drives]\ncontroller_id = 0\n", "[drives] controller_id: must be a CANopen node id"),
    ("[drives]\ncontroller_id = 3\n", "[drives] controller_id: must not be a drive's node id"),
    ("[drives]\nheartbeat_ms = 5\n", "[drives] heartbeat_ms: must be 10..60000 ms"),
    ("[drives]\nboot_timeout = 0\n", "[drives] boot_timeout: must be > 0"),
    ("[drives]\nrated_torque = 0.2\n", "[drives] rated_torque: unknown key"),
    # one torque limit (issue 25): no command above the drive's, the emulator's is the drive's
    ("[traction]\ntau_max = 15\n[drives]\nmax_torque = 5\n",
     "[traction] tau_max: must be <= [drives] max_torque (5 Nm, the drive's limit), got 15"),
    ("[velocity]\ntau_max = 6\n[traction]\ntau_max = 5\n[drives]\nmax_torque = 5\n",
     "[velocity] tau_max: must be <= [drives] max_torque (5 Nm"),
    ("[emulator]\ntorque_limit = 8\n",
     "[emulator] torque_limit: must equal [drives] max_torque (10 Nm"),
    ("emulator = 3\n", "emulator must be a table [emulator]"),
    ("loop = 3\n", "loop must be a table [loop]"),
    ("[loop\nperiod = 0.01\n", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "expected"), BAD, ids=[b[1][:40] for b in BAD])
def test_every_bad_value_is_one_clear_error(tmp_path: Path, text: str, expected: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        # [emulator] is the simulator's: `stickslip emulate` validates it after loading
        emulator_config_of(load_config(p))
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: "), msg
    assert expected in msg, msg


def test_the_emulated_drives_limit_is_the_drives_max_torque() -> None:
    from stickslip_fw.config import config_from_dict

    lim = {"drives": {"max_torque": 6.0}, "traction": {"tau_max": 6.0},
           "velocity": {"tau_max": 5.0}}
    assert emulator_config_of(config_from_dict(lim)).drive.torque_limit == 6.0  # derived
    both = {**lim, "emulator": {"torque_limit": 6.0}}
    assert emulator_config_of(config_from_dict(both)).drive.torque_limit == 6.0


def test_missing_file_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read"):
        load_config(tmp_path / "nope.toml")


def test_config_error_is_a_value_error() -> None:
    # so the CLI's domain_errors turns it into one line and exit code 1
    assert issubclass(ConfigError, ValueError)


# --------------------------------------------------------------------------- save_tuning


def example_copy(tmp_path: Path) -> Path:
    p = tmp_path / "robot.toml"
    p.write_text(EXAMPLE.read_text())
    os.chmod(p, 0o640)
    return p


def test_save_tuning_rewrites_values_and_keeps_comments(tmp_path: Path) -> None:
    p = example_copy(tmp_path)
    before = p.read_text().splitlines()
    ino = p.stat().st_ino
    cfg = save_tuning(p, "traction", {"k_i": 5.5, "alpha_max": 1.25})
    after = p.read_text().splitlines()
    assert isinstance(cfg, RobotConfig)
    assert cfg.traction.k_i == 5.5 and cfg.traction.alpha_max == 1.25
    assert load_config(p).traction.k_i == 5.5
    changed = [(a, b) for a, b in zip(before, after, strict=True) if a != b]
    assert len(changed) == 2, changed  # same number of lines, only the two values differ
    for old, new in changed:
        assert old.split("#")[1] == new.split("#")[1]  # the comment is kept verbatim
    assert any(line.startswith("k_i = 5.5 ") for line in after)
    assert any(line.startswith("alpha_max = 1.25 ") for line in after)
    # atomic replacement: a new inode, same permissions, no temporary file left behind
    assert p.stat().st_ino != ino
    assert stat.S_IMODE(p.stat().st_mode) == 0o640
    assert sorted(x.name for x in tmp_path.iterdir()) == ["robot.toml"]
    cfg = save_tuning(p, "velocity", {"v_ref": 0.08})
    assert cfg.velocity.v_ref == 0.08 and cfg.traction.k_i == 5.5


def test_save_tuning_adds_missing_keys_and_tables(tmp_path: Path) -> None:
    p = write(tmp_path, "# my robot\n[loop]\nperiod = 0.01  # 100 Hz\n")
    save_tuning(p, "velocity", {"kp": 2.0})
    text = p.read_text()
    assert text.startswith("# my robot\n[loop]\nperiod = 0.01  # 100 Hz\n")
    assert load_config(p).velocity.kp == 2.0


@pytest.mark.parametrize(
    ("section", "values", "expected"),
    [
        ("traction", {"alpha_max": -1.0}, "[traction] alpha_max: must be > alpha_min"),
        ("traction", {"k_d": 0.0}, "[traction] k_d: must be > 0"),
        ("traction", {"period": 0.02}, "[traction] period: unknown key"),
        ("velocity", {"k_i": 1.0}, "[velocity] k_i: unknown key"),
        ("loop", {"period": 0.02}, "only save tuning of [traction] or [velocity]"),
    ],
)
def test_save_tuning_refuses_and_changes_nothing(tmp_path: Path, section: str, values: dict,
                                                 expected: str) -> None:
    p = example_copy(tmp_path)
    before = p.read_bytes()
    with pytest.raises(ConfigError) as ei:
        save_tuning(p, section, values)
    assert expected in str(ei.value) and str(ei.value).startswith(str(p))
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["robot.toml"]


def test_save_tuning_failure_mid_write_leaves_the_file_intact(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    p = example_copy(tmp_path)
    before = p.read_bytes()

    def boom(src: object, dst: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        save_tuning(p, "traction", {"k_i": 3.0})
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["robot.toml"]


def test_one_owner_of_the_period_and_the_drive_constants() -> None:
    """[loop] period's default is the one DEFAULT_PERIOD (no 0.01 period literal in the
    firmware or the harness), and the gear ratio, efficiency and heartbeat defaults are
    DrivesConfig's (TorqueScale has none of its own; the emulated CiA 402 drives' power-on
    heartbeat and controller id are [drives]'s)."""
    import inspect
    import re

    from stickslip_fw.core.params import DEFAULT_PERIOD
    from stickslip_fw.wire.ds402 import TorqueScale
    from stickslip_sim.drives.cia402.node import Cia402DriveEmulatorNode

    root = Path(__file__).resolve().parents[1]
    pat = re.compile(r"period\w*\s*(:\s*float)?\s*=\s*0\.01\b|^PERIOD\s*=\s*0\.01\b")
    bad = [f"{p.relative_to(root)}:{i}"
           for d in ("firmware", "sim_wheel/stickslip_sim/harness")
           for p in (root / d).rglob("*.py")
           for i, line in enumerate(p.read_text().splitlines(), 1) if pat.search(line)]
    assert bad == []
    assert default_config().loop.period == DEFAULT_PERIOD == TractionParams().period
    with pytest.raises(TypeError):
        TorqueScale(0.177)  # type: ignore[call-arg]
    d = DrivesConfig()
    sig = inspect.signature(Cia402DriveEmulatorNode.__init__).parameters
    assert sig["heartbeat_period"].default == d.heartbeat_ms * 1e-3
    assert sig["controller_id"].default == d.controller_id
