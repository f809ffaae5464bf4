"""CiA 402 (drive profile) device state machine, controlword and statusword, torque units.

Pure: no ``can``, no ``canopen``, no clock. Both sides use it: the controller's ``cia402``
profile (:func:`state_of`, :func:`controlword_towards`, :class:`TorqueScale`) and the drive
emulator (:func:`transition`, :func:`statusword`).

State machine (CiA 402-2, numbers are the standard's transitions)::

    NOT READY TO SWITCH ON --1 (automatic)--> SWITCH ON DISABLED
    SWITCH ON DISABLED  --2 shutdown-->          READY TO SWITCH ON
    READY TO SWITCH ON  --3 switch on-->         SWITCHED ON
                        --3+4 switch on + enable operation (0x000F)--> OPERATION ENABLED
    SWITCHED ON         --4 enable operation-->  OPERATION ENABLED
    OPERATION ENABLED   --5 disable operation--> SWITCHED ON
    SWITCHED ON         --6 shutdown-->          READY TO SWITCH ON
    READY TO SWITCH ON  --7 disable voltage / quick stop--> SWITCH ON DISABLED
    OPERATION ENABLED   --8 shutdown-->          READY TO SWITCH ON
    OPERATION ENABLED   --9 disable voltage-->   SWITCH ON DISABLED
    SWITCHED ON         --10 disable voltage / quick stop--> SWITCH ON DISABLED
    OPERATION ENABLED   --11 quick stop-->       QUICK STOP ACTIVE
    QUICK STOP ACTIVE   --12 disable voltage, or automatically when the quick stop option
                             code is 0..4-->     SWITCH ON DISABLED
    any                 --13 fault-->            FAULT REACTION ACTIVE   (drive side)
    FAULT REACTION ACT. --14 (automatic)-->      FAULT                   (drive side)
    FAULT               --15 fault reset (rising edge of controlword bit 7)--> SWITCH ON DISABLED
    QUICK STOP ACTIVE   --16 enable operation, quick stop option code 5..8--> OPERATION ENABLED

Controlword commands (bits 3..0; bit 7 is fault reset and is ignored outside FAULT):
disable voltage ``xx0x``, quick stop ``x01x``, shutdown ``x110``, switch on / disable
operation ``0111``, enable operation ``1111``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "CW_DISABLE_OPERATION",
    "CW_DISABLE_VOLTAGE",
    "CW_ENABLE_OPERATION",
    "CW_FAULT_RESET",
    "CW_QUICK_STOP",
    "CW_SHUTDOWN",
    "CW_SWITCH_ON",
    "MODE_CST",
    "SW_DRIVE_FOLLOWS",
    "SW_FAULT",
    "SW_INTERNAL_LIMIT",
    "SW_OPERATION_ENABLED",
    "SW_QUICK_STOP",
    "SW_READY_TO_SWITCH_ON",
    "SW_REMOTE",
    "SW_SWITCHED_ON",
    "SW_SWITCH_ON_DISABLED",
    "SW_TARGET_REACHED",
    "SW_VOLTAGE_ENABLED",
    "SW_WARNING",
    "State",
    "TorqueScale",
    "controlword_towards",
    "state_of",
    "statusword",
    "transition",
]


class State(IntEnum):
    """CiA 402 device states."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


# ---------------------------------------------------------------- controlword (0x6040)

CW_SWITCH_ON_BIT = 1 << 0
CW_ENABLE_VOLTAGE_BIT = 1 << 1
CW_QUICK_STOP_BIT = 1 << 2  # active low: 0 = quick stop
CW_ENABLE_OPERATION_BIT = 1 << 3
CW_FAULT_RESET_BIT = 1 << 7
CW_HALT_BIT = 1 << 8

CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_DISABLE_OPERATION = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080

# ---------------------------------------------------------------- statusword (0x6041)

SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5  # active low: 0 = quick stop active (or the state does not use it)
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_DRIVE_FOLLOWS = 1 << 12  # CST: the drive follows the target torque

MODE_CST = 10  # 0x6060: cyclic synchronous torque

# state -> (mask, value) of the statusword's state bits
_PATTERN: dict[State, tuple[int, int]] = {
    State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    State.SWITCH_ON_DISABLED: (0x4F, 0x40),
    State.READY_TO_SWITCH_ON: (0x6F, 0x21),
    State.SWITCHED_ON: (0x6F, 0x23),
    State.OPERATION_ENABLED: (0x6F, 0x27),
    State.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    State.FAULT: (0x4F, 0x08),
}


def state_of(statusword: int) -> State:
    """The device state a statusword (0x6041) reports; ValueError for no valid pattern."""
    if isinstance(statusword, bool) or not isinstance(statusword, int) or not (
            0 <= statusword <= 0xFFFF):
        raise ValueError(f"statusword: must be an integer in 0..0xFFFF, got {statusword!r}")
    for state, (mask, value) in _PATTERN.items():
        if statusword & mask == value:
            return state
    raise ValueError(f"statusword 0x{statusword:04X}: no CiA 402 state")


