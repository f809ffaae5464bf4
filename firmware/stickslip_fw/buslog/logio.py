"""Bus log files: which formats python-can reads and writes, reading a log, atomic output.

Shared by recording (:mod:`stickslip_fw.buslog.record`), decoding
(:mod:`stickslip_fw.buslog.decode`), plotting (the simulation package's figures),
``replay`` and the demo/fault/soak harnesses. Every error is one line (:class:`LogFormatError`,
:class:`LogReadError`).
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import can

__all__ = [
    "LogFormatError",
    "LogReadError",
    "LogSkippedError",
    "LogTruncatedError",
    "atomic_output",
    "check_log_suffix",
    "iter_log",
    "one_line",
    "readable_suffixes",
    "sniff_log_suffix",
    "split_suffix",
    "writable_suffixes",
]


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


def split_suffix(path: Path) -> tuple[str, bool]:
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
    sfx, gz = split_suffix(p)
    allowed = writable_suffixes() if mode == "write" else readable_suffixes()
    verb = "record" if mode == "write" else "read"
    if sfx not in allowed or (gz and sfx in _GZIP_INCOMPATIBLE):
        raise _suffix_error(p, allowed, verb)
    return sfx


@contextlib.contextmanager
def atomic_output(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Write ``path`` through :class:`stickslip_fw.files.AtomicFile` (replacing it).

    On any exception (a full disk: OutputFileError, one line) nothing is left behind and
    ``path`` is as it was.
    """
    from stickslip_fw.files import AtomicFile

    f = AtomicFile(path, mode, force=True)
    try:
        yield f.fh
    except BaseException:
        f.abort()
        raise
    f.commit()


class LogSkippedError(LogTruncatedError):
    """Lines of a text log that look like frames but could not be read (python-can's reader
    skips them silently); ``frames`` were read, the others are counted in the message."""


#: Text log formats: a NUL byte in them means the file is not such a log.
_TEXT_SUFFIXES = (".log", ".asc", ".csv", ".trc")
#: A line of an ASC log that is meant as a CAN frame: time, channel, id, direction.
_ASC_FRAME_LIKE = re.compile(r"^\S+\s+\d+\s+\S+\s+(Rx|Tx)\b", re.IGNORECASE)


def _check_text_log(p: Path) -> None:
    """LogReadError if a text log holds NUL bytes (a file of zeros is no log)."""
    sfx, gz = split_suffix(p)
    if gz or sfx not in _TEXT_SUFFIXES:
        return
    try:
        with open(p, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        return  # the reader reports it
    if b"\x00" in head:
        raise LogReadError(f"{p.name}: not a {sfx} bus log: it holds NUL bytes "
                           f"(a text log has none)")


def _asc_skipped(p: Path) -> tuple[int, int, str]:
    """(lines, first line number, its text) of an ASC log's frame-like lines that python-can's
    reader does not take as frames."""
    from can.io.asc import ASC_MESSAGE_REGEX

    count, first, text = 0, 0, ""
    with open(p, encoding="utf-8", errors="replace") as fh:
        for i, raw in enumerate(fh, 1):
            line = raw.strip()
            if _ASC_FRAME_LIKE.match(line) and not ASC_MESSAGE_REGEX.match(line):
                count += 1
                if count == 1:
                    first, text = i, line
    return count, first, text


def iter_log(path: str | Path) -> Iterator[can.Message]:
    """Messages of any log python-can reads; LogReadError (one line) if it cannot.

    A text log with NUL bytes is refused (LogReadError); ASC lines that look like frames but
    cannot be read are counted and reported at the end (LogSkippedError, after the frames
    that could be read).
    """
    p = Path(path)
    check_log_suffix(p, mode="read")
    _check_text_log(p)
    n = 0
    try:
        reader = can.LogReader(p)
    except Exception as exc:  # python-can readers raise many kinds on corrupt input
        raise LogReadError(f"{p.name}: cannot open as a CAN log: {one_line(exc)}") from exc
    try:
        it = iter(reader)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                if isinstance(reader, can.BLFReader):
                    _check_blf_complete(p, reader, n)
                if isinstance(reader, can.ASCReader):
                    bad, line, text = _asc_skipped(p)
                    if bad:
                        raise LogSkippedError(
                            f"{p.name}: {bad} frame line{'s' if bad > 1 else ''} could not be "
                            f"read and {'were' if bad > 1 else 'was'} skipped (first: line "
                            f"{line}: {text[:48]!r}); {n} frames read", n) from None
                return
            except Exception as exc:  # python-can readers raise many kinds on corrupt input
                if n == 0:
                    raise LogReadError(f"{p.name}: {_not_a_log(p, exc)}") from exc
                raise LogReadError(
                    f"{p.name}: cannot read frame {n + 1}: {one_line(exc)}"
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
    sfx, _ = split_suffix(p)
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
    return f"not a {sfx or 'CAN'} bus log python-can can read ({one_line(exc)})"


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


def one_line(exc: BaseException) -> str:
    s = str(exc).strip()
    return (s.splitlines()[0] if s else type(exc).__name__)
