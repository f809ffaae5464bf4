"""DBC codec: the only place that knows frame layouts.

The DBC is loaded once with cantools; from its signal definitions we build a
fast integer bit-field codec per message (little-endian signals, as in our DBC;
float32 signals through ``struct``). Tests check it byte for byte against
cantools. Encoding range-checks every signal against the DBC's [min|max];
decoding checks the frame length and rejects non-finite floats.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools
from stickslip_dbc import dbc_path


class CodecError(ValueError):
    """A frame could not be encoded or decoded (message says why)."""


@dataclass(frozen=True, slots=True)
class _Sig:
    name: str
    start: int
    length: int
    mask: int
    signed: bool
    is_float: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    integer: bool  # scale 1, offset 0, not float: decode to int


class FrameCodec:
    """Encoder/decoder of one DBC message, compiled once.

    Fast paths, generated from the signal table at construction:
    ``pack(*values) -> bytes`` takes the values in DBC signal order (range-checked)
    and ``unpack(data) -> tuple`` returns them in that order.
    """

    __slots__ = ("_ns", "_sigs", "comment", "frame_id", "length", "name", "pack", "signal_names",
                 "unpack")

    def __init__(self, message: cantools.database.can.Message) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.comment: str | None = message.comment
        sigs = []
        for s in message.signals:
            if s.byte_order != "little_endian":
                raise CodecError(f"{message.name}.{s.name}: only little-endian signals supported")
            if s.is_float and s.length != 32:
                raise CodecError(f"{message.name}.{s.name}: only float32 supported")
            lo = s.minimum if s.minimum is not None else -math.inf
            hi = s.maximum if s.maximum is not None else math.inf
            sigs.append(
                _Sig(
                    s.name, s.start, s.length, (1 << s.length) - 1, bool(s.is_signed),
                    bool(s.is_float), float(s.scale), float(s.offset), float(lo), float(hi),
                    (not s.is_float) and s.scale == 1 and s.offset == 0,
                )
            )
        self._sigs = tuple(sigs)
        self.signal_names = tuple(s.name for s in sigs)
        self._generate()

    def encode(self, values: Mapping[str, float]) -> bytes:
        """Encode all signals (a mapping by name) into ``length`` bytes.

        Raises CodecError for a missing signal, NaN/inf, or a value outside the
        DBC range.
        """
        try:
            args = [values[n] for n in self.signal_names]
        except KeyError as exc:
            raise CodecError(f"{self.name}: missing signal {exc.args[0]}") from None
        return self.pack(*args)

    def decode(self, data: bytes | bytearray) -> dict[str, float]:
        """Decode a frame's payload into physical values by signal name.

        Raises CodecError on a wrong length or a non-finite float.
        """
        return dict(zip(self.signal_names, self.unpack(data), strict=True))

    def _range_error(self, i: int, v: float) -> CodecError:
        s = self._sigs[i]
        return CodecError(f"{self.name}.{s.name}: {v!r} outside [{s.minimum}, {s.maximum}]")

    def _encode_expr(self, i: int) -> str:
        """Python expression of signal ``i``'s raw (unmasked) integer from the value ``v{i}``."""
        sg = self._sigs[i]
        if sg.is_float:
            return f"int.from_bytes(_pf(v{i}), 'little')"
        if sg.integer:
            return f"round(v{i})"  # as cantools: round, not truncate
        if sg.offset == 0.0:
            return f"round(v{i} / {sg.scale!r})"  # as cantools: divide by scale
        return f"round((v{i} - {sg.offset!r}) / {sg.scale!r})"

    def _decode_lines(self, i: int) -> list[str]:
        """Python lines turning signal ``i``'s masked raw integer ``r{i}`` into its value."""
        sg = self._sigs[i]
        out = []
        if sg.is_float:
            out.append(f"    r{i} = _uf(r{i}.to_bytes(4, 'little'))[0]")
            out.append(f"    if not _isfinite(r{i}): raise _CodecError('{self.name}.{sg.name}: "
                       "non-finite value')")
        elif sg.signed:
            out.append(f"    if r{i} >> {sg.length - 1}: r{i} -= {1 << sg.length}")
        if not sg.is_float and not sg.integer:
            out.append(f"    r{i} = r{i} * {sg.scale!r} + {sg.offset!r}")
        return out

    def _generate(self) -> None:
        """Build ``pack``/``unpack`` as straight-line Python from the signal table."""
        args = [f"v{i}" for i in range(len(self._sigs))]
        enc = [f"def pack({', '.join(args)}):"]
        parts = []
        ns: dict[str, object] = {"_pf": struct.Struct("<f").pack, "_uf": struct.Struct("<f").unpack,
                                 "_isfinite": math.isfinite, "_err": self._range_error,
                                 "_CodecError": CodecError, "_name": self.name}
        for i, sg in enumerate(self._sigs):
            ns[f"lo{i}"], ns[f"hi{i}"] = sg.minimum, sg.maximum
            enc.append(f"    if not (lo{i} <= v{i} <= hi{i}): raise _err({i}, v{i})")
            parts.append(f"(({self._encode_expr(i)}) & {sg.mask}) << {sg.start}")
        enc.append(f"    return ({' | '.join(parts) or '0'}).to_bytes({self.length}, 'little')")
        dec = ["def unpack(data):",
               f"    if len(data) != {self.length}:",
               "        raise _CodecError(f'{_name}: {len(data)} bytes, expected "
               f"{self.length}')",
               "    raw = int.from_bytes(data, 'little')"]
        outs = []
        for i, sg in enumerate(self._sigs):
            dec.append(f"    r{i} = (raw >> {sg.start}) & {sg.mask}")
            dec.extend(self._decode_lines(i))
            outs.append(f"r{i}")
        dec.append(f"    return ({', '.join(outs)}{',' if len(outs) == 1 else ''})")
        exec("\n".join(enc) + "\n\n" + "\n".join(dec), ns)
        self._ns = ns
        self.pack: Callable[..., bytes] = ns["pack"]  # type: ignore[assignment]
        self.unpack: Callable[[bytes | bytearray], tuple[Any, ...]] = ns["unpack"]  # type: ignore[assignment]

    def quantiser(self, signal: str) -> Callable[[float], Any]:
        """The value signal ``signal`` arrives with when sent as ``v``: ``unpack(pack(...))``
        of that one signal, without bytes (the same range check and expressions, generated
        from the same table), e.g. a torque command's 1 mNm steps. For a lockstep path that
        models the frames without building them."""
        try:
            i = self.signal_names.index(signal)
        except ValueError:
            raise KeyError(f"{self.name} has no signal {signal!r}") from None
        sg = self._sigs[i]
        lines = [f"def quantise(v{i}):",
                 f"    if not (lo{i} <= v{i} <= hi{i}): raise _err({i}, v{i})",
                 f"    r{i} = ({self._encode_expr(i)}) & {sg.mask}",
                 *self._decode_lines(i), f"    return r{i}"]
        ns = dict(self._ns)
        exec("\n".join(lines), ns)
        q: Callable[[float], Any] = ns["quantise"]  # type: ignore[assignment]
        return q


