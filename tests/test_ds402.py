"""CiA 402 state machine, controlword/statusword and torque units (stickslip_fw.wire.ds402).

The expected transitions and statusword patterns are written out from CiA 402-2 here, not
derived from the module under test.
"""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from stickslip_fw.wire import ds402
from stickslip_fw.wire.ds402 import (
    CW_DISABLE_OPERATION,
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    SW_FAULT,
    SW_INTERNAL_LIMIT,
    State,
    TorqueScale,
    controlword_towards,
    state_of,
    statusword,
    transition,
)

S = State
NRSO, SOD, RSO, SO, OE, QSA, FRA, FLT = (
    S.NOT_READY_TO_SWITCH_ON, S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON,
    S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE, S.FAULT_REACTION_ACTIVE, S.FAULT)

# The statusword state bits (mask 0x6F: bits 0,1,2,3,5,6) each state must show, CiA 402-2
# table "state coding": x = don't care is left out of the mask.
SW_EXPECT = {
    NRSO: (0x4F, 0b0000_0000),
    SOD: (0x4F, 0b0100_0000),
    RSO: (0x6F, 0b0010_0001),
    SO: (0x6F, 0b0010_0011),
    OE: (0x6F, 0b0010_0111),
    QSA: (0x6F, 0b0000_0111),
    FRA: (0x4F, 0b0000_1111),
    FLT: (0x4F, 0b0000_1000),
}

DV, QS, SD, SON, EN = "disable voltage", "quick stop", "shutdown", "switch on", "enable op"
CW = {DV: 0x0000, QS: 0x0002, SD: 0x0006, SON: 0x0007, EN: 0x000F}

# state x command -> state, quick stop option 6 (CiA 402-2 figure "state machine")
TABLE = {
    NRSO: {DV: NRSO, QS: NRSO, SD: NRSO, SON: NRSO, EN: NRSO},
    SOD: {DV: SOD, QS: SOD, SD: RSO, SON: SOD, EN: SOD},                   # 2
    RSO: {DV: SOD, QS: SOD, SD: RSO, SON: SO, EN: OE},                     # 7, 3, 3+4
    SO: {DV: SOD, QS: SOD, SD: RSO, SON: SO, EN: OE},                      # 10, 6, 4
    OE: {DV: SOD, QS: QSA, SD: RSO, SON: SO, EN: OE},                      # 9, 11, 8, 5
    QSA: {DV: SOD, QS: QSA, SD: QSA, SON: QSA, EN: OE},                    # 12, 16
    FRA: {DV: FRA, QS: FRA, SD: FRA, SON: FRA, EN: FRA},
    FLT: {DV: FLT, QS: FLT, SD: FLT, SON: FLT, EN: FLT},
}

CASES = [(s, c, e) for s, row in TABLE.items() for c, e in row.items()]


def test_constants() -> None:
    assert (CW_DISABLE_VOLTAGE, CW_QUICK_STOP, CW_SHUTDOWN, CW_SWITCH_ON, CW_DISABLE_OPERATION,
            CW_ENABLE_OPERATION, CW_FAULT_RESET) == (0, 2, 6, 7, 7, 0xF, 0x80)
    assert SW_FAULT == 0x0008 and SW_INTERNAL_LIMIT == 0x0800 and ds402.MODE_CST == 10
    assert ds402.SW_QUICK_STOP == 0x20 and ds402.SW_SWITCH_ON_DISABLED == 0x40
    assert ds402.SW_REMOTE == 0x200 and ds402.SW_TARGET_REACHED == 0x400


@pytest.mark.parametrize(("state", "cmd", "expected"), CASES,
                         ids=[f"{s.name}-{c}" for s, c, _ in CASES])
def test_transition_table(state: State, cmd: str, expected: State) -> None:
    got = transition(state, CW[cmd], CW[cmd])
    assert got is expected
    # the statusword the drive must then report decodes to that state, with the right bits
    sw = statusword(got)
    mask, value = SW_EXPECT[expected]
    assert sw & mask == value
    assert state_of(sw) is expected


@pytest.mark.parametrize(("state", "cmd", "expected"), CASES,
                         ids=[f"{s.name}-{c}" for s, c, _ in CASES])
def test_dont_care_bits_ignored(state: State, cmd: str, expected: State) -> None:
    # bits 4..6 (operation mode specific), 8 (halt), 9..15: not part of the command
    for extra in (0x0010, 0x0070, 0x0100, 0xFF00, 0xFF70):
        assert transition(state, CW[cmd] | extra, CW[cmd] | extra) is expected


