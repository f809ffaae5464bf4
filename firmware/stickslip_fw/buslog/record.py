"""Recording a bus: :class:`Recorder` (a ``can.Listener``) and :func:`record` (a recv loop).

python-can's own writers, picked by file suffix (``can.Logger`` / ``can.io.MESSAGE_WRITERS``);
:func:`record` drains what is queued when asked to stop, so no received frame is lost. Behind
``stickslip log``.
"""

from __future__ import annotations

import contextlib
import copy
import os
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from stickslip_fw.buslog.logio import check_log_suffix

__all__ = ["APPEND_SUFFIXES", "ROTATE_SUFFIXES", "Recorder", "check_log_mode",
           "enlarge_rx_buffer", "record", "socket_drops", "udp_drops"]

#: formats whose python-can writer appends (``can.Logger(..., append=True)``): candump, CSV,
#: BLF, and SQLite (which always adds to its table); ASC, TRC and MF4 would be rewritten
APPEND_SUFFIXES = (".log", ".csv", ".blf", ".db")
#: formats python-can's ``can.io.SizedRotatingLogger`` rotates (not gzipped)
ROTATE_SUFFIXES = (".log", ".csv", ".blf", ".asc")


def check_log_mode(path: str | Path, *, append: bool = False, max_bytes: int = 0) -> None:
    """Refuse (ValueError, one line) --append / --file-size for a format that cannot do it;
    opens nothing."""
    p = Path(path)
    sfx = check_log_suffix(p, mode="write")
    gz = p.suffix.lower() == ".gz"
    if append and sfx not in APPEND_SUFFIXES:
        raise ValueError(f"{p.name}: python-can cannot append to {sfx} (append works for "
                         f"{', '.join(APPEND_SUFFIXES)})")
    if max_bytes and (gz or sfx not in ROTATE_SUFFIXES):
        raise ValueError(f"{p.name}: python-can rotates only {', '.join(ROTATE_SUFFIXES)} "
                         "files (not gzipped)")
    if max_bytes < 0:
        raise ValueError(f"file size: must be >= 0 bytes, got {max_bytes}")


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

    The suffix is checked before the file is created (LogFormatError). ``max_bytes`` > 0:
    python-can's ``can.io.SizedRotatingLogger`` (the full file is renamed
    ``<stem>_<time>_#NNN<suffix>`` and a new ``path`` begun); ``append``: add to ``path``.
    """

    def __init__(self, path: str | Path, *, max_bytes: int = 0, **writer_kwargs: Any) -> None:
        self.path = Path(path)
        check_log_suffix(self.path, mode="write")
        self._lock = threading.Lock()
        self._rotating: can.io.SizedRotatingLogger | None = None
        self._writer: Any
        if max_bytes:
            self._rotating = can.io.SizedRotatingLogger(self.path, max_bytes=max_bytes,
                                                        **writer_kwargs)
            self._writer = self._rotating
        else:
            self._writer = can.Logger(self.path, **writer_kwargs)
        # BLF stores the channel as a uint16 parsed from the channel name's digits
        # (can.util.channel2int): "vcan0" -> 0, but a virtual channel "run-20250101" would not
        # fit and make the writer raise. Such frames are written with the default channel.
        self._blf = self.path.suffix.lower() == ".blf"
        self.count = 0
        self.error_frames = 0

    @property
    def stopped(self) -> bool:
        return self._writer is None

    @property
    def rotations(self) -> int:
        """How many full files the rotation renamed (0 without ``max_bytes``)."""
        return self._rotating.rollover_count if self._rotating is not None else 0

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
            try:
                w.stop()
            except BaseException:
                fh = getattr(w, "file", None)  # python-can's writer left its file open
                if fh is not None:
                    with contextlib.suppress(Exception):
                        fh.close()
                raise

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
    append: bool = False,
    max_bytes: int = 0,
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

    ``append`` (python-can logger's ``-a``: add to an existing ``path``) and ``max_bytes`` > 0
    (its ``-s``: rotate at that size, :class:`Recorder`) write ``path`` in place, not
    atomically; ``stats["rotations"]`` counts the full files rotated away.
    """
    from stickslip_fw.files import AtomicFile, OutputFileError, check_target

    if max_frames is not None and max_frames < 1:
        raise ValueError(f"max_frames: must be >= 1, got {max_frames}")
    if duration is not None and not duration > 0:
        raise ValueError(f"duration: must be > 0, got {duration}")
    check_log_mode(path, append=append, max_bytes=max_bytes)
    out: AtomicFile | None = None
    try:
        if append or max_bytes:
            p = Path(path)
            if p.is_symlink() or (p.exists() and not p.is_file()):
                raise OutputFileError(17, f"{p}: not a regular file; refused")
            if not append:
                check_target(p, force)
            rec = Recorder(p, max_bytes=max_bytes, append=append)
        else:
            out = AtomicFile(path, force=force, open_file=False, partial=True,
                             suffix="".join(Path(path).suffixes))
            rec = Recorder(out.tmp)
    except BaseException:
        if out is not None:
            out.abort()
        raise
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
    failure: OSError | None = None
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
    except OSError as exc:  # the disk is full (ENOSPC) or failing: keep what landed
        failure = exc
        raise
    finally:
        try:
            rec.stop()
        except OSError as exc:
            failure = failure or exc
        drops1 = socket_drops(bus)
        if drops0 is not None and drops1 is not None:
            st["kernel_drops"] = drops1 - drops0
        st["rotations"] = rec.rotations
        if out is None:  # in place (append, rotation): what reached the disk stays
            if failure is not None:
                why = failure.strerror or str(failure)
                raise OutputFileError(failure.errno or 5, f"{path}: write failed ({why}) "
                                      f"after {rec.count} frames") from None
        elif failure is None:
            out.commit()
        else:
            _commit_partial(out, failure, rec.count)


