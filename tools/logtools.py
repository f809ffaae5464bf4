"""Library behind ``stickslip log``, ``decode``, ``monitor``, ``plot`` and ``tune``.

The click commands in ``cmd_log.py`` / ``cmd_tune.py`` only parse options and print; the work
is here, where it can be tested without a terminal:

- **Recording** (:class:`Recorder`, :func:`record`): python-can's own writers, picked by file
  suffix (``can.Logger`` / ``can.io.MESSAGE_WRITERS``); the recorder is a ``can.Listener``
  (usable with ``can.Notifier``) and :func:`record` is a recv loop that drains what is queued
  when asked to stop, so no received frame is lost.
- **Decoding** (:func:`iter_log`, :func:`decode_frames`, :func:`trace_rows`,
  :func:`decode_log`): any log ``can.LogReader`` reads, decoded through the project's DBC codec,
  to one row per frame or to the design's trace columns. Unknown ids, malformed payloads, error
  and remote frames are counted in :class:`DecodeStats`, never fatal. Output is atomic.
- **Monitoring** (:class:`MonitorModel`, :func:`run_monitor`): a per-wheel table model fed with
  messages and an explicit ``now``.
- **Plotting** (:func:`load_plot_data`, :func:`plot_trace`): matplotlib with the Agg backend.
- **Tuning** (:func:`tune_request`): TUNE_REQUEST / TUNE_RESPONSE with matched sequence numbers;
  parameter ids and result codes come from the DBC value tables.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import json
import math
import os
import secrets
import socket
import struct
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import can
from stickslip_fw.shell.codec import Codec, CodecError
from stickslip_fw.shell.frames import (
    CanAdapter,
    CtrlRejects,
    CtrlStatus,
    FrameError,
    Heartbeat,
    Telemetry,
    TuneRequest,
    TuneResponse,
)
from stickslip_fw.shell.trace import CONTROLLER_COLUMNS, read_trace, write_trace
from stickslip_fw.shell.trace import fmt_value as _fmt

__all__ = [
    "PLOT_SUFFIXES",
    "TRACE_COLUMNS",
    "DecodeStats",
    "DecodedFrame",
    "LogFormatError",
    "LogReadError",
    "MonitorModel",
    "PlotError",
    "Recorder",
    "TuneError",
    "TuneTimeout",
    "atomic_output",
    "check_log_suffix",
    "config_section",
    "decode_frames",
    "decode_log",
    "enlarge_rx_buffer",
    "float32_short",
    "iter_log",
    "load_plot_data",
    "plot_format",
    "plot_trace",
    "readable_suffixes",
    "record",
    "result_name",
    "run_monitor",
    "signal_columns",
    "sniff_log_suffix",
    "trace_rows",
    "tunable_names",
    "tune_request",
    "value_labels",
    "writable_suffixes",
]


# =============================================================================================
# Formats and atomic output


class LogFormatError(ValueError):
    """A log file suffix python-can cannot write (or read); ``str()`` is one line."""


class LogReadError(ValueError):
    """A log file cannot be read (corrupt, wrong format); ``str()`` is one line."""


class LogTruncatedError(LogReadError):
    """A log ended early (truncated, or its writer never finished it); ``frames`` were read."""

    def __init__(self, msg: str, frames: int) -> None:
        super().__init__(msg)
        self.frames = frames


# Formats that python-can writes but cannot read back (.txt is a pretty-printer) are refused for
# recording: a recording nobody can decode is not a recording.
_GZIP_INCOMPATIBLE = (".blf", ".db", ".mf4")


def _has_module(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


def writable_suffixes() -> list[str]:
    """Suffixes :func:`record` accepts: python-can writers whose files python-can can read."""
    from can.io.logger import MESSAGE_WRITERS
    from can.io.player import MESSAGE_READERS

    out = sorted(s for s in MESSAGE_WRITERS if s in MESSAGE_READERS)
    if ".mf4" in out and not _has_module("asammdf"):
        out.remove(".mf4")
    return out


def readable_suffixes() -> list[str]:
    """Suffixes python-can's ``LogReader`` reads (``.gz`` of text formats also)."""
    from can.io.player import MESSAGE_READERS

    out = sorted(MESSAGE_READERS)
    if ".mf4" in out and not _has_module("asammdf"):
        out.remove(".mf4")
    return out


def _split_suffix(path: Path) -> tuple[str, bool]:
    """(format suffix, gzipped) of a log path, lower case: ``a.log.gz`` -> (".log", True)."""
    sfx = [s.lower() for s in path.suffixes]
    if sfx and sfx[-1] == ".gz":
        return (sfx[-2] if len(sfx) >= 2 else ""), True
    return (sfx[-1] if sfx else ""), False


