"""EPOS4 operations both masters share: the daemon's cia402 boot and ``stickslip drives``.

* :func:`enable_operation`: the CiA 402 enable sequence (shutdown, switch on, enable
  operation by controlword 0x6040, one transition at a time,
  :func:`~stickslip_fw.wire.ds402.controlword_towards`), each step confirmed by the
  statusword 0x6041 within a timeout; never a fault reset;
* :func:`error_text`: EMCY and 0x603F error codes (:mod:`stickslip_fw.wire.emcy`, canopen's
  ``EmcyError`` classes for codes not listed);
* :func:`abort_text`: SDO abort codes with canopen's ``SdoAbortedError`` descriptions.

Transport-free: the caller passes how to read the statusword and write the controlword (SDO
through canopen's client, or the bring-up link), and the clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from stickslip_fw.wire.ds402 import State, controlword_towards, state_of
from stickslip_fw.wire.emcy import error_text

__all__ = ["EnableError", "EnableFaultError", "EnableTimeoutError", "abort_text",
           "enable_operation", "error_text"]

#: controlwords at most on the way to OPERATION ENABLED (3 from SWITCH ON DISABLED)
ENABLE_STEPS = 6
_FAULTY = (State.FAULT, State.FAULT_REACTION_ACTIVE)


class EnableError(RuntimeError):
    """The drive did not reach OPERATION ENABLED; ``state`` is where it is."""

    def __init__(self, state: State, message: str) -> None:
        super().__init__(message)
        self.state = state


class EnableFaultError(EnableError):
    """The drive is in FAULT (or FAULT REACTION ACTIVE): reset only on request."""


class EnableTimeoutError(EnableError):
    """A controlword was not confirmed by the statusword within the step timeout."""

    def __init__(self, state: State, controlword: int, timeout: float) -> None:
        super().__init__(state, f"still {state.name} {timeout:g} s after controlword "
                                f"0x{controlword:04X}")
        self.controlword = controlword
        self.timeout = timeout


def enable_operation(read_statusword: Callable[[], int],
                     write_controlword: Callable[[int], None], *, timeout: float,
                     clock: Callable[[], float] = time.monotonic,
                     sleep: Callable[[float], None] = time.sleep,
                     poll: float = 0.002) -> State:
    """Walk the drive to OPERATION ENABLED: per step the controlword
    :func:`~stickslip_fw.wire.ds402.controlword_towards` gives, then the statusword polled
    every ``poll`` [s] until the state changes, at most ``timeout`` [s].

    Returns OPERATION_ENABLED; EnableFaultError in FAULT, EnableTimeoutError for a step not
    confirmed, EnableError if :data:`ENABLE_STEPS` controlwords did not get there."""
    st: State = state_of(read_statusword())
    for _ in range(ENABLE_STEPS):
        if st is State.OPERATION_ENABLED:
            return st
        if st in _FAULTY:
            raise EnableFaultError(st, f"in {st.name}")
        cw = controlword_towards(st, State.OPERATION_ENABLED)
        write_controlword(cw)
        end = clock() + timeout
        new: State = st
        while True:
            new = state_of(read_statusword())
            if new is not st or clock() >= end:
                break
            sleep(poll)
        if new is st:
            raise EnableTimeoutError(st, cw, timeout)
        st = new
    raise EnableError(st, f"did not reach OPERATION_ENABLED (now {st.name})")


def abort_text(code: int) -> str:
    """``0xCCCCCCCC (meaning)`` for an SDO abort code (CiA 301, canopen's descriptions)."""
    from canopen.sdo.exceptions import SdoAbortedError

    meaning = SdoAbortedError.CODES.get(code, "unknown abort code")
    return f"0x{code:08X} ({meaning[0].lower() + meaning[1:]})"
