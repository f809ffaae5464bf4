"""The DBC and our generated codec: names the code uses, exact bytes, agreement with cantools."""

from __future__ import annotations

import ast
import math
import random
import re
import struct
import subprocess
import sys
from pathlib import Path

import cantools
import pytest
import stickslip_fw.node as node_mod
import stickslip_fw.wire.frames as frames_mod
from stickslip_dbc import dbc_path
from stickslip_fw.core.traction import RampState
from stickslip_fw.wire.codec import Codec, CodecError
from stickslip_fw.wire.frames import (
    MODE_FREEWHEEL,
    MODE_HOLD,
    MODE_TORQUE,
    CanAdapter,
    Command,
    CtrlStatus,
    Feedback,
    Heartbeat,
    Sync,
    Telemetry,
    TuneRequest,
    TuneResponse,
)

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "dbc" / "stickslip_dbc" / "stickslip.dbc"
#: the cantools command line of the interpreter that runs the suite (any venv)
CANTOOLS = [sys.executable, "-m", "cantools"]
NODES = range(1, 7)
FAMILIES = ("DRIVE_FEEDBACK", "DRIVE_COMMAND", "DRIVE_HEARTBEAT", "CTRL_TELEMETRY", "PLANT_TRUTH",
            "CTRL_FRICTION")


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_file(str(DBC), strict=True)


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec()


@pytest.fixture(scope="module")
def adapter(codec: Codec) -> CanAdapter:
    return CanAdapter(codec)


# -- the file itself -------------------------------------------------------------------------


def test_shipped_dbc_is_the_repo_file() -> None:
    """The package's DBC, and the codec's, is the checkout's file: the file itself in an
    editable install, a copy of it in any other (the suite runs in either)."""
    assert dbc_path().name == DBC.name and dbc_path().read_bytes() == DBC.read_bytes()
    assert Codec().path.resolve() == dbc_path().resolve()


def test_cantools_dump_reads_the_file() -> None:
    r = subprocess.run([*CANTOOLS, "dump", str(DBC)], capture_output=True, text=True,
                       timeout=60, check=False)
    assert r.returncode == 0, r.stderr
    assert "DRIVE_COMMAND_2" in r.stdout and "0x202" in r.stdout


def test_frame_ids(db: cantools.database.can.Database) -> None:
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids["SYNC"] == 0x080
    for n in NODES:
        assert ids[f"DRIVE_FEEDBACK_{n}"] == 0x180 + n
        assert ids[f"DRIVE_COMMAND_{n}"] == 0x200 + n
        assert ids[f"CTRL_TELEMETRY_{n}"] == 0x690 + n
        assert ids[f"DRIVE_HEARTBEAT_{n}"] == 0x700 + n
        assert ids[f"PLANT_TRUTH_{n}"] == 0x6E0 + n  # simulation only (the emulator)
        assert ids[f"CTRL_FRICTION_{n}"] == 0x6B0 + n  # selfcal wheels only
    for name in ("CTRL_STATUS", "TUNE_REQUEST", "TUNE_RESPONSE"):
        assert name in ids
    assert len(set(ids.values())) == len(ids)
    assert all(not m.is_extended_frame and m.frame_id < 0x800 for m in db.messages)
    assert len(db.messages) == 1 + 6 * 6 + 4


def test_dbc_round_trip(db: cantools.database.can.Database) -> None:
    text = db.as_dbc_string()
    db2 = cantools.database.load_string(text, "dbc", strict=True)
    assert [m.name for m in db2.messages] == [m.name for m in db.messages]
    for m1 in db.messages:
        m2 = db2.get_message_by_name(m1.name)
        for attr in ("frame_id", "length", "senders", "is_extended_frame", "comment"):
            assert getattr(m2, attr) == getattr(m1, attr), (m1.name, attr)
        assert [s.name for s in m2.signals] == [s.name for s in m1.signals]
        for s1, s2 in zip(m1.signals, m2.signals, strict=True):
            for attr in ("start", "length", "byte_order", "is_signed", "is_float", "scale",
                         "offset", "minimum", "maximum", "unit", "receivers", "comment"):
                assert getattr(s2, attr) == getattr(s1, attr), (m1.name, s1.name, attr)
            assert dict(s2.choices or {}) == dict(s1.choices or {}), (m1.name, s1.name)
    # and the reloaded text gives our codec the same layout
    assert db2.as_dbc_string() == text