def _suffix_error(path: Path, allowed: list[str], what: str) -> LogFormatError:
    gz = ", ".join(s for s in allowed if s not in _GZIP_INCOMPATIBLE)
    return LogFormatError(
        f"{path.name}: cannot {what} this log format; use one of {', '.join(allowed)} "
        f"(or {gz} + .gz)"
    )


def check_log_suffix(path: str | Path, *, mode: str = "write") -> str:
    """Return the format suffix of ``path`` (".log", ".asc", ...) or raise LogFormatError.

    ``mode`` is "write" (recording: :func:`writable_suffixes`) or "read" (decoding).
    Opens nothing and creates nothing.
    """
    p = Path(path)
    sfx, gz = _split_suffix(p)
    allowed = writable_suffixes() if mode == "write" else readable_suffixes()
    verb = "record" if mode == "write" else "read"
    if sfx not in allowed or (gz and sfx in _GZIP_INCOMPATIBLE):
        raise _suffix_error(p, allowed, verb)
    return sfx


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp{os.getpid()}.{secrets.token_hex(3)}")


@contextlib.contextmanager
def atomic_output(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Write ``path`` through a temporary file in the same folder, renamed on success.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    p = Path(path)
    tmp = _tmp_name(p)
    kw: dict[str, Any] = {"newline": ""} if "b" not in mode else {}
    try:
        with open(tmp, mode, **kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


# =============================================================================================
# Recording


def enlarge_rx_buffer(bus: can.BusABC, size: int = 4 << 20) -> int | None:
    """Best effort: raise the kernel receive buffer of a socket-based bus (udp_multicast,
    socketcan) to ``size`` bytes so a burst does not overflow it while we write.

    Returns the buffer size the kernel reports, or None when the bus has no socket (virtual).
    """
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, OSError, ValueError):
        return None
    if not isinstance(fd, int) or fd < 0:
        return None
    try:
        s = socket.socket(fileno=os.dup(fd))
    except OSError:
        return None
    try:
        with contextlib.suppress(OSError):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)
        return int(s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
    except OSError:
        return None
    finally:
        s.close()  # closes our duplicate only


class Recorder(can.Listener):
    """A ``can.Listener`` writing every message to a python-can log chosen by suffix.

    Counts what it wrote in :attr:`count`. ``stop()`` flushes and closes the file and is
    idempotent (python-can's BLF writer's own ``stop()`` is not); it is safe to call from another
    thread than the one delivering messages (a lock serialises them). A context manager.

    The suffix is checked before the file is created (LogFormatError).
    """

    def __init__(self, path: str | Path, **writer_kwargs: Any) -> None:
        self.path = Path(path)
        check_log_suffix(self.path, mode="write")
        self._lock = threading.Lock()
        self._writer: can.io.generic.MessageWriter | None = can.Logger(self.path, **writer_kwargs)
        # BLF stores the channel as a uint16 parsed from the channel name's digits
        # (can.util.channel2int): "vcan0" -> 0, but a virtual channel "run-20250101" would not
        # fit and make the writer raise. Such frames are written with the default channel.
        self._blf = isinstance(self._writer, can.BLFWriter)
        self.count = 0
        self.error_frames = 0

    @property
    def stopped(self) -> bool:
        return self._writer is None

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            w = self._writer
            if w is None:
                return  # stopped: late deliveries from a Notifier are ignored
            if self._blf and msg.channel is not None:
                ch = can.util.channel2int(msg.channel)
                if ch is not None and not 0 <= ch < 0xFFFF:
                    msg = copy.copy(msg)
                    msg.channel = None
            w.on_message_received(msg)
            self.count += 1
            if msg.is_error_frame:
                self.error_frames += 1

    def stop(self) -> None:
        """Flush and close the log file; idempotent."""
        with self._lock:
            w, self._writer = self._writer, None
        if w is not None:
            w.stop()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def record(
    bus: can.BusABC,
    path: str | Path,
    stop_event: threading.Event,
    *,
    duration: float | None = None,
    max_frames: int | None = None,
    poll: float = 0.05,
    drain_timeout: float = 0.05,
    on_frame: Callable[[int], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
    force: bool = True,
    stats: dict[str, Any] | None = None,
) -> int:
    """Record ``bus`` to ``path`` until ``stop_event`` is set, ``duration`` [s] has passed or
    ``max_frames`` frames were written; returns the number of frames written.

    When stopped by the event, frames already queued on the bus or still in flight are written
    too (until the bus has been quiet for ``drain_timeout`` [s], at most ``20 * drain_timeout``
    on a bus that never goes quiet), so a logger stopped after its senders has every frame
    they sent. The file is flushed
    and closed on return, also on an exception. ``on_frame(count)`` is called after each frame
    (keep it cheap). Does not install signal handlers: the caller sets ``stop_event``.

    The log is written to a temporary file beside ``path`` and moved into place when done
    (atomic; ``force`` False: refuse an existing ``path``, never follow a symlink). A receive
    error is counted and the recording goes on. ``stats`` (if given) gets ``recv_errors`` and
    ``kernel_drops`` (datagrams the kernel dropped because the receive buffer was full, for
    socket buses where /proc tells; None otherwise).
    """
    from stickslip_fw.shell.files import check_target
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"max_frames: must be >= 1, got {max_frames}")
    if duration is not None and not duration > 0:
        raise ValueError(f"duration: must be > 0, got {duration}")
    final = check_target(path, force)
    tmp = final.with_name(f".{final.name.split('.')[0]}.{os.getpid()}.{secrets.token_hex(3)}"
                          f".part{''.join(final.suffixes)}")
    rec = Recorder(tmp)
    st = stats if stats is not None else {}
    st.update(recv_errors=0, kernel_drops=None)
    drops0 = socket_drops(bus)
    errors_in_row = [0]

    def recv(timeout: float) -> can.Message | None:
        try:
            m = bus.recv(timeout)
        except (can.CanError, OSError):
            st["recv_errors"] += 1
            errors_in_row[0] += 1
            if errors_in_row[0] > 10:
                time.sleep(min(timeout, 0.01))
            return None
        errors_in_row[0] = 0
        return m

    def take(msg: can.Message) -> bool:
        """Write one frame; True when ``max_frames`` is reached."""
        rec.on_message_received(msg)
        if on_frame is not None:
            on_frame(rec.count)
        return max_frames is not None and rec.count >= max_frames

    deadline = None if duration is None else clock() + duration
    try:
        while not stop_event.is_set():
            timeout = poll
            if deadline is not None:
                left = deadline - clock()
                if left <= 0:
                    return rec.count
                timeout = min(poll, left)
            msg = recv(timeout)
            if msg is not None and take(msg):
                return rec.count
        # stopped from outside: drain what is queued / in flight
        end = clock() + max(drain_timeout, 0.0) * 20  # hard bound on a bus that never idles
        while clock() < end:
            msg = recv(drain_timeout)
            if msg is None or take(msg):
                break
        return rec.count
    finally:
        rec.stop()
        drops1 = socket_drops(bus)
        if drops0 is not None and drops1 is not None:
            st["kernel_drops"] = drops1 - drops0
        try:
            if force:
                os.replace(tmp, final)
            else:
                os.link(tmp, final)
                os.unlink(tmp)
        except OSError:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise


def socket_drops(bus: can.BusABC) -> int | None:
    """Datagrams the kernel dropped on this bus's socket (receive buffer full), from the
    ``drops`` column of /proc/net/udp{,6}; None where that cannot be told (virtual, socketcan).
    """
    try:
        fd = bus.fileno()
    except (NotImplementedError, AttributeError, OSError, ValueError):
        return None
    if not isinstance(fd, int) or fd < 0:
        return None
    try:
        link = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        return None
    if not link.startswith("socket:["):
        return None
    inode = link[8:-1]
    return udp_drops(inode)


def udp_drops(inode: str | None = None, port: int | None = None) -> int | None:
    """Sum of the ``drops`` column of /proc/net/udp{,6} for a socket inode, or for every
    socket bound to ``port`` (this network namespace); None if /proc does not tell."""
    total, found = 0, False
    for name in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(name, encoding="ascii") as f:
                lines = f.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) < 13:
                continue
            if inode is not None and cols[9] != inode:
                continue
            if port is not None and int(cols[1].rsplit(":", 1)[1], 16) != port:
                continue
            found = True
            total += int(cols[-1])
    return total if found else None