def test_bit7_outside_fault_does_not_change_the_command() -> None:
    for state, cmd, expected in CASES:
        if state is FLT:
            continue
        assert transition(state, CW[cmd] | 0x80, 0) is expected


def test_fault_reset_only_on_rising_edge() -> None:
    assert transition(FLT, CW_FAULT_RESET, 0x0000) is SOD  # 15
    assert transition(FLT, CW_FAULT_RESET | CW_ENABLE_OPERATION, CW_ENABLE_OPERATION) is SOD
    assert transition(FLT, CW_FAULT_RESET, CW_FAULT_RESET) is FLT  # held high: no edge
    assert transition(FLT, 0x0000, CW_FAULT_RESET) is FLT  # falling edge
    assert transition(FLT, CW_ENABLE_OPERATION, CW_SHUTDOWN) is FLT
    # a fault reset in fault reaction active does nothing (transition 14 is the drive's)
    assert transition(FRA, CW_FAULT_RESET, 0) is FRA


@pytest.mark.parametrize("option", [5, 6, 7, 8])
def test_quick_stop_option_5_to_8_stays_and_allows_16(option: int) -> None:
    assert transition(OE, CW_QUICK_STOP, CW_ENABLE_OPERATION, option) is QSA
    assert transition(QSA, CW_QUICK_STOP, CW_QUICK_STOP, option) is QSA
    assert transition(QSA, CW_SHUTDOWN, CW_QUICK_STOP, option) is QSA
    assert transition(QSA, CW_ENABLE_OPERATION, CW_QUICK_STOP, option) is OE  # 16
    assert transition(QSA, CW_DISABLE_VOLTAGE, CW_QUICK_STOP, option) is SOD  # 12


@pytest.mark.parametrize("option", [0, 1, 2, 3, 4])
def test_quick_stop_option_0_to_4_ends_in_switch_on_disabled(option: int) -> None:
    assert transition(OE, CW_QUICK_STOP, CW_ENABLE_OPERATION, option) is QSA
    for cw in CW.values():
        assert transition(QSA, cw, CW_QUICK_STOP, option) is SOD  # 12, no 16


