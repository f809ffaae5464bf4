"""Screening a received ``can.Message`` before anything decodes it: the one implementation.

Anything on the bus may be hostile or broken (docs/reliability.md "Everything that arrives").
Every receiver (the
controller node, the frame adapter, the drive emulator, decode, monitor, tune, replay) asks
:func:`screen_frame` first and then counts or drops by the reason it gives. The project's own
frames are standard-id data frames, so an error frame, a remote frame or an extended id is never
one of ours.
"""

from __future__ import annotations

from typing import Final

import can

__all__ = ["BAD_DATA", "BAD_ID", "ERROR_FRAME", "EXTENDED_ID", "REMOTE_FRAME", "screen_frame"]

#: the arbitration id is not an int (or is a bool), or is outside 0 .. 2**29 - 1
BAD_ID: Final = "bad_id"
#: the payload is not bytes / bytearray
BAD_DATA: Final = "bad_data"
#: an error frame (bus error report, not data)
ERROR_FRAME: Final = "error_frame"
#: a remote (RTR) frame
REMOTE_FRAME: Final = "remote_frame"
#: a 29-bit id (the DBC defines 11-bit ids only)
EXTENDED_ID: Final = "extended_id"

_ID_LIMIT = 1 << 29


def screen_frame(msg: can.Message) -> str | None:
    """``None`` for a standard-id data frame with an int id and a bytes payload, else why not.

    The reasons, checked in this order: :data:`BAD_ID`, :data:`ERROR_FRAME`,
    :data:`REMOTE_FRAME`, :data:`EXTENDED_ID`, :data:`BAD_DATA` (the payload last: it only
    matters for a frame that would be decoded). Reads only the attributes.
    """
    fid = msg.arbitration_id
    if type(fid) is not int or not 0 <= fid < _ID_LIMIT:
        return BAD_ID
    if msg.is_error_frame:
        return ERROR_FRAME
    if msg.is_remote_frame:
        return REMOTE_FRAME
    if msg.is_extended_id:
        return EXTENDED_ID
    if not isinstance(msg.data, bytes | bytearray):
        return BAD_DATA
    return None