# =============================================================================================
# Reading and decoding


def iter_log(path: str | Path) -> Iterator[can.Message]:
    """Messages of any log python-can reads; LogReadError (one line) if it cannot."""
    p = Path(path)
    check_log_suffix(p, mode="read")
    n = 0
    try:
        reader = can.LogReader(p)
    except Exception as exc:  # python-can readers raise many kinds on corrupt input
        raise LogReadError(f"{p.name}: cannot open as a CAN log: {_one_line(exc)}") from exc
    try:
        it = iter(reader)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                if isinstance(reader, can.BLFReader):
                    _check_blf_complete(p, reader, n)
                return
            except Exception as exc:  # python-can readers raise many kinds on corrupt input
                if n == 0:
                    raise LogReadError(f"{p.name}: {_not_a_log(p, exc)}") from exc
                raise LogReadError(
                    f"{p.name}: cannot read frame {n + 1}: {_one_line(exc)}"
                ) from exc
            n += 1
            yield msg
    finally:
        with contextlib.suppress(Exception):
            reader.stop()


def _check_blf_complete(p: Path, reader: can.BLFReader, n: int) -> None:
    """LogTruncatedError if a BLF was cut short or never finished by its writer.

    The writer finalises the header at the end (file size, object count); a file whose header
    still holds the initial placeholder, that is shorter than the header says, or that holds
    fewer frames than the header counts, is incomplete.
    """
    from can.io.blf import FILE_HEADER_SIZE

    try:
        size = os.path.getsize(p)
    except OSError:
        return
    declared = int(getattr(reader, "file_size", 0))
    count = int(getattr(reader, "object_count", 0))
    why = None
    if declared <= FILE_HEADER_SIZE and size > FILE_HEADER_SIZE:
        why = "its writer never finished it (header not finalised)"
    elif size < declared:
        why = f"{size} of {declared} bytes"
    elif n < count:
        why = f"{n} of {count} frames"
    elif getattr(reader, "_tail", b""):
        why = "it ends inside a frame"
    if why is not None:
        raise LogTruncatedError(f"{p.name}: truncated log ({why}); {n} frames read", n)