# -- every name the code uses exists ---------------------------------------------------------


def _source_constants(mod: object) -> set[str]:
    """Upper-case string constants in a module's source (a package: all its modules)."""
    path = Path(mod.__file__)  # type: ignore[attr-defined]
    files = ([f for f in sorted(path.parent.glob("*.py")) if f.name != "__init__.py"]
             if path.name == "__init__.py" else [path])  # a package: its modules, not exports
    return {n.value for f in files for n in ast.walk(ast.parse(f.read_text()))
            if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and re.fullmatch(r"[A-Z][A-Z0-9_]+", n.value)}


def _choice_labels(db: cantools.database.can.Database) -> set[str]:
    return {str(v) for m in db.messages for s in m.signals for v in (s.choices or {}).values()}


@pytest.mark.parametrize("mod", [frames_mod, node_mod], ids=["frames", "node"])
def test_every_upper_case_name_in_code_is_in_dbc(db: cantools.database.can.Database,
                                                 mod: object) -> None:
    names = {m.name for m in db.messages}
    labels = _choice_labels(db)
    # the names a module exports (its ``__all__``) are Python names, not DBC names
    used = _source_constants(mod) - set(getattr(mod, "__all__", ()))
    assert used, "scan found nothing: the test is broken"
    for s in used:
        ok = s in names or s in labels or all(f"{s}_{n}" in names for n in NODES)
        assert ok, f"{mod.__name__} uses {s!r}, not a message, family or value label in the DBC"


def test_all_families_have_six_drives(db: cantools.database.can.Database) -> None:
    names = {m.name for m in db.messages}
    for fam in FAMILIES:
        for n in NODES:
            assert f"{fam}_{n}" in names


def test_adapter_signal_order_matches_dbc(db: cantools.database.can.Database,
                                          adapter: CanAdapter) -> None:
    order = frames_mod._SIGNAL_ORDER
    for fam, want in order.items():
        msgs = [f"{fam}_{n}" for n in NODES] if fam in FAMILIES else [fam]
        for name in msgs:
            assert tuple(s.name for s in db.get_message_by_name(name).signals) == want, name
    assert adapter.nodes == (1, 2, 3, 4, 5, 6)


def test_choices_used_by_node_exist(adapter: CanAdapter) -> None:
    res = adapter.choices("TUNE_RESPONSE", "tune_result")
    assert set(res) >= {"OK", "UNKNOWN_PARAM", "INVALID_VALUE", "BAD_WHEEL", "NOT_APPLICABLE",
                        "BAD_REQUEST"}
    params = adapter.choices("TUNE_REQUEST", "tune_param")
    assert set(params) == set(node_mod.TRACTION_TUNABLE) | set(node_mod.PID_TUNABLE)
    assert adapter.choices("TUNE_RESPONSE", "tune_param") == params
    from stickslip_fw.core.params import PIDParams, TractionParams
    for name in node_mod.TRACTION_TUNABLE:
        assert hasattr(TractionParams(), node_mod.tune_field(name))
    for name in node_mod.PID_TUNABLE:
        assert hasattr(PIDParams(), name)


def test_tune_param_ids(adapter: CanAdapter) -> None:
    """Ids 1..12 are unchanged; the governed variant's parameters are 13..20."""
    params = adapter.choices("TUNE_REQUEST", "tune_param")
    old = ("k_i", "k_d", "alpha_max", "alpha_min", "sigma", "tau_v", "tau_max", "tau_min",
           "kp", "ki", "kd", "v_ref")
    assert {n: params[n] for n in old} == {n: i for i, n in enumerate(old, 1)}
    new = ("release", "restick_alpha", "hold_time", "k_slow", "slow_band", "gov_v_ref",
           "gov_kp", "gov_ki")
    assert {n: params[n] for n in new} == {n: i for i, n in enumerate(new, 13)}
    assert node_mod.tune_field("gov_v_ref") == "v_ref" and node_mod.tune_field("k_i") == "k_i"