def statusword(state: State, *, voltage: bool = True, warning: bool = False,
               remote: bool = True, target_reached: bool = False,
               internal_limit: bool = False) -> int:
    """The statusword (0x6041) of ``state`` with the given flag bits.

    Bit 5 (quick stop, active low) is set in READY TO SWITCH ON, SWITCHED ON and OPERATION
    ENABLED, clear elsewhere; bit 4 is ``voltage`` (the power supply is on).
    """
    sw = _PATTERN[State(state)][1]
    if voltage:
        sw |= SW_VOLTAGE_ENABLED
    if warning:
        sw |= SW_WARNING
    if remote:
        sw |= SW_REMOTE
    if target_reached:
        sw |= SW_TARGET_REACHED
    if internal_limit:
        sw |= SW_INTERNAL_LIMIT
    return sw


# ---------------------------------------------------------------- the state machine

_DISABLE_VOLTAGE, _QUICK_STOP, _SHUTDOWN, _SWITCH_ON, _ENABLE_OPERATION = range(5)


def _command(controlword: int) -> int:
    """The command of bits 3..0 (a complete partition of the 16 values)."""
    if not controlword & CW_ENABLE_VOLTAGE_BIT:
        return _DISABLE_VOLTAGE
    if not controlword & CW_QUICK_STOP_BIT:
        return _QUICK_STOP
    if not controlword & CW_SWITCH_ON_BIT:
        return _SHUTDOWN
    if not controlword & CW_ENABLE_OPERATION_BIT:
        return _SWITCH_ON  # also "disable operation"
    return _ENABLE_OPERATION