#: First line of a python-can CSV log (``can.CSVWriter``).
_PYCAN_CSV_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"


def _not_a_log(p: Path, exc: BaseException) -> str:
    """Why the first frame of ``p`` could not be read, in words a user can act on."""
    sfx, _ = _split_suffix(p)
    if sfx == ".csv":
        try:
            with open(p, encoding="utf-8", errors="replace") as fh:
                head = fh.readline().strip()
        except OSError:
            head = ""
        if head.startswith("t,wheel"):
            return ("not a bus log but a trace CSV (from sim, decode --trace or the daemon); "
                    "decode reads bus logs, `stickslip plot` draws traces")
        if head != _PYCAN_CSV_HEADER:
            return (f"not a bus log: a python-can CSV log starts with the header "
                    f"{_PYCAN_CSV_HEADER!r}, this one with {head[:40]!r}")
    return f"not a {sfx or 'CAN'} bus log python-can can read ({_one_line(exc)})"


def sniff_log_suffix(head: bytes) -> str | None:
    """The log format suffix (".blf", ".log", ...) that the first bytes of a log look like.

    Used for logs without a file name (standard input). ``None`` if nothing matches.
    """
    import gzip
    import io
    import zlib

    if head[:2] == b"\x1f\x8b":
        try:
            inner = gzip.GzipFile(fileobj=io.BytesIO(head)).read(4096)
        except (OSError, EOFError, zlib.error):
            inner = b""
        sfx = sniff_log_suffix(inner) if inner else None
        return f"{sfx}.gz" if sfx is not None and sfx not in _GZIP_INCOMPATIBLE else None
    if head.startswith(b"LOGG"):
        return ".blf"
    if head.startswith(b"SQLite format 3\x00"):
        return ".db"
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
    first = next((ln.strip() for ln in text.splitlines() if ln.strip()), "")
    if first.startswith(_PYCAN_CSV_HEADER):
        return ".csv"
    if first.startswith("("):
        return ".log"
    if first.lower().startswith(("date ", "base ")):
        return ".asc"
    if first.startswith(";"):
        return ".trc"
    return None


def _one_line(exc: BaseException) -> str:
    s = str(exc).strip()
    return (s.splitlines()[0] if s else type(exc).__name__)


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
    if type(msg.arbitration_id) is not int or not isinstance(msg.data, bytes | bytearray):
        stats.malformed += 1
        return None
    if msg.is_error_frame:
        stats.error_frames += 1
        return None
    if msg.is_remote_frame:
        stats.remote_frames += 1
        return None
    fc = None if msg.is_extended_id else codec.by_id(msg.arbitration_id)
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


def decode_frames(
    messages: Iterable[can.Message], codec: Codec, stats: DecodeStats | None = None,
    *, labels: bool = True,
) -> Iterator[DecodedFrame]:
    """Decode messages through the DBC; what cannot be decoded is counted in ``stats``.

    With ``labels`` a signal that has a value table in the DBC gets its label
    (``mode`` = "TORQUE", not 0); a value the table does not name stays a number.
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
) -> DecodeStats:
    """Decode the log ``path`` into ``out`` (a path, written atomically, or a text stream).

    ``fmt`` "csv" or "json". Without ``trace``: one row per decoded frame (``t`` relative to the
    first frame, ``id`` as hex, ``name``, then every DBC signal as a column, empty where the
    frame has no such signal; JSON: objects with a ``signals`` mapping). With ``trace``: the
    trace columns (:data:`TRACE_COLUMNS`; CSV through ``stickslip_fw.shell.trace.write_trace``).
    ``labels``: value-table signals as their DBC labels (frame rows). ``source_name``: the name
    recorded in the JSON (default: the file name).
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
            _write_frames_csv(decode_frames(msgs, ad.codec, stats, labels=labels), fh,
                              signal_columns(ad.codec))
        else:
            _write_frames_json(decode_frames(msgs, ad.codec, stats, labels=labels), fh, name,
                               stats)

    if isinstance(out, str | os.PathLike):
        with atomic_output(out) as fh:
            body(fh)
    else:
        body(out)
    return stats