def test_hardcoded_codes_match_dbc_tables(adapter: CanAdapter) -> None:
    for n in NODES:
        mode = adapter.choices(f"DRIVE_COMMAND_{n}", "mode")
        assert (mode["TORQUE"], mode["HOLD"], mode["FREEWHEEL"]) == (MODE_TORQUE, MODE_HOLD,
                                                                    MODE_FREEWHEEL)
        rs = adapter.choices(f"CTRL_TELEMETRY_{n}", "ramp_state")
        assert rs["DECREASING"] == RampState.DECREASING
        assert rs["INCREASING"] == RampState.INCREASING
        kind = adapter.choices(f"CTRL_TELEMETRY_{n}", "ctrl_kind")
        assert (kind["TRACTION"], kind["VELOCITY"]) == (0, 1)


# -- exact bytes, worked out by hand from the DBC layout -----------------------------------------


def test_command_bytes(adapter: CanAdapter, codec: Codec,
                       db: cantools.database.can.Database) -> None:
    # torque 0|16 LE signed, 0.001 Nm: 1.5 -> 1500 = 0x05DC -> DC 05
    # enable bit 16 = 1, mode bits 17..19 = 0 -> byte 2 = 0x01; cmd_counter byte 3 = 7
    fid, data = adapter.encode(Command(2, 1.5, True, MODE_TORQUE, 7))
    assert fid == 0x202
    assert data == bytes.fromhex("dc050107")
    vals = {"torque": 1.5, "enable": 1, "mode": 0, "cmd_counter": 7}
    assert codec.encode("DRIVE_COMMAND_2", vals) == bytes.fromhex("dc050107")
    assert db.get_message_by_name("DRIVE_COMMAND_2").encode(vals) == bytes.fromhex("dc050107")
    # -1.5 -> -1500 = 0xFA24 -> 24 FA; enable 1 | HOLD(1) << 1 = 0x03; counter 255
    fid, data = adapter.encode(Command(5, -1.5, True, MODE_HOLD, 255))
    assert (fid, data) == (0x205, bytes.fromhex("24fa03ff"))
    # 0 Nm disabled FREEWHEEL(2) << 1 = 0x04, counter 0
    assert adapter.encode(Command(1, 0.0, False, MODE_FREEWHEEL, 0)) == (0x201,
                                                                          bytes.fromhex("00000400"))
    m = adapter.command_message(2, 1.5, True, MODE_TORQUE, 7)
    assert (m.arbitration_id, bytes(m.data), m.is_extended_id) == (0x202, bytes.fromhex("dc050107"),
                                                                   False)
    back = adapter.from_message(m)
    assert back == Command(2, 1.5, True, MODE_TORQUE, 7)


def test_feedback_bytes_negative_count(adapter: CanAdapter) -> None:
    # count -2 -> FE FF FF FF; sample_time 0x12345 at bits 32..51 -> 45 23 and low nibble 1 of
    # byte 6; status 9 at bits 52..55 -> high nibble 9 of byte 6 -> 0x91; sync_echo 0xAB
    f = Feedback(3, -2, 0x12345, 9, 0xAB)
    fid, data = adapter.encode(f)
    assert (fid, data) == (0x183, bytes.fromhex("feffffff452391ab"))
    assert adapter.from_message(adapter.to_message(f)) == f
    # INT32_MIN, max time, no status, sync 0: 00 00 00 80 | FF FF 0F | 00
    f = Feedback(6, -(2**31), 2**20 - 1, 0, 0)
    assert adapter.encode(f) == (0x186, bytes.fromhex("00000080ffff0f00"))
    assert adapter.from_message(adapter.to_message(f)) == f


