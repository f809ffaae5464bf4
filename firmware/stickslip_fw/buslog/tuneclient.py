"""Tuning client of ``stickslip tune``: TUNE_REQUEST / TUNE_RESPONSE with matched sequence
numbers; parameter ids, op codes and result codes come from the DBC value tables."""

from __future__ import annotations

import math
import secrets
import struct
import time
from collections.abc import Callable

import can

from stickslip_fw.buslog.logio import one_line
from stickslip_fw.core.numbers import NumberError, finite_float
from stickslip_fw.wire.codec import CodecError
from stickslip_fw.wire.frames import CanAdapter, FrameError, TuneRequest, TuneResponse
from stickslip_fw.wire.screen import screen_frame

__all__ = [
    "TuneError",
    "TuneTimeoutError",
    "config_section",
    "float32_short",
    "result_name",
    "tunable_names",
    "tune_request",
]


class TuneError(Exception):
    """A tuning exchange failed locally (bad name/wheel/value) or on the bus; one line."""


class TuneTimeoutError(TuneError):
    """No matching TUNE_RESPONSE within the timeout."""


def tunable_names(adapter: CanAdapter) -> list[str]:
    """Parameter names of the DBC's ``tune_param`` value table, in id order."""
    ch = adapter.choices(adapter.tune_req.name, "tune_param")
    return sorted(ch, key=ch.__getitem__)


def result_name(adapter: CanAdapter, code: int) -> str:
    """DBC label of a ``tune_result`` code ("OK", "INVALID_VALUE", ...)."""
    names = {v: k for k, v in adapter.choices(adapter.tune_resp.name, "tune_result").items()}
    return names.get(code, f"result {code}")


def config_section(name: str) -> str:
    """Config section a tunable parameter lives in: "traction" or "velocity"."""
    from stickslip_fw.node import PID_TUNABLE, TRACTION_TUNABLE

    if name in TRACTION_TUNABLE:
        return "traction"
    if name in PID_TUNABLE:
        return "velocity"
    raise TuneError(f"{name}: not a tunable parameter")


_F32 = struct.Struct("<f")


def float32_short(v: float) -> float:
    """The shortest decimal that rounds to the same float32 as ``v`` (0.100000001 -> 0.1).

    The tuning frame carries float32; this is what ``--save`` writes to the config.
    """
    if not math.isfinite(v):
        return v
    target = _F32.pack(v)
    for digits in range(1, 10):
        cand = float(f"{v:.{digits}g}")
        if _F32.pack(cand) == target:
            return cand
    return v


def _request_wheels(adapter: CanAdapter) -> tuple[int, ...]:
    return (0, *adapter.nodes)


def tune_request(
    bus: can.BusABC,
    adapter: CanAdapter,
    op: str | int,
    name: str,
    value: float = 0.0,
    wheel: int = 0,
    timeout: float = 1.0,
    *,
    seq: int | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> TuneResponse:
    """Send one TUNE_REQUEST and wait for the TUNE_RESPONSE with the same seq, param, wheel.

    ``op``: "get"/"set" (DBC ``tune_op`` labels, any case) or the code. ``wheel`` 0 = all
    wheels the parameter applies to (get answers the first one's value). Parameter ids and op
    codes come from the DBC value tables. Returns the response, whatever its result code (the
    caller decides; :func:`result_name` labels it). Raises TuneError for a name, op, wheel or
    value refused locally (nothing is sent), TuneTimeoutError when no matching answer arrives.
    """
    req_name = adapter.tune_req.name
    ops = {k.lower(): v for k, v in adapter.choices(req_name, "tune_op").items()}
    if isinstance(op, str):
        if op.lower() not in ops:
            raise TuneError(f"op {op!r}: must be one of {', '.join(ops)}")
        op_code = ops[op.lower()]
    else:
        if op not in ops.values():
            raise TuneError(f"op {op!r}: must be one of {sorted(ops.values())}")
        op_code = op
    params = adapter.choices(req_name, "tune_param")
    if name not in params:
        raise TuneError(f"unknown parameter {name!r}; valid: {', '.join(tunable_names(adapter))}")
    wheels = _request_wheels(adapter)
    if isinstance(wheel, bool) or wheel not in wheels:
        raise TuneError(f"wheel {wheel!r}: must be 0 (all) or one of "
                        f"{', '.join(map(str, adapter.nodes))}")
    try:
        finite_float(value)
    except NumberError as exc:
        raise TuneError(f"value {value!r}: {exc}") from None
    try:
        _F32.pack(value)
    except OverflowError:
        raise TuneError(f"value {value!r}: out of float32 range") from None
    if not timeout > 0:
        raise TuneError(f"timeout: must be > 0, got {timeout}")
    s = secrets.randbelow(256) if seq is None else seq & 0xFF
    req = TuneRequest(op_code, wheel, params[name], s, float(value))
    try:
        msg = adapter.to_message(req)
    except CodecError as exc:
        raise TuneError(f"value {value!r}: {exc}") from None
    resp_id = adapter.tune_resp.frame_id
    try:
        bus.send(msg, timeout=timeout)
    except can.CanError as exc:
        raise TuneError(f"cannot send TUNE_REQUEST: {one_line(exc)}") from None
    deadline = clock() + timeout
    while True:
        left = deadline - clock()
        if left <= 0:
            break
        try:
            m = bus.recv(left)
        except (can.CanError, OSError):
            time.sleep(min(left, 0.01))
            continue
        if m is None or screen_frame(m) is not None or m.arbitration_id != resp_id:
            continue
        try:
            r = adapter.from_message(m)
        except FrameError:
            continue
        if isinstance(r, TuneResponse) and r.seq == s and r.param == req.param \
                and r.wheel == req.wheel:
            return r
    where = getattr(bus, "channel_info", "the bus")
    label = {v: k for k, v in ops.items()}[op_code]
    raise TuneTimeoutError(f"no answer to {label} {name} within {timeout:g} s on {where} "
                      "(is the daemon running?)")