# =============================================================================================
# Monitor


@dataclass
class _WheelSeen:
    telemetry: Telemetry | None = None
    seen: float | None = None  # monitor clock of the last telemetry [s]
    frames: int = 0
    rate: float = 0.0  # [Hz] smoothed telemetry rate
    drive_state: int | None = None
    drive_seen: float | None = None


class MonitorModel:
    """Per-wheel view of CTRL_TELEMETRY (+ heartbeats) and the loop's CTRL_STATUS.

    Feed it messages with the monitor's own clock (``now`` [s], e.g. ``time.monotonic()`` at
    receipt; the frames' timestamps come from different clocks on different buses); ask for
    :meth:`rows` or :meth:`render` at any ``now``. A wheel whose last telemetry is older than
    ``stale_after`` [s] is marked OLD. Other frames are ignored; undecodable ones are counted.
    """

    COLUMNS = ("wheel", "kind", "omega", "alpha_hat", "state", "torque", "slip", "stale", "safe",
               "limit", "drive", "rate", "age")

    def __init__(self, adapter: CanAdapter, stale_after: float = 0.1) -> None:
        self.adapter = adapter
        self.stale_after = stale_after
        self.wheels: dict[int, _WheelSeen] = {n: _WheelSeen() for n in adapter.nodes}
        self.status: CtrlStatus | None = None
        self.status_seen: float | None = None
        self.frames = 0
        self.unknown = 0
        self.malformed = 0
        self.recv_errors = 0
        self.rejects: CtrlRejects | None = None
        tel = next(iter(adapter.telemetry.values())).name
        self._state_names = {v: k for k, v in adapter.choices(tel, "ramp_state").items()}
        self._kind_names = {v: k.lower() for k, v in adapter.choices(tel, "ctrl_kind").items()}
        hb = next(iter(adapter.heartbeat.values())).name
        self._drive_names = {v: k for k, v in adapter.choices(hb, "drive_state").items()}
        self._tel_ids = {fc.frame_id for fc in adapter.telemetry.values()}
        self._hb_ids = {fc.frame_id for fc in adapter.heartbeat.values()}
        self._status_id = adapter.status.frame_id
        self._rejects_id = adapter.rejects.frame_id

    def feed(self, msg: can.Message, now: float) -> None:
        """Take one received message at monitor time ``now`` [s]. Never raises."""
        try:
            self._feed(msg, now)
        except Exception:  # whatever arrives, the monitor keeps running
            self.malformed += 1

    def _feed(self, msg: can.Message, now: float) -> None:
        self.frames += 1
        if type(msg.arbitration_id) is not int:
            self.malformed += 1
            return
        fid = msg.arbitration_id
        if fid == self._rejects_id:
            f = self.adapter.from_message(msg)
            if isinstance(f, CtrlRejects):
                self.rejects = f
            return
        if fid not in self._tel_ids and fid not in self._hb_ids and fid != self._status_id:
            if self.adapter.kind_of(fid) is None or msg.is_extended_id:
                self.unknown += 1
            return
        try:
            f = self.adapter.from_message(msg)
        except FrameError as exc:
            if exc.kind == "malformed":
                self.malformed += 1
            else:
                self.unknown += 1
            return
        if isinstance(f, Telemetry):
            w = self.wheels.setdefault(f.node, _WheelSeen())
            if w.seen is not None and now > w.seen:
                inst = 1.0 / (now - w.seen)
                w.rate = inst if w.frames < 2 else 0.9 * w.rate + 0.1 * inst
            w.telemetry, w.seen = f, now
            w.frames += 1
        elif isinstance(f, Heartbeat):
            w = self.wheels.setdefault(f.node, _WheelSeen())
            w.drive_state, w.drive_seen = f.state, now
        elif isinstance(f, CtrlStatus):
            self.status, self.status_seen = f, now

    def rows(self, now: float) -> list[dict[str, Any]]:
        """One dict per wheel (keys :attr:`COLUMNS`); values are None when never seen."""
        out = []
        for n in sorted(self.wheels):
            w = self.wheels[n]
            t = w.telemetry
            age = None if w.seen is None else max(now - w.seen, 0.0)
            row: dict[str, Any] = dict.fromkeys(self.COLUMNS)
            row["wheel"] = n
            row["age"] = age
            row["old"] = age is None or age > self.stale_after
            row["drive"] = (None if w.drive_state is None
                            else self._drive_names.get(w.drive_state, str(w.drive_state)))
            if t is not None:
                row.update(
                    kind=self._kind_names.get(t.kind, str(t.kind)), omega=t.omega,
                    alpha_hat=t.alpha_hat,
                    state=None if t.ramp_state == 0 else self._state_names.get(
                        t.ramp_state, str(t.ramp_state)),
                    torque=t.torque, slip=t.slip, stale=t.stale, safe=t.safe, limit=t.limit,
                    rate=w.rate,
                )
            out.append(row)
        return out

    def render(self, now: float) -> str:
        """The table as plain text (no ANSI), a header, one line per wheel, a status line."""
        def flag(v: bool | None, label: str) -> str:
            return "-" if v is None else (label if v else ".")

        hdr = (f"{'wheel':>5} {'kind':<8} {'omega':>8} {'alpha_hat':>9} {'state':<10} "
               f"{'torque':>7} {'slip':<4} {'stale':<5} {'safe':<4} {'limit':<5} "
               f"{'drive':<15} {'rate':>6} {'age':>8}")
        lines = [hdr]
        for r in self.rows(now):
            seen = r["kind"] is not None
            age = "never" if r["age"] is None else f"{r['age']:.2f}s"
            if r["age"] is not None and r["old"]:
                age += " OLD"
            omega = f"{r['omega']:.3f}" if seen else "-"
            alpha = f"{r['alpha_hat']:.2f}" if seen else "-"
            torque = f"{r['torque']:.3f}" if seen else "-"
            rate = f"{r['rate']:.0f}Hz" if seen else "-"
            lines.append(
                f"{r['wheel']:>5} {r['kind'] or '-':<8} {omega:>8} {alpha:>9} "
                f"{r['state'] or '-':<10} {torque:>7} "
                f"{flag(r['slip'], 'SLIP'):<4} {flag(r['stale'], 'STALE'):<5} "
                f"{flag(r['safe'], 'SAFE'):<4} {flag(r['limit'], 'LIM'):<5} "
                f"{r['drive'] or '-':<15} {rate:>6} {age:>8}"
            )
        lines.append(self.status_line(now))
        return "\n".join(lines)

    def status_line(self, now: float) -> str:
        s = self.status
        counts = (f"frames {self.frames}, unknown {self.unknown}, malformed {self.malformed}")
        r = self.rejects
        if r is not None:
            counts += (f" | controller rejects: malformed {r.malformed}, unknown {r.unknown}, "
                       f"error {r.error_frames}, feedback {r.feedback}, foreign {r.foreign}, "
                       f"tuning {r.tuning}, bus {r.bus_errors}")
            if r.drive_mismatch:
                bad = [str(n + 1) for n in range(6) if r.drive_mismatch >> n & 1]
                counts += f", drives not as commanded: {','.join(bad)}"
            if r.foreign_seen:
                counts += ", SECOND CONTROLLER SEEN"
            if r.safe_stop:
                counts += ", SAFE STOP"
        if s is None or self.status_seen is None:
            return f"loop: no CTRL_STATUS yet | {counts}"
        age = max(now - self.status_seen, 0.0)
        old = " OLD" if age > self.stale_after else ""
        return (f"loop: lateness {s.lateness_us} us, compute {s.compute_us} us, overruns "
                f"{s.overruns}, dropped {s.dropped}, age {age:.2f}s{old} | {counts}")


