"""Decoding bus logs through the project's DBC: one row per frame, or the design's trace.

Any log ``can.LogReader`` reads (:func:`stickslip_fw.buslog.logio.iter_log`), to one row per frame
(:func:`decode_frames`) or to the trace columns (:func:`trace_rows`). Unknown ids, malformed
payloads, error and remote frames are counted in :class:`DecodeStats`, never fatal. Output is
atomic. Behind ``stickslip decode``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import can

from stickslip_fw.buslog.logio import LogTruncatedError, atomic_output, check_log_suffix, iter_log
from stickslip_fw.runtime.trace import CONTROLLER_COLUMNS, write_trace
from stickslip_fw.runtime.trace import fmt_value as _fmt
from stickslip_fw.wire.codec import Codec, CodecError
from stickslip_fw.wire.frames import CanAdapter, Telemetry
from stickslip_fw.wire.screen import (
    BAD_DATA,
    BAD_ID,
    ERROR_FRAME,
    EXTENDED_ID,
    REMOTE_FRAME,
    screen_frame,
)

__all__ = [
    "TRACE_COLUMNS",
    "DecodeStats",
    "DecodedFrame",
    "decode_frames",
    "decode_log",
    "signal_columns",
    "trace_rows",
    "value_labels",
]


@dataclass
class DecodeStats:
    """What a decode pass saw. Nothing here is fatal."""

    frames: int = 0  # messages read from the log
    decoded: int = 0  # decoded through the DBC
    unknown: int = 0  # ids the DBC does not define (incl. extended ids)
    malformed: int = 0  # DBC id, payload that does not decode (length, non-finite float)
    error_frames: int = 0
    remote_frames: int = 0
    unknown_ids: Counter[int] = field(default_factory=Counter)
    # trace reconstruction only
    trace_rows: int = 0
    no_sync: int = 0  # telemetry whose tick had no SYNC in the log before it
    t0: float | None = None  # timestamp of the first frame (or first SYNC, for a trace) [s]
    truncated: str | None = None  # why the log ended early (then what was read is decoded)

    def as_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k != "unknown_ids"}
        d["unknown_ids"] = {f"0x{k:03X}": v for k, v in sorted(self.unknown_ids.items())}
        return d

    def summary(self) -> str:
        """One line for humans."""
        parts = [f"{self.frames} frames", f"{self.decoded} decoded"]
        if self.unknown:
            top = ", ".join(f"0x{k:03X} x{v}" for k, v in self.unknown_ids.most_common(3))
            parts.append(f"{self.unknown} unknown id ({top})")
        if self.malformed:
            parts.append(f"{self.malformed} malformed")
        if self.error_frames:
            parts.append(f"{self.error_frames} error frames")
        if self.remote_frames:
            parts.append(f"{self.remote_frames} remote frames")
        if self.trace_rows or self.no_sync:
            parts.append(f"{self.trace_rows} trace rows")
        if self.no_sync:
            parts.append(f"{self.no_sync} telemetry frames before the first SYNC skipped")
        if self.truncated:
            parts.append(f"WARNING {self.truncated}")
        return "; ".join(parts)


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    t: float  # [s] relative to the first frame of the log
    timestamp: float  # [s] as stored in the log
    frame_id: int
    name: str
    signals: dict[str, Any]


def signal_columns(codec: Codec) -> list[str]:
    """Every signal name of the DBC, first occurrence order (the wide CSV's columns)."""
    seen: dict[str, None] = {}
    for name in codec.names():
        for s in codec.message(name).signal_names:
            seen.setdefault(s, None)
    return list(seen)


def _classify(
    msg: can.Message, codec: Codec, stats: DecodeStats
) -> tuple[str, dict[str, Any]] | None:
    """Decode one message or count why not."""
    why = screen_frame(msg)
    if why in (BAD_ID, BAD_DATA):
        stats.malformed += 1
        return None
    if why == ERROR_FRAME:
        stats.error_frames += 1
        return None
    if why == REMOTE_FRAME:
        stats.remote_frames += 1
        return None
    fc = None if why == EXTENDED_ID else codec.by_id(msg.arbitration_id)
    if fc is None:
        stats.unknown += 1
        stats.unknown_ids[msg.arbitration_id] += 1
        return None
    try:
        values = fc.decode(bytes(msg.data))
    except CodecError:
        stats.malformed += 1
        return None
    stats.decoded += 1
    return fc.name, values


def value_labels(codec: Codec) -> dict[str, dict[str, dict[int, str]]]:
    """The DBC's value tables: {message: {signal: {value: label}}} (signals with one only)."""
    out: dict[str, dict[str, dict[int, str]]] = {}
    for m in codec.db.messages:
        tables = {s.name: {int(v): str(lbl) for v, lbl in s.choices.items()}
                  for s in m.signals if s.choices}
        if tables:
            out[m.name] = tables
    return out


#: cia402 signals in per mille of the motor rated torque (0x6071 target, 0x6077 actual)
PER_MILLE_SIGNALS: tuple[str, ...] = ("target_torque", "torque_actual")


def nm_columns(columns: Sequence[str]) -> list[str]:
    """``columns`` with ``<name>_nm`` after each per-mille torque signal."""
    out: list[str] = []
    for c in columns:
        out.append(c)
        if c in PER_MILLE_SIGNALS:
            out.append(f"{c}_nm")
    return out


def decode_frames(
    messages: Iterable[can.Message], codec: Codec, stats: DecodeStats | None = None,
    *, labels: bool = True, nm_per_mille: float | None = None,
) -> Iterator[DecodedFrame]:
    """Decode messages through the DBC; what cannot be decoded is counted in ``stats``.

    With ``labels`` a signal that has a value table in the DBC gets its label
    (``mode`` = "TORQUE", not 0); a value the table does not name stays a number. With
    ``nm_per_mille`` [Nm at the wheel per per mille] (cia402) the per-mille torques
    (:data:`PER_MILLE_SIGNALS`) get a ``<name>_nm`` signal beside them [Nm at the wheel].
    """
    st = stats if stats is not None else DecodeStats()
    tables = value_labels(codec) if labels else {}
    for msg in messages:
        st.frames += 1
        if st.t0 is None:
            st.t0 = msg.timestamp
        r = _classify(msg, codec, st)
        if r is None:
            continue
        name, values = r
        if nm_per_mille is not None:
            values = dict(values)
            for sig in PER_MILLE_SIGNALS:
                v = values.get(sig)
                if isinstance(v, int | float):
                    values[f"{sig}_nm"] = float(v) * nm_per_mille
        tab = tables.get(name)
        if tab:
            values = dict(values)
            for sig, table in tab.items():
                v = values.get(sig)
                if v is not None and float(v).is_integer():
                    values[sig] = table.get(int(v), v)
        yield DecodedFrame(msg.timestamp - st.t0, msg.timestamp, msg.arbitration_id, name, values)


#: Columns of a decoded trace: the design's controller columns, then the telemetry flags.
TRACE_COLUMNS: tuple[str, ...] = (*CONTROLLER_COLUMNS, "kind", "slip", "stale", "safe", "limit")


def trace_rows(
    messages: Iterable[can.Message], adapter: CanAdapter, stats: DecodeStats | None = None
) -> Iterator[tuple[object, ...]]:
    """Trace rows (:data:`TRACE_COLUMNS`) from the CTRL_TELEMETRY frames of a bus log.

    ``t`` of a row is the time of the SYNC of the tick the telemetry belongs to (matched by
    ``tick_counter`` == ``sync_counter``, most recent SYNC with that counter), relative to the
    first SYNC of the log, like the lockstep trace whose ``t`` is the tick time. Telemetry seen
    before any SYNC with its counter is skipped and counted (``stats.no_sync``). ``state`` is
    the ramp state (0 for a PID wheel: written empty by ``write_trace``); ``kind`` is the DBC
    label of ``ctrl_kind`` in lower case ("traction", "velocity").
    """
    st = stats if stats is not None else DecodeStats()
    codec = adapter.codec
    sync_id = adapter.sync.frame_id
    tel_ids = {fc.frame_id for fc in adapter.telemetry.values()}
    first_tel = next(iter(adapter.telemetry.values())).name
    kinds = {v: k.lower() for k, v in adapter.choices(first_tel, "ctrl_kind").items()}
    sync_t: dict[int, float] = {}
    t_first_sync: float | None = None
    frame_t0: float | None = None
    for msg in messages:
        st.frames += 1
        if frame_t0 is None:
            frame_t0 = msg.timestamp
        r = _classify(msg, codec, st)
        if r is None:
            continue
        fid = msg.arbitration_id
        if fid == sync_id:
            if t_first_sync is None:
                t_first_sync = msg.timestamp
                st.t0 = msg.timestamp
            sync_t[int(r[1]["sync_counter"])] = msg.timestamp
            continue
        if fid not in tel_ids:
            continue
        f = adapter.from_message(msg)
        assert isinstance(f, Telemetry)
        ts = sync_t.get(f.tick)
        if ts is None or t_first_sync is None:
            st.no_sync += 1
            continue
        st.trace_rows += 1
        yield (ts - t_first_sync, f.node, f.omega, f.alpha_hat, f.ramp_state, f.torque,
               kinds.get(f.kind, str(f.kind)), int(f.slip), int(f.stale), int(f.safe),
               int(f.limit))


def _json_value(v: object) -> object:
    if isinstance(v, float):
        return float(f"{v:.9g}") if math.isfinite(v) else None
    return v


def _write_frames_csv(frames: Iterable[DecodedFrame], fh: IO[str], columns: Sequence[str]) -> None:
    w = csv.writer(fh, lineterminator="\n")
    w.writerow(["t", "id", "name", *columns])
    for f in frames:
        s = f.signals
        w.writerow([_fmt(f.t), f"0x{f.frame_id:03X}", f.name, *(_fmt(s.get(c)) for c in columns)])


def _write_frames_json(
    frames: Iterable[DecodedFrame], fh: IO[str], source: str, stats: DecodeStats
) -> None:
    fh.write(f'{{"file": {json.dumps(source)}, "frames": [')
    sep = "\n"
    for f in frames:
        obj = {"t": _json_value(f.t), "id": f"0x{f.frame_id:03X}", "name": f.name,
               "signals": {k: _json_value(v) for k, v in f.signals.items()}}
        fh.write(sep + json.dumps(obj))
        sep = ",\n"
    fh.write(f'\n], "stats": {json.dumps(stats.as_dict())}}}\n')


def _write_trace_json(rows: Iterable[Sequence[object]], fh: IO[str], source: str,
                      stats: DecodeStats) -> None:
    fh.write(f'{{"file": {json.dumps(source)}, "columns": {json.dumps(list(TRACE_COLUMNS))}, '
             '"rows": [')
    sep = "\n"
    si = TRACE_COLUMNS.index("state")
    for r in rows:
        row = [_json_value(v) for v in r]
        if row[si] == 0:
            row[si] = None  # as in the CSV: no ramp state for a PID wheel
        fh.write(sep + json.dumps(row))
        sep = ",\n"
    fh.write(f'\n], "stats": {json.dumps(stats.as_dict())}}}\n')


def _until_truncated(msgs: Iterator[can.Message], stats: DecodeStats) -> Iterator[can.Message]:
    """The messages; a truncated log ends the stream and is noted in ``stats.truncated``.

    The first message is read before anything is yielded, so a file that is not a bus log
    raises LogReadError before any output is written.
    """
    try:
        first = next(msgs)
    except StopIteration:
        return iter(())
    except LogTruncatedError as exc:
        stats.truncated = str(exc)
        return iter(())

    def rest() -> Iterator[can.Message]:
        yield first
        try:
            yield from msgs
        except LogTruncatedError as exc:
            stats.truncated = str(exc)

    return rest()


def decode_log(
    path: str | Path,
    out: str | Path | IO[str],
    *,
    fmt: str = "csv",
    trace: bool = False,
    adapter: CanAdapter | None = None,
    labels: bool = True,
    source_name: str | None = None,
    nm_per_mille: float | None = None,
) -> DecodeStats:
    """Decode the log ``path`` into ``out`` (a path, written atomically, or a text stream).

    ``fmt`` "csv" or "json". Without ``trace``: one row per decoded frame (``t`` relative to the
    first frame, ``id`` as hex, ``name``, then every DBC signal as a column, empty where the
    frame has no such signal; JSON: objects with a ``signals`` mapping). With ``trace``: the
    trace columns (:data:`TRACE_COLUMNS`; CSV through ``stickslip_fw.runtime.trace.write_trace``).
    ``labels``: value-table signals as their DBC labels (frame rows). ``source_name``: the name
    recorded in the JSON (default: the file name). ``nm_per_mille``: cia402 torques also in Nm
    at the wheel (:func:`decode_frames`; CSV columns ``target_torque_nm``, ``torque_actual_nm``).
    Raises LogReadError / LogFormatError before anything is written; then no output file is
    left behind.
    """
    if fmt not in ("csv", "json"):
        raise ValueError(f"format: must be csv or json, got {fmt!r}")
    ad = adapter if adapter is not None else CanAdapter()
    stats = DecodeStats()
    src = Path(path)
    check_log_suffix(src, mode="read")
    msgs = _until_truncated(iter_log(src), stats)
    name = source_name if source_name is not None else src.name
    if trace and fmt == "csv":
        rows = trace_rows(msgs, ad, stats)
        if isinstance(out, str | os.PathLike):
            # write_trace is atomic itself; materialise first so a read error leaves nothing
            write_trace(out, TRACE_COLUMNS, list(rows))
        else:
            with tempfile.TemporaryDirectory() as d:
                tmp = Path(d) / "trace.csv"
                write_trace(tmp, TRACE_COLUMNS, list(rows))
                out.write(tmp.read_text())
        return stats

    def body(fh: IO[str]) -> None:
        if trace:
            _write_trace_json(trace_rows(msgs, ad, stats), fh, name, stats)
        elif fmt == "csv":
            cols = signal_columns(ad.codec)
            _write_frames_csv(decode_frames(msgs, ad.codec, stats, labels=labels,
                                            nm_per_mille=nm_per_mille), fh,
                              cols if nm_per_mille is None else nm_columns(cols))
        else:
            _write_frames_json(decode_frames(msgs, ad.codec, stats, labels=labels,
                                             nm_per_mille=nm_per_mille), fh, name, stats)

    if isinstance(out, str | os.PathLike):
        with atomic_output(out) as fh:
            body(fh)
    else:
        body(out)
    return stats
