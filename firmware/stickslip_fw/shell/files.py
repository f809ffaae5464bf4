"""Output files that are written atomically, never overwrite by accident, never follow a symlink.

Traces, logs and JSON summaries go through :class:`AtomicFile`:

* :func:`check_target` (call it before any long work): the target must not be a symlink (we
  never follow one silently), must not be a folder, and must not exist unless ``force``;
* the data goes to a temporary file in the same folder, created with ``O_EXCL | O_NOFOLLOW``;
* :meth:`AtomicFile.commit` fsyncs and moves it into place: without ``force`` with
  ``link()`` + ``unlink()`` (fails if the target appeared meanwhile: nothing is overwritten),
  with ``force`` with ``rename()`` (replaces a regular file; a symlink that appeared meanwhile
  is replaced itself, its target is never written);
* :meth:`AtomicFile.abort` removes the temporary file.

A partial file (e.g. after ENOSPC) can still be committed: the caller decides.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
import stat
from pathlib import Path
from typing import IO, Any

__all__ = ["AtomicFile", "OutputFileError", "check_target", "write_atomic"]


class OutputFileError(OSError):
    """An output file cannot (or must not) be written; ``str()`` is one line."""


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


class AtomicFile:
    """A new output file; see the module docstring. ``fh`` is the open temporary file."""

    def __init__(self, path: str | Path, mode: str = "w", *, force: bool = False,
                 buffering: int = -1, encoding: str | None = "utf-8") -> None:
        self.path = check_target(path, force)
        self.force = force
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.{secrets.token_hex(4)}"
                                       ".tmp")
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(
            os, "O_CLOEXEC", 0)
        fd = os.open(self.tmp, flags, 0o644)
        kw: dict[str, Any] = {"buffering": buffering}
        if "b" not in mode:
            kw.update(encoding=encoding, newline="")
        try:
            self.fh: IO[Any] = os.fdopen(fd, mode, **kw)
        except BaseException:
            os.close(fd)
            self._unlink_tmp()
            raise
        self.done = False

    def _unlink_tmp(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.tmp)

    def commit(self) -> Path:
        """Flush, fsync, close and move into place; returns the final path.

        OutputFileError if the target appeared meanwhile (no ``force``): the data is then
        kept in the temporary file, whose name the message gives.
        """
        if self.done:
            return self.path
        self.done = True
        try:
            self.fh.flush()
            os.fsync(self.fh.fileno())
        finally:
            self.fh.close()
        if self.force:
            os.replace(self.tmp, self.path)
        else:
            try:
                os.link(self.tmp, self.path)
            except FileExistsError:
                raise OutputFileError(errno.EEXIST, f"{self.path} appeared while writing; "
                                      f"the data is in {self.tmp}") from None
            self._unlink_tmp()
        with contextlib.suppress(OSError):
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        return self.path

    def abort(self) -> None:
        """Close and remove the temporary file; the target is untouched."""
        if self.done:
            return
        self.done = True
        with contextlib.suppress(OSError):
            self.fh.close()
        self._unlink_tmp()

    def __enter__(self) -> IO[Any]:
        return self.fh

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


def write_atomic(path: str | Path, text: str, *, force: bool = False) -> Path:
    """Write ``text`` to a new file ``path`` atomically (see :class:`AtomicFile`)."""
    f = AtomicFile(path, force=force)
    try:
        f.fh.write(text)
    except BaseException:
        f.abort()
        raise
    return f.commit()