def _check_word(name: str, v: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0xFFFF:
        raise ValueError(f"{name}: must be an integer in 0..0xFFFF, got {v!r}")
    return v


def transition(state: State, controlword: int, prev_controlword: int,
               quick_stop_option: int = 6) -> State:
    """The state after the drive receives ``controlword`` (0x6040) in ``state``.

    ``prev_controlword`` is the controlword received before (fault reset acts on the rising
    edge of bit 7 only). ``quick_stop_option`` is 0x605A: 5..8 stay in QUICK STOP ACTIVE (and
    allow transition 16 back to OPERATION ENABLED by enable operation), 0..4 end the quick
    stop in SWITCH ON DISABLED (transition 12, taken at the next call in QUICK STOP ACTIVE).
    NOT READY TO SWITCH ON and FAULT REACTION ACTIVE are left by the drive itself
    (transitions 1 and 14), never by a controlword.
    """
    state = State(state)
    _check_word("controlword", controlword)
    _check_word("prev_controlword", prev_controlword)
    if state is State.FAULT:
        rising = controlword & CW_FAULT_RESET_BIT and not prev_controlword & CW_FAULT_RESET_BIT
        return State.SWITCH_ON_DISABLED if rising else State.FAULT  # 15
    if state in (State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE):
        return state
    cmd = _command(controlword)
    if state is State.SWITCH_ON_DISABLED:
        return State.READY_TO_SWITCH_ON if cmd == _SHUTDOWN else state  # 2
    if state is State.READY_TO_SWITCH_ON:
        if cmd in (_DISABLE_VOLTAGE, _QUICK_STOP):
            return State.SWITCH_ON_DISABLED  # 7
        if cmd == _SWITCH_ON:
            return State.SWITCHED_ON  # 3
        if cmd == _ENABLE_OPERATION:
            return State.OPERATION_ENABLED  # 3 + 4
        return state
    if state is State.SWITCHED_ON:
        if cmd in (_DISABLE_VOLTAGE, _QUICK_STOP):
            return State.SWITCH_ON_DISABLED  # 10
        if cmd == _SHUTDOWN:
            return State.READY_TO_SWITCH_ON  # 6
        if cmd == _ENABLE_OPERATION:
            return State.OPERATION_ENABLED  # 4
        return state
    if state is State.OPERATION_ENABLED:
        return {
            _DISABLE_VOLTAGE: State.SWITCH_ON_DISABLED,  # 9
            _QUICK_STOP: State.QUICK_STOP_ACTIVE,  # 11
            _SHUTDOWN: State.READY_TO_SWITCH_ON,  # 8
            _SWITCH_ON: State.SWITCHED_ON,  # 5
            _ENABLE_OPERATION: state,
        }[cmd]
    # QUICK STOP ACTIVE
    if cmd == _DISABLE_VOLTAGE:
        return State.SWITCH_ON_DISABLED  # 12
    if not 5 <= quick_stop_option <= 8:
        return State.SWITCH_ON_DISABLED  # 12: the quick stop has ended
    if cmd == _ENABLE_OPERATION:
        return State.OPERATION_ENABLED  # 16
    return state


def controlword_towards(state: State, target: State) -> int:
    """Master side: the next controlword (0x6040) that moves a drive in ``state`` to ``target``.

    ``target`` is one of OPERATION ENABLED, SWITCHED ON, READY TO SWITCH ON, SWITCH ON
    DISABLED, QUICK STOP ACTIVE; once there the returned word keeps it there. One
    transition at a time (shutdown, switch on, enable operation). Never fault reset: from
    FAULT (and FAULT REACTION ACTIVE, NOT READY TO SWITCH ON) it is disable voltage, and a
    fault is reset only on an explicit request. From QUICK STOP ACTIVE to any other target
    it goes through SWITCH ON DISABLED (disable voltage), never straight back to OPERATION
    ENABLED. QUICK STOP ACTIVE is reachable only from OPERATION ENABLED; from the other
    states the quick stop command leads to SWITCH ON DISABLED.
    """
    state = State(state)
    target = State(target)
    if target not in (State.OPERATION_ENABLED, State.SWITCHED_ON, State.READY_TO_SWITCH_ON,
                      State.SWITCH_ON_DISABLED, State.QUICK_STOP_ACTIVE):
        raise ValueError(f"target: {target.name} is not a state a master commands")
    if state in (State.FAULT, State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
        return CW_DISABLE_VOLTAGE
    if target is State.QUICK_STOP_ACTIVE:
        return CW_QUICK_STOP
    if target is State.SWITCH_ON_DISABLED or state is State.QUICK_STOP_ACTIVE:
        return CW_DISABLE_VOLTAGE
    if state is State.SWITCH_ON_DISABLED:
        return CW_SHUTDOWN
    if target is State.READY_TO_SWITCH_ON:
        return CW_SHUTDOWN  # 6 from SWITCHED ON, 8 from OPERATION ENABLED, stays in READY
    if state is State.READY_TO_SWITCH_ON:
        return CW_SWITCH_ON
    if target is State.SWITCHED_ON:
        return CW_SWITCH_ON  # 5 from OPERATION ENABLED (disable operation), stays in SWITCHED ON
    return CW_ENABLE_OPERATION  # 4 from SWITCHED ON, stays in OPERATION ENABLED


# ---------------------------------------------------------------- torque units

_INT16_MIN = -(2**15)
_INT16_MAX = 2**15 - 1


@dataclass(frozen=True)
class TorqueScale:
    """Wheel torque [Nm] <-> CiA 402 torque [per mille of the motor's rated torque].

    ``rated_torque`` [Nm] is the motor's (0x6076, converted from the drive's unit: an EPOS4
    gives uNm); wheel torque = motor torque x ``gear_ratio`` x ``efficiency``. No defaults:
    the gear ratio and efficiency are ``[drives]``'s (stickslip_fw.config.DrivesConfig, their
    one owner; ``stickslip_fw.profiles.cia402.default_torque_scale`` builds the scale from it).
    """

    rated_torque: float  # [Nm] motor rated torque
    gear_ratio: float  # [-] motor turns per wheel turn
    efficiency: float  # [-] gearbox efficiency, (0, 1]

    def __post_init__(self) -> None:
        for name in ("rated_torque", "gear_ratio", "efficiency"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{name}: must be a finite number, got {v!r}")
            if v <= 0:
                raise ValueError(f"{name}: must be > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.efficiency > 1.0:
            raise ValueError(f"efficiency: must be <= 1, got {self.efficiency!r}")

    @property
    def wheel_per_mille(self) -> float:
        """[Nm] wheel torque of one per mille."""
        return self.rated_torque * self.gear_ratio * self.efficiency / 1000.0

    def to_per_mille(self, wheel_torque: float) -> int:
        """Wheel torque [Nm] -> target torque 0x6071 [per mille of rated], rounded, int16-clamped.

        NaN is a ValueError; +-inf clamp like any value beyond the int16 range.
        """
        if isinstance(wheel_torque, bool) or not isinstance(wheel_torque, int | float):
            raise ValueError(f"wheel_torque: must be a number, got {wheel_torque!r}")
        if math.isnan(wheel_torque):
            raise ValueError("wheel_torque: NaN")
        x = wheel_torque / self.wheel_per_mille
        if x >= _INT16_MAX:
            return _INT16_MAX
        if x <= _INT16_MIN:
            return _INT16_MIN
        return round(x)

    def to_wheel(self, per_mille: int) -> float:
        """Torque [per mille of rated] (0x6071/0x6077) -> wheel torque [Nm]."""
        if isinstance(per_mille, bool) or not isinstance(per_mille, int | float):
            raise ValueError(f"per_mille: must be a number, got {per_mille!r}")
        return per_mille * self.wheel_per_mille