def test_telemetry_bytes(adapter: CanAdapter) -> None:
    # omega 1.234 -> 1234 = 0x04D2 -> D2 04; alpha_hat -2.5/0.01 = -250 = 0xFF06 -> 06 FF;
    # torque 0.5 -> 500 = 0x01F4 -> F4 01; byte 6: ramp_state 3 (bits 0-1) | kind 0 (bit 2) |
    # stale 0 (3) | safe 1 (4: 0x10) | slip 1 (5: 0x20) | limit 0 (6) | bad_frame 1 (7: 0x80)
    # = 0xB3;
    # tick 42 = 0x2A
    t = Telemetry(1, 1.234, -2.5, 0.5, 3, 0, False, True, True, False, True, 42)
    fid, data = adapter.encode(t)
    assert (fid, data) == (0x691, bytes.fromhex("d20406fff401b32a"))
    back = adapter.from_message(adapter.to_message(t))
    assert back == Telemetry(1, 1.234, -2.5, 0.5, 3, 0, False, True, True, False, True, 42)
    # PID wheel 4: ramp 0, kind 1 (0x04), stale (0x08), limit (0x40) -> 0x4C
    m = adapter.telemetry_message(4, -0.001, 0.01, -32.768, 0, 1,
                                  (True, False, False, True, False), 0)
    assert (m.arbitration_id, bytes(m.data)) == (0x694, bytes.fromhex("ffff01000080" "4c00"))


def test_telemetry_message_saturates(adapter: CanAdapter) -> None:
    m = adapter.telemetry_message(1, 100.0, -1e6, 50.0, 2, 0, (False,) * 5, 1)
    t = adapter.from_message(m)
    assert (t.omega, t.alpha_hat, t.torque) == (32.767, -327.68, 32.767)


def test_sync_heartbeat_status_tune_bytes(adapter: CanAdapter) -> None:
    assert adapter.encode(Sync(200)) == (0x080, bytes.fromhex("c8"))
    assert adapter.encode(Sync(0)) == (0x080, b"\x00")
    assert adapter.encode(Heartbeat(3, 5)) == (0x703, b"\x05")
    # lateness 300 = 0x012C, compute 1000 = 0x03E8, overruns 2, dropped 5, counter 17
    fid, data = adapter.encode(CtrlStatus(300, 1000, 2, 5, 17))
    assert data == bytes.fromhex("2c01e80302000511")
    assert fid == 0x6A0
    # op 1 wheel 2 param 3 seq 9, value 1.5f = 0x3FC00000 -> 00 00 C0 3F
    fid, data = adapter.encode(TuneRequest(1, 2, 3, 9, 1.5))
    assert (fid, data) == (0x6C0, bytes.fromhex("010203090000c03f"))
    # result 2 wheel 0 param 4 seq 255, value -0.7f = 0xBF333333
    fid, data = adapter.encode(TuneResponse(2, 0, 4, 255, -0.7))
    assert (fid, data) == (0x6C1, bytes.fromhex("020004ff333333bf"))
    back = adapter.from_message(adapter.to_message(TuneResponse(2, 0, 4, 255, -0.7)))
    assert back.value == pytest.approx(-0.7, rel=1e-7)


def test_ctrl_status_saturates_and_wraps(adapter: CanAdapter) -> None:
    _, data = adapter.encode(CtrlStatus(70_000, 10**6, 65_536 + 3, 256 + 1, 0))
    assert data == bytes.fromhex("ffffffff03000100")


# -- our codec == cantools ----------------------------------------------------------------------


def _raw_range(s: cantools.database.can.Signal) -> tuple[int, int]:
    if s.is_signed:
        lo, hi = -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
    else:
        lo, hi = 0, (1 << s.length) - 1
    if s.minimum is not None:
        lo = max(lo, math.ceil((s.minimum - s.offset) / s.scale - 1e-9))
    if s.maximum is not None:
        hi = min(hi, math.floor((s.maximum - s.offset) / s.scale + 1e-9))
    return lo, hi


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _random_value(rng: random.Random, s: cantools.database.can.Signal) -> float:
    if s.is_float:
        return _f32(rng.choice([rng.uniform(-1e6, 1e6), rng.gauss(0, 5), 10 ** rng.uniform(-30, 38)
                                * rng.choice([-1, 1]), 0.0]))
    lo, hi = _raw_range(s)
    raw = rng.choice([lo, hi, rng.randint(lo, hi)])
    if s.scale == 1 and s.offset == 0:
        return raw
    if rng.random() < 0.5:  # off-grid physical value, e.g. 1.2345 Nm
        return rng.uniform(s.minimum, s.maximum)
    v = raw * s.scale + s.offset
    return min(max(v, s.minimum), s.maximum)