def _commit_partial(out: Any, failure: OSError, frames: int) -> None:
    """After a write failure: keep the frames that reached the disk (a text log cut back to
    its last whole line) and raise OutputFileError (one line); never a temporary file."""
    from stickslip_fw.files import OutputFileError

    if out.path.suffix.lower() in (".log", ".asc", ".csv"):
        out.keep_lines()
    why = failure.strerror or str(failure)
    try:
        out.commit()
    except OutputFileError:
        raise OutputFileError(failure.errno or 5, f"{out.path}: write failed ({why}) after "
                              f"{frames} frames; nothing reached the disk") from None
    raise OutputFileError(failure.errno or 5, f"{out.path}: write failed ({why}) after "
                          f"{frames} frames; the frames that reached the disk "
                          f"({out.landed} bytes) are kept") from None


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


def record_until_stopped(bus: can.BusABC, path: str | Path, *, duration: float | None = None,
                         max_frames: int | None = None, force: bool = False,
                         append: bool = False, max_bytes: int = 0,
                         on_frame: Callable[[int], None] | None = None,
                         ) -> tuple[int, dict[str, Any]]:
    """:func:`record` of ``bus`` until SIGINT/SIGTERM/SIGHUP, ``duration`` [s] or
    ``max_frames``, with the receive buffer enlarged first: the logger of ``stickslip log``
    and of the harnesses. Returns (frames written, the stats of :func:`record`)."""
    from stickslip_fw.runtime.stop import stop_on_signals

    stats: dict[str, Any] = {}
    enlarge_rx_buffer(bus)
    with stop_on_signals() as stop:
        n = record(bus, path, stop, duration=duration, max_frames=max_frames,
                   on_frame=on_frame, force=force, stats=stats, append=append,
                   max_bytes=max_bytes)
    return n, stats


def logger_main(file: str, interface: str | None = None, channel: str | None = None,
                bitrate: int | None = None, config: str | None = None,
                duration: float | None = None, max_frames: int | None = None,
                force: bool = False) -> dict[str, Any]:
    """The bus logger as a child process (``python -m stickslip_fw.buslog OPTIONS_JSON``, the
    harnesses'): ``file`` from the bus until a stop signal; the summary. EntryError when the
    kernel dropped frames (the log is incomplete)."""
    from stickslip_fw.buslog.logio import check_log_suffix
    from stickslip_fw.files import check_target
    from stickslip_fw.runtime.entry import EntryError, load, open_bus_of

    check_log_suffix(file, mode="write")
    check_target(file, force)
    bus = open_bus_of(load(config), interface, channel, bitrate)
    try:
        n, stats = record_until_stopped(bus, file, duration=duration, max_frames=max_frames,
                                        force=force)
    finally:
        bus.shutdown()
    if stats.get("kernel_drops"):
        raise EntryError(f"{stats['kernel_drops']} frames were dropped by the kernel (receive "
                         "buffer full): the log is incomplete")
    return {"file": str(file), "frames": n, **stats}