def test_bad_words_refused() -> None:
    for bad in (-1, 0x10000, 1.0, True, None):
        with pytest.raises(ValueError):
            transition(OE, bad, 0)  # type: ignore[arg-type]
        with pytest.raises(ValueError):
            state_of(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("state", list(State))
@pytest.mark.parametrize("flags", list(itertools.product((False, True), repeat=5)))
def test_statusword_round_trip(state: State, flags: tuple[bool, ...]) -> None:
    v, w, r, t, lim = flags
    sw = statusword(state, voltage=v, warning=w, remote=r, target_reached=t, internal_limit=lim)
    assert state_of(sw) is state
    assert bool(sw & 0x10) is v and bool(sw & 0x80) is w and bool(sw & 0x200) is r
    assert bool(sw & 0x400) is t and bool(sw & SW_INTERNAL_LIMIT) is lim
    assert bool(sw & SW_FAULT) is (state in (FLT, FRA))


def test_state_of_known_epos_words() -> None:
    # statuswords as a drive reports them, with manufacturer bits set
    assert state_of(0x0240) is SOD
    assert state_of(0x0221) is RSO
    assert state_of(0x0233) is SO
    assert state_of(0x1237) is OE
    assert state_of(0x0217) is QSA
    assert state_of(0x0218) is FLT
    assert state_of(0x021F) is FRA
    assert state_of(0x0000) is NRSO
    for invalid in (0x0001, 0x0003, 0x0043, 0x0061):
        with pytest.raises(ValueError):
            state_of(invalid)


@given(st.integers(0, 0xFFFF))
def test_state_of_is_the_pattern_table(sw: int) -> None:
    hits = [s for s, (m, v) in SW_EXPECT.items() if sw & m == v]
    assert len(hits) <= 1
    if hits:
        assert state_of(sw) is hits[0]
    else:
        with pytest.raises(ValueError):
            state_of(sw)


MASTER_TARGETS = [OE, SO, RSO, SOD, QSA]


@pytest.mark.parametrize("target", MASTER_TARGETS)
@pytest.mark.parametrize("start", [SOD, RSO, SO, OE, QSA])
def test_controlword_towards_walks_there(start: State, target: State) -> None:
    state = start
    path = [state]
    for _ in range(6):
        cw = controlword_towards(state, target)
        assert not cw & CW_FAULT_RESET
        state = transition(state, cw, cw)
        path.append(state)
        if state is target:
            break
    if target is QSA and start not in (OE, QSA):
        assert state is SOD, path  # QSA only from OE; elsewhere quick stop lands in SOD
    else:
        assert state is target, path
    # and once there it keeps it there
    cw = controlword_towards(state, target)
    assert transition(state, cw, cw) is state


def test_controlword_towards_steps() -> None:
    assert controlword_towards(SOD, OE) == CW_SHUTDOWN
    assert controlword_towards(RSO, OE) == CW_SWITCH_ON
    assert controlword_towards(SO, OE) == CW_ENABLE_OPERATION
    assert controlword_towards(OE, OE) == CW_ENABLE_OPERATION
    assert controlword_towards(OE, SO) == CW_DISABLE_OPERATION
    assert controlword_towards(OE, RSO) == CW_SHUTDOWN
    assert controlword_towards(OE, QSA) == CW_QUICK_STOP
    assert controlword_towards(QSA, OE) == CW_DISABLE_VOLTAGE  # never straight back
    assert controlword_towards(OE, SOD) == CW_DISABLE_VOLTAGE


@pytest.mark.parametrize("target", MASTER_TARGETS)
def test_controlword_towards_never_resets_a_fault(target: State) -> None:
    for state in (FLT, FRA, NRSO):
        cw = controlword_towards(state, target)
        assert cw == CW_DISABLE_VOLTAGE
        assert transition(state, cw, 0) is state


def test_controlword_towards_bad_target() -> None:
    for bad in (FLT, FRA, NRSO):
        with pytest.raises(ValueError):
            controlword_towards(SOD, bad)


# ---------------------------------------------------------------- torque units

SCALE = TorqueScale(0.177, 80.0, 0.9)  # gear 80, efficiency 0.9


def test_scale_known_values() -> None:
    # 1000 per mille = rated motor torque = 0.177 Nm x 80 x 0.9 = 12.744 Nm at the wheel
    assert SCALE.to_per_mille(12.744) == 1000
    assert SCALE.to_wheel(1000) == pytest.approx(12.744)
    assert SCALE.to_per_mille(-6.372) == -500
    assert SCALE.to_per_mille(0.0) == 0
    assert SCALE.to_per_mille(0.006) == 0 and SCALE.to_per_mille(0.0065) == 1  # rounded
    other = TorqueScale(rated_torque=0.5, gear_ratio=10.0, efficiency=1.0)
    assert other.to_per_mille(5.0) == 1000 and other.to_wheel(-200) == pytest.approx(-1.0)


@given(st.integers(-(2**15), 2**15 - 1))
def test_scale_round_trip_per_mille(pm: int) -> None:
    assert SCALE.to_per_mille(SCALE.to_wheel(pm)) == pm


@given(st.floats(-400.0, 400.0))
def test_scale_round_trip_wheel(tau: float) -> None:
    step = 0.177 * 80 * 0.9 / 1000
    assert abs(SCALE.to_wheel(SCALE.to_per_mille(tau)) - tau) <= step / 2 + 1e-12


def test_scale_clamps_to_int16() -> None:
    assert SCALE.to_per_mille(1e6) == 32767
    assert SCALE.to_per_mille(-1e6) == -32768
    assert SCALE.to_per_mille(math.inf) == 32767
    assert SCALE.to_per_mille(-math.inf) == -32768
    with pytest.raises(ValueError):
        SCALE.to_per_mille(math.nan)


@pytest.mark.parametrize("kw", [
    {"rated_torque": 0.0}, {"rated_torque": -1.0}, {"rated_torque": math.inf},
    {"rated_torque": 0.1, "gear_ratio": 0.0}, {"rated_torque": 0.1, "efficiency": 1.5},
    {"rated_torque": 0.1, "efficiency": 0.0}, {"rated_torque": True},
])
def test_scale_validated(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        TorqueScale(**{"gear_ratio": 80.0, "efficiency": 0.9, **kw})


def test_pure_module() -> None:
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(ds402))
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree)
                 if isinstance(n, ast.ImportFrom) and n.module}
    assert not imported & {"can", "canopen", "time", "threading", "stickslip_sim"}