def test_generated_codec_equals_cantools(db: cantools.database.can.Database, codec: Codec) -> None:
    rng = random.Random(1234)
    n = 0
    for m in db.messages:
        fc = codec.message(m.name)
        assert (fc.frame_id, fc.length) == (m.frame_id, m.length)
        for _ in range(300):
            vals = {s.name: _random_value(rng, s) for s in m.signals}
            ours = fc.encode(vals)
            theirs = m.encode(vals, scaling=True, strict=True)
            assert ours == theirs, (m.name, vals)
            assert fc.pack(*(vals[s] for s in fc.signal_names)) == ours
            dec = fc.decode(ours)
            ref = m.decode(ours, decode_choices=False, scaling=True)
            assert dec == ref, (m.name, vals)
            assert [type(dec[k]) for k in dec] == [type(ref[k]) for k in dec]
            n += 1
    assert n == 300 * len(db.messages)


def test_half_step_values_round_like_cantools(db: cantools.database.can.Database,
                                              codec: Codec) -> None:
    """Physical values half-way between two raw steps (1.2345 Nm): same rounding as cantools."""
    m = db.get_message_by_name("DRIVE_COMMAND_1")
    fc = codec.message("DRIVE_COMMAND_1")
    for raw in range(-32768, 32767, 7):
        v = round((raw + 0.5) * 0.001, 4)
        vals = {"torque": v, "enable": 1, "mode": 1, "cmd_counter": 3}
        assert fc.encode(vals) == m.encode(vals, strict=True), v


def test_random_payload_decode_equals_cantools(db: cantools.database.can.Database,
                                               codec: Codec) -> None:
    rng = random.Random(99)
    for m in db.messages:
        fc = codec.message(m.name)
        for _ in range(200):
            data = bytes(rng.getrandbits(8) for _ in range(m.length))
            ref = m.decode(data, decode_choices=False, scaling=True)
            try:
                dec = fc.decode(data)
            except CodecError:
                # only a non-finite float may be refused
                assert any(isinstance(v, float) and not math.isfinite(v) for v in ref.values())
                continue
            assert dec == ref, (m.name, data.hex())


def test_codec_lookup(codec: Codec, db: cantools.database.can.Database) -> None:
    assert codec.names() == [m.name for m in db.messages]
    assert codec.frame_id("TUNE_REQUEST") == db.get_message_by_name("TUNE_REQUEST").frame_id
    assert codec.by_id(0x183).name == "DRIVE_FEEDBACK_3"
    assert codec.by_id(0x555) is None
    with pytest.raises(KeyError, match="NOPE"):
        codec.message("NOPE")
    name, vals = codec.decode(0x080, b"\x07")
    assert (name, vals) == ("SYNC", {"sync_counter": 7})


# -- refused values --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "msg, signal, value",
    [("DRIVE_COMMAND_1", "torque", 32.768), ("DRIVE_COMMAND_1", "torque", -40.0),
     ("DRIVE_COMMAND_1", "mode", 8), ("DRIVE_COMMAND_1", "cmd_counter", 256),
     ("DRIVE_COMMAND_1", "enable", -1), ("SYNC", "sync_counter", 256), ("SYNC", "sync_counter", -1),
     ("DRIVE_FEEDBACK_2", "encoder_count", 2**31), ("DRIVE_FEEDBACK_2", "sample_time", 2**20),
     ("TUNE_REQUEST", "tune_wheel", 7), ("TUNE_REQUEST", "tune_value", 3.5e38),
     ("CTRL_TELEMETRY_6", "alpha_hat", 327.68)],
)
def test_out_of_range_raises_naming_signal(db: cantools.database.can.Database, codec: Codec,
                                           msg: str, signal: str, value: float) -> None:
    m = db.get_message_by_name(msg)
    vals = {s.name: _raw_range(s)[0] * s.scale + s.offset if not s.is_float else 0.0
            for s in m.signals}
    vals[signal] = value
    with pytest.raises(CodecError, match=rf"{msg}\.{signal}"):
        codec.encode(msg, vals)
    with pytest.raises(cantools.database.EncodeError):  # cantools agrees it is out of range
        m.encode(vals, strict=True)


