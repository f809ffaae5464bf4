"""Error codes of EMCY frames and 0x603F (CiA 301 / CiA 402, Maxon EPOS4): the one table the
daemon's cia402 profile and the bring-up tools share.

Codes not listed are named by their class: the CAN communication and protocol classes
(0x81xx, 0x82xx), else canopen's :class:`canopen.emcy.EmcyError` descriptions (CiA 301).
"""

from __future__ import annotations

__all__ = ["ERROR_CODES", "error_code_text", "error_text"]

#: error code -> short name (CiA 301/402 and the EPOS4 firmware specification)
ERROR_CODES: dict[int, str] = {
    0x0000: "no error",
    0x1000: "generic error",
    0x1090: "firmware incompatibility",
    0x2310: "overcurrent",
    0x2320: "power stage protection",
    0x3210: "overvoltage",
    0x3220: "undervoltage",
    0x4210: "thermal overload",
    0x4380: "thermal motor overload",
    0x5113: "logic supply voltage too low",
    0x5114: "logic supply voltage too high",
    0x6100: "internal software error",
    0x6320: "software parameter error",
    0x7320: "position sensor error",
    0x8110: "CAN overrun (objects lost)",
    0x8111: "CAN overrun",
    0x8120: "CAN passive mode",
    0x8130: "CAN heartbeat / life guard error",
    0x8140: "CAN bus off recovered",
    0x8150: "CAN PDO COB-ID collision",
    0x81FD: "CAN bus off",
    0x81FE: "CAN Rx queue overflow",
    0x81FF: "CAN Tx queue overflow",
    0x8210: "PDO not processed (length error)",
    0x8220: "PDO length exceeded",
    0x8250: "RPDO timeout",
    0x8611: "following error",
}

#: the CAN classes canopen's table folds into "monitoring": (mask, value, name)
_CAN_CLASSES = ((0xFF00, 0x8100, "communication"), (0xFF00, 0x8200, "protocol"))


def error_code_text(code: int) -> str:
    """A short text for an error code of 0x603F or an EMCY, e.g. "overcurrent"; a code not
    listed by its class, e.g. "current error"."""
    if code in ERROR_CODES:
        return ERROR_CODES[code]
    from canopen.emcy import EmcyError

    for mask, value, text in _CAN_CLASSES + tuple(
            (m, v, t) for v, m, t in EmcyError.DESCRIPTIONS if v):
        if code & mask == value:
            return f"{text.lower()} error"
    return "unknown error code"


def error_text(code: int) -> str:
    """``0x8130 CAN heartbeat / life guard error``: the code in hex with its text."""
    return f"0x{code:04X} {error_code_text(code)}"