class Codec:
    """All messages of the DBC, looked up by name or id. Load once, reuse."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else dbc_path()
        try:
            db = cantools.database.load_file(str(self.path), strict=True)
        except (OSError, cantools.database.errors.UnsupportedDatabaseFormatError) as exc:
            raise CodecError(f"cannot load DBC {self.path}: {exc}") from exc
        if not isinstance(db, cantools.database.can.Database):
            raise CodecError(f"{self.path}: not a CAN database")
        self.db: cantools.database.can.Database = db
        self._by_name = {m.name: FrameCodec(m) for m in self.db.messages}
        self._by_id = {c.frame_id: c for c in self._by_name.values()}

    def message(self, name: str) -> FrameCodec:
        """The compiled codec of message ``name``; KeyError names the message."""
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"message {name!r} not in {self.path.name}") from None

    def frame_id(self, name: str) -> int:
        """Arbitration id of message ``name``."""
        return self.message(name).frame_id

    def by_id(self, frame_id: int) -> FrameCodec | None:
        """The codec for an arbitration id, or None for an unknown id."""
        return self._by_id.get(frame_id)

    def names(self) -> list[str]:
        """All message names in DBC order."""
        return list(self._by_name)

    def encode(self, name: str, values: Mapping[str, float]) -> bytes:
        """Encode message ``name``; see FrameCodec.encode."""
        return self.message(name).encode(values)

    def decode(self, frame_id: int, data: bytes | bytearray) -> tuple[str, dict[str, float]]:
        """Decode by id; CodecError for an unknown id or a malformed payload."""
        c = self._by_id.get(frame_id)
        if c is None:
            raise CodecError(f"unknown frame id 0x{frame_id:03X}")
        return c.name, c.decode(data)