@pytest.mark.parametrize(
    "msg, signal",
    [("DRIVE_COMMAND_3", "torque"), ("TUNE_REQUEST", "tune_value"), ("SYNC", "sync_counter"),
     ("CTRL_TELEMETRY_1", "omega")],
)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_raises(codec: Codec, msg: str, signal: str, bad: float) -> None:
    fc = codec.message(msg)
    vals = dict.fromkeys(fc.signal_names, 0)
    vals[signal] = bad
    with pytest.raises(CodecError, match=signal):
        fc.encode(vals)


def test_typed_frame_out_of_range(adapter: CanAdapter) -> None:
    with pytest.raises(CodecError, match="torque"):
        adapter.encode(Command(1, 40.0, True, MODE_TORQUE, 0))
    with pytest.raises(CodecError, match="tune_value"):
        adapter.encode(TuneRequest(1, 1, 1, 0, math.nan))


def test_missing_signal(codec: Codec) -> None:
    with pytest.raises(CodecError, match="cmd_counter"):
        codec.encode("DRIVE_COMMAND_1", {"torque": 0.0, "enable": 1, "mode": 0})


def test_decode_refuses_bad_length_and_non_finite(codec: Codec) -> None:
    with pytest.raises(CodecError, match="5 bytes, expected 8"):
        codec.decode(0x181, bytes(5))
    with pytest.raises(CodecError, match="expected 4"):
        codec.decode(0x201, bytes(8))
    with pytest.raises(CodecError, match="unknown frame id 0x555"):
        codec.decode(0x555, bytes(8))
    nan = bytes.fromhex("01010100") + struct.pack("<f", math.nan)
    with pytest.raises(CodecError, match="tune_value"):
        codec.decode(0x6C0, nan)
    inf = bytes.fromhex("01010100") + struct.pack("<f", math.inf)
    with pytest.raises(CodecError, match="non-finite"):
        codec.decode(0x6C0, inf)


def test_bad_dbc_path(tmp_path: Path) -> None:
    with pytest.raises(CodecError, match="cannot load DBC"):
        Codec(tmp_path / "missing.dbc")


def _canopen_predefined(fid: int) -> bool:
    """Is ``fid`` in the CANopen predefined connection set of nodes 1..127 (CiA 301)?"""
    return (0x081 <= fid <= 0x0FF or 0x181 <= fid <= 0x57F or 0x581 <= fid <= 0x67F
            or 0x701 <= fid <= 0x77F)


def test_controller_frames_stay_off_the_canopen_predefined_connection_set() -> None:
    """The id plan: only the native drive frames (SYNC, feedback, command, heartbeat: a
    drive's own CANopen-style slots) may use CANopen ids; the controller's and the tools'
    frames (telemetry, status, rejects, tuning) must not, so that real CANopen drives can
    share the bus (0x601/0x581 are node 1's SDO channel, 0x281.. TPDO2)."""
    db = cantools.database.load_file(str(dbc_path()))
    drive_side = ("SYNC", "DRIVE_FEEDBACK_", "DRIVE_COMMAND_", "DRIVE_HEARTBEAT_")
    own = [m for m in db.messages if not m.name.startswith(drive_side)]
    assert {m.name for m in own} >= {"CTRL_STATUS", "CTRL_REJECTS", "TUNE_REQUEST",
                                     "TUNE_RESPONSE", "CTRL_TELEMETRY_1"}
    clash = [(m.name, hex(m.frame_id)) for m in own if _canopen_predefined(m.frame_id)]
    assert clash == []