def run_monitor(
    bus: can.BusABC,
    model: MonitorModel,
    draw: Callable[[str], None],
    *,
    refresh: float = 0.1,
    duration: float | None = None,
    stop_event: threading.Event | None = None,
    once: bool = False,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Feed ``model`` from ``bus`` and call ``draw(model.render(now))`` every ``refresh`` [s]
    until ``duration`` [s] passed or ``stop_event`` is set. ``once``: draw only at the end.
    """
    stop = stop_event if stop_event is not None else threading.Event()
    start = clock()
    end = None if duration is None else start + duration
    next_draw = start + refresh
    while not stop.is_set():
        now = clock()
        if end is not None and now >= end:
            break
        if not once and now >= next_draw:
            draw(model.render(now))
            next_draw = max(next_draw + refresh, now)
        limit = end if once and end is not None else next_draw
        if end is not None:
            limit = min(limit, end)
        try:
            msg = bus.recv(max(min(limit - now, refresh), 0.0))
        except (can.CanError, OSError):
            model.recv_errors += 1
            time.sleep(min(refresh, 0.01))
            continue
        if msg is not None:
            model.feed(msg, clock())
    draw(model.render(clock()))


# =============================================================================================
# Plotting


class PlotError(ValueError):
    """Nothing to plot / bad selection; ``str()`` is one line."""


_PLOT_QUANTITIES = (("torque", "torque [Nm]"), ("omega", "omega [rad/s]"),
                    ("alpha_hat", "alpha_hat [rad/s^2]"), ("state", "ramp state"))
#: Plant truth of a simulated trace: traction against the friction band [N].
PLANT_BAND_COLUMNS = ("traction", "mu_s_n", "mu_k_n")
#: Image formats :func:`plot_trace` writes, by suffix.
PLOT_SUFFIXES = (".png", ".svg", ".pdf")
_LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1)))


def plot_format(path: str | Path) -> str:
    """The image format of ``path`` by its suffix (png, svg, pdf); PlotError otherwise."""
    sfx = Path(path).suffix.lower()
    if sfx not in PLOT_SUFFIXES:
        raise PlotError(f"{Path(path).name}: cannot tell the image format; name it "
                        f"{', '.join(PLOT_SUFFIXES)}")
    return sfx[1:]


def _groups(data: dict[str, list[float]], idx: dict[int, list[int]],
            keys: Sequence[str]) -> list[list[int]]:
    """Wheels whose series are identical in ``keys`` (drawn once, labelled together)."""
    out: list[tuple[tuple[Any, ...], list[int]]] = []
    for w, ii in idx.items():
        if not ii:
            continue
        sig = tuple(tuple(round(data[k][i], 9) if math.isfinite(data[k][i]) else None
                          for i in ii) for k in keys)
        for s, ws in out:
            if s == sig:
                ws.append(w)
                break
        else:
            out.append((sig, [w]))
    return [ws for _, ws in out]


def _label(ws: Sequence[int]) -> str:
    return (f"wheel {ws[0]}" if len(ws) == 1
            else f"wheels {', '.join(map(str, ws))} (identical)")


def _is_trace_csv(path: Path) -> bool:
    with open(path, newline="") as f:
        header = next(csv.reader(f), [])
    return {"t", "wheel", "torque"} <= set(header)


def load_plot_data(path: str | Path, adapter: CanAdapter | None = None) -> dict[str, list[float]]:
    """Columns t, wheel, omega, alpha_hat, state, torque (floats; state NaN for PID wheels)
    from a trace CSV (design's trace columns) or from any python-can bus log (reconstructed
    from CTRL_TELEMETRY as ``stickslip decode --trace`` does).
    """
    p = Path(path)
    sfx, _ = _split_suffix(p)
    cols = ("t", "wheel", "omega", "alpha_hat", "state", "torque")
    if sfx == ".csv" and _is_trace_csv(p):
        raw = read_trace(p)
        missing = [c for c in cols if c not in raw]
        if missing:
            raise PlotError(f"{p.name}: trace CSV lacks columns {', '.join(missing)}")

        def num(s: str) -> float:
            try:
                return float(s) if s != "" else math.nan
            except ValueError:
                raise PlotError(f"{p.name}: not a number: {s!r}") from None

        data = {c: [num(v) for v in raw[c]] for c in cols}
        for extra in ("slip", *PLANT_BAND_COLUMNS):  # plant truth of a simulated trace
            if extra in raw:
                data[extra] = [num(v) for v in raw[extra]]
        return data
    ad = adapter if adapter is not None else CanAdapter()
    data = {c: [] for c in (*cols, "slip")}
    si = TRACE_COLUMNS.index("slip")
    for r in trace_rows(iter_log(p), ad):
        for i, c in enumerate(cols):
            v = r[i]
            fv = float(v)  # type: ignore[arg-type]
            data[c].append(math.nan if c == "state" and fv == 0 else fv)
        data["slip"].append(float(r[si]))  # type: ignore[arg-type]
    return data


def plot_trace(
    data: dict[str, list[float]],
    out: str | Path,
    *,
    wheels: Sequence[int] | None = None,
    t0: float | None = None,
    t1: float | None = None,
    title: str | None = None,
) -> list[int]:
    """Draw torque / omega / alpha_hat / ramp state over time into ``out`` (PNG, SVG or PDF by
    its suffix), atomically: one subplot per quantity, one line per wheel (colour and line
    style per wheel; wheels with identical data drawn once and labelled together);
    slip-flagged ticks marked on alpha_hat. A panel with no data (alpha_hat and ramp state
    of PID-only runs) is left out and the title says so; with the plant truth of a simulated
    trace (traction, mu_s_n, mu_k_n) the first panel is the traction against the friction
    band. Returns the wheels drawn. PlotError if the selection is empty.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    if t0 is not None and t1 is not None and t1 <= t0:
        raise PlotError(f"--t1 ({t1}) must be > --t0 ({t0})")
    t, wh = data["t"], data["wheel"]
    present = sorted({int(w) for w in wh})
    if not present:
        raise PlotError("no controller telemetry (CTRL_TELEMETRY after a SYNC) in the input")
    chosen = present if wheels is None else [w for w in wheels if w in present]
    if wheels is not None:
        absent = [w for w in wheels if w not in present]
        if absent:
            raise PlotError(f"no data for wheel(s) {', '.join(map(str, absent))}; "
                            f"present: {', '.join(map(str, present))}")
    idx: dict[int, list[int]] = {w: [] for w in chosen}
    for i, (ti, wi) in enumerate(zip(t, wh, strict=True)):
        w = int(wi)
        if w in idx and (t0 is None or ti >= t0) and (t1 is None or ti <= t1):
            idx[w].append(i)
    if not any(idx.values()):
        raise PlotError(f"no samples in the time window [{t0}, {t1}]")
    fmt = plot_format(out)

    def has_data(q: str) -> bool:
        vals = [data[q][i] for ii in idx.values() for i in ii] if q in data else []
        return any(math.isfinite(v) and v != 0.0 for v in vals)

    quantities = [(q, lab) for q, lab in _PLOT_QUANTITIES
                  if q in ("torque", "omega") or has_data(q)]
    band = all(c in data for c in PLANT_BAND_COLUMNS) and has_data("mu_s_n")
    left_out = [lab.split(" [")[0] for q, lab in _PLOT_QUANTITIES
                if (q, lab) not in quantities]
    keys = [q for q, _ in quantities] + (["traction"] if band else [])
    groups = _groups(data, idx, keys)
    n_panels = len(quantities) + (1 if band else 0)
    fig, grid = plt.subplots(n_panels, 1, sharex=True, figsize=(10, 2.3 * n_panels + 0.8),
                             squeeze=False)
    axes = list(grid[:, 0])
    colors = [f"C{i}" for i in range(10)]  # matplotlib's default cycle (tab10)
    try:
        slip = data.get("slip")
        for gi, ws in enumerate(groups):
            ii = idx[ws[0]]
            style = {"color": colors[(ws[0] - 1) % 10],
                     "linestyle": _LINESTYLES[gi % len(_LINESTYLES)],
                     "linewidth": 1.1, "label": _label(ws)}
            xs = [t[i] for i in ii]
            row = 0
            if band:
                ax = axes[0]
                ax.plot(xs, [data["traction"][i] for i in ii], **style)
                if gi == 0 or len(groups) <= 2:
                    lo = [data["mu_k_n"][i] for i in ii]
                    hi = [data["mu_s_n"][i] for i in ii]
                    ax.fill_between(xs, lo, hi, color=style["color"], alpha=0.12,
                                    label=f"[mu_k N, mu_s N] {_label(ws)}")
                row = 1
            for ax, (q, _lab) in zip(axes[row:], quantities, strict=True):
                ys = [data[q][i] for i in ii]
                if q == "state":
                    ax.step(xs, ys, where="post", **style)
                else:
                    ax.plot(xs, ys, **style)
                if q == "alpha_hat" and slip is not None:
                    sx = [t[i] for i in ii if slip[i] > 0]
                    sy = [data[q][i] for i in ii if slip[i] > 0]
                    if sx:
                        ax.plot(sx, sy, "o", markersize=2.5, color=style["color"])
        ylabels = (["traction T [N]"] if band else []) + [lab for _, lab in quantities]
        for ax, lab in zip(axes, ylabels, strict=True):
            ax.set_ylabel(lab)
            ax.grid(True, alpha=0.3)
        if band:
            axes[0].set_title("traction against the friction band [mu_k N, mu_s N] "
                              "(plant truth)", fontsize="small")
        if any(q == "state" for q, _ in quantities):
            axes[-1].set_yticks([2, 3], ["2 dec", "3 inc"])
        axes[-1].set_xlabel("t [s]")
        axes[0].legend(loc="upper right", fontsize="small", ncol=min(len(groups), 3))
        head = title or ""
        if left_out:
            head += (" " if head else "") + f"(no {' or '.join(left_out)}: PID wheels only)"
        if head:
            fig.suptitle(head)
        fig.tight_layout()
        p = Path(out)
        tmp = _tmp_name(p)
        try:
            fig.savefig(tmp, format=fmt, dpi=100)
            os.replace(tmp, p)
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
    finally:
        plt.close(fig)
    return [w for w, ii in idx.items() if ii]


# =============================================================================================
# Tuning


class TuneError(Exception):
    """A tuning exchange failed locally (bad name/wheel/value) or on the bus; one line."""


class TuneTimeout(TuneError):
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
    from stickslip_fw.shell.node import PID_TUNABLE, TRACTION_TUNABLE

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
    value refused locally (nothing is sent), TuneTimeout when no matching answer arrives.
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
    if not (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value)):
        raise TuneError(f"value {value!r}: must be a finite number")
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
        raise TuneError(f"cannot send TUNE_REQUEST: {_one_line(exc)}") from None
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
        if m is None or type(m.arbitration_id) is not int or m.arbitration_id != resp_id \
                or m.is_extended_id:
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
    raise TuneTimeout(f"no answer to {label} {name} within {timeout:g} s on {where} "
                      "(is the daemon running?)")

