"""The one atomic writer of every output: traces, logs, summaries, plots, configs.

Every file this project writes goes through :class:`AtomicFile` (or :func:`write_atomic`,
:func:`write_via`, :func:`replace_atomic`, built on it):

* :func:`check_target` (call it before any long work): the target must not be a symlink (we
  never follow one silently), must not be a folder, and must not exist unless ``force``;
* the data goes to a temporary file in the same folder, created with ``O_EXCL | O_NOFOLLOW``;
  :meth:`AtomicFile.write` buffers whole *records* (a trace tick, a log line) and writes them
  with ``os.write``, so the writer always knows which records are on the disk;
* :meth:`AtomicFile.commit` flushes, fsyncs and moves it into place: without ``force`` with
  ``link()`` + ``unlink()`` (fails if the target appeared meanwhile: nothing is overwritten),
  with ``force`` with ``rename()`` (replaces a regular file; a symlink that appeared meanwhile
  is replaced itself, its target is never written);
* :meth:`AtomicFile.abort` removes the temporary file.

When a write fails (ENOSPC, EIO): with ``partial=True`` (traces, logs) the file is cut back to
the last whole record, :attr:`AtomicFile.error` says what happened in one line,
:attr:`AtomicFile.records` counts the records that really landed, and :meth:`commit` still
moves what landed into place (nothing landed: nothing is committed); without ``partial``
(summaries, figures, configs) :meth:`commit` removes the temporary file and raises
:class:`OutputFileError`. Either way no temporary file is ever left behind.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, NoReturn

__all__ = ["AtomicFile", "OutputFileError", "check_target", "replace_atomic", "write_atomic",
           "write_via"]


class OutputFileError(OSError):
    """An output file cannot (or must not) be written; ``str()`` is one line."""

    def __str__(self) -> str:
        return " ".join(str(self.strerror or super().__str__()).split())


def check_target(path: str | Path, force: bool = False) -> Path:
    """Refuse a symlink, a folder, a missing folder, or (without ``force``) an existing file."""
    p = Path(path)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputFileError(errno.EINVAL, f"{p}: cannot check: {exc.strerror}") from None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise OutputFileError(errno.ELOOP, f"{p} is a symlink; refusing to follow it "
                                  "(name the real file)")
        if stat.S_ISDIR(st.st_mode):
            raise OutputFileError(errno.EISDIR, f"{p} is a folder")
        if not force:
            raise OutputFileError(errno.EEXIST, f"{p} exists; refusing to overwrite it "
                                  "(use --force)")
        if not stat.S_ISREG(st.st_mode):
            raise OutputFileError(errno.EINVAL, f"{p} exists and is not a regular file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputFileError(errno.ENOENT, f"folder {parent} does not exist")
    return p


class _Stream:
    """A minimal writable file object over an :class:`AtomicFile` (for csv, json, print)."""

    def __init__(self, af: AtomicFile) -> None:
        self._af = af

    def write(self, data: Any) -> int:
        self._af.write(data)
        return len(data)

    def flush(self) -> None:
        """Nothing: the data is written at :meth:`AtomicFile.commit` (or when buffered)."""

    def writable(self) -> bool:
        return True

    @property
    def closed(self) -> bool:
        return self._af.done


class AtomicFile:
    """A new output file; see the module docstring.

    ``mode`` "w" (text, ``encoding``) or "wb"; ``buffering`` [bytes] is how much is kept
    before it is written; ``partial``: keep the whole records written before a failure;
    ``suffix``: appended to the temporary name (a writer that picks its format by suffix);
    ``open_file`` False: the temporary file is created empty and closed, for a writer that
    opens :attr:`tmp` by name (then :meth:`commit` keeps or drops it as written).
    ``fh`` is a file object over :meth:`write`. ``raw_write`` (``os.write``) may be replaced
    (tests inject a full disk).
    """

    def __init__(self, path: str | Path, mode: str = "w", *, force: bool = False,
                 buffering: int = -1, encoding: str | None = "utf-8", partial: bool = False,
                 suffix: str = "", open_file: bool = True) -> None:
        self.path = check_target(path, force)
        self.force = force
        self.partial = partial
        self.binary = "b" in mode
        self.encoding = encoding or "utf-8"
        self.bufsize = buffering if buffering > 0 else 1 << 16
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.{secrets.token_hex(4)}"
                                       f".tmp{suffix}")
        self.raw_write: Callable[[int, Any], int] = os.write
        self.records = 0  # records on the disk (whole ones)
        self.landed = 0  # bytes on the disk (whole records)
        self.error: OutputFileError | None = None
        self._buf: list[bytes] = []
        self._marks: list[tuple[int, int]] = []  # (end offset in the buffer, records)
        self._pending = 0
        self._fd: int | None = None
        self.done = False
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(
            os, "O_CLOEXEC", 0)
        try:
            fd = os.open(self.tmp, flags, 0o644)
        except OSError as exc:
            raise OutputFileError(exc.errno or errno.EIO,
                                  f"{self.path}: cannot create: {exc.strerror}") from None
        if open_file:
            self._fd = fd
        else:
            os.close(fd)
        self.fh: IO[Any] = _Stream(self)  # type: ignore[assignment]

    def _unlink_tmp(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.tmp)

    def write(self, data: str | bytes, records: int = 1) -> None:
        """Buffer one record (``records`` rows in it); written when the buffer is full.

        After a failure every further write raises the same :class:`OutputFileError`.
        """
        if self.error is not None:
            raise self.error
        if self._fd is None:
            raise OutputFileError(errno.EBADF, f"{self.path}: not open for writing")
        b = data.encode(self.encoding) if isinstance(data, str) else bytes(data)
        self._buf.append(b)
        self._pending += len(b)
        self._marks.append((self._pending, records))
        if self._pending >= self.bufsize:
            self.flush()

    def flush(self) -> None:
        """Write what is buffered; on failure cut back to the last whole record and raise."""
        if self._fd is None or not self._buf:
            return
        data = memoryview(b"".join(self._buf))
        marks = self._marks
        self._buf, self._marks, self._pending = [], [], 0
        done = 0
        try:
            while done < len(data):
                n = self.raw_write(self._fd, data[done:])
                if n <= 0:
                    raise OSError(errno.EIO, "write made no progress")
                done += n
        except OSError as exc:
            good = recs = 0
            for end, r in marks:
                if end > done:
                    break
                good, recs = end, recs + r
            self.landed += good
            self.records += recs
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, self.landed)  # no half record
            kept = (f"{self.records} records ({self.landed} bytes) were written"
                    if self.partial else "nothing was written")
            self.error = OutputFileError(
                exc.errno or errno.EIO, f"{self.path}: write failed ({exc.strerror or exc}); "
                f"{kept}")
            raise self.error from None
        self.landed += done
        self.records += sum(r for _, r in marks)

    def keep_lines(self) -> None:
        """For a file written by name (``open_file`` False): cut it back to its last newline
        (a writer that failed mid-line); ``landed`` is then its size."""
        with contextlib.suppress(OSError), open(self.tmp, "rb+") as f:
            data = f.read()
            cut = data.rfind(b"\n") + 1
            f.truncate(cut)
            self.landed = cut

    def commit(self) -> Path:
        """Flush, fsync, close and move into place; returns the final path.

        Raises :class:`OutputFileError` (one line; the temporary file removed) if the data
        cannot be written (without ``partial``), if nothing landed (with ``partial``), or if
        the target appeared meanwhile (no ``force``). With ``partial`` a failed write still
        commits what landed; :attr:`error` tells.
        """
        if self.done:
            return self.path
        try:
            if self._fd is not None and self.error is None:
                with contextlib.suppress(OutputFileError):
                    self.flush()  # an error is in self.error
            if self._fd is not None:
                fd, self._fd = self._fd, None
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            else:
                with open(self.tmp, "rb+") as f:
                    os.fsync(f.fileno())
                    if self.landed == 0:
                        self.landed = os.fstat(f.fileno()).st_size
            if self.error is not None and (not self.partial or self.landed == 0):
                raise self.error
            if self.force:
                os.replace(self.tmp, self.path)
            else:
                try:
                    os.link(self.tmp, self.path)
                except FileExistsError:
                    raise OutputFileError(errno.EEXIST, f"{self.path} appeared while writing; "
                                          "nothing was written") from None
                self._unlink_tmp()
        except BaseException as exc:
            self.fail(exc)
        self.done = True
        with contextlib.suppress(OSError):
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        return self.path

    def fail(self, exc: BaseException) -> NoReturn:
        """After ``exc`` while writing: :meth:`abort`, then raise ``exc``, an OSError as an
        :class:`OutputFileError` (one line naming the file)."""
        self.abort()
        if isinstance(exc, OSError) and not isinstance(exc, OutputFileError):
            raise OutputFileError(exc.errno or errno.EIO,
                                  f"{self.path}: cannot write: {exc.strerror or exc}") from None
        raise exc

    def abort(self) -> None:
        """Close and remove the temporary file; the target is untouched."""
        self.done = True
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._buf, self._marks, self._pending = [], [], 0
        self._unlink_tmp()

    def __enter__(self) -> IO[Any]:
        return self.fh

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


def write_atomic(path: str | Path, text: str | bytes, *, force: bool = False) -> Path:
    """Write ``text`` to a new file ``path`` atomically (see :class:`AtomicFile`)."""
    f = AtomicFile(path, "wb" if isinstance(text, bytes) else "w", force=force)
    try:
        f.write(text)
    except BaseException:
        f.abort()
        raise
    return f.commit()


def write_via(path: str | Path, writer: Callable[[Path], object], *, force: bool = False,
              suffix: str | None = None) -> Path:
    """Atomically write ``path`` by a writer that takes a file name (``savefig``, a log
    writer): ``writer(tmp)`` writes the temporary file, named with ``path``'s suffix unless
    ``suffix`` is given; any failure removes it (OutputFileError, one line, for OSError)."""
    p = Path(path)
    f = AtomicFile(p, force=force, open_file=False,
                   suffix="".join(p.suffixes[-1:]) if suffix is None else suffix)
    try:
        writer(f.tmp)
    except BaseException as exc:
        f.fail(exc)
    return f.commit()


def replace_atomic(path: str | Path, text: str, *, mode: int | None = None,
                   owner: tuple[int, int] | None = None) -> Path:
    """Replace the regular file ``path`` (not a symlink: resolve it first) with ``text``,
    atomically, with permission bits ``mode`` and ``owner`` (uid, gid) set before the rename.

    PermissionError if the owner cannot be set (the caller decides); nothing is left behind.
    """
    f = AtomicFile(path, force=True)
    try:
        f.write(text)
        f.flush()
        assert f._fd is not None
        if mode is not None:
            os.fchmod(f._fd, mode)
        if owner is not None and owner != (os.geteuid(), os.getegid()):
            os.fchown(f._fd, *owner)
    except OSError as exc:
        f.abort()
        if isinstance(exc, (PermissionError, OutputFileError)):
            raise
        raise OutputFileError(exc.errno or errno.EIO,
                              f"{path}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        f.abort()
        raise
    return f.commit()
