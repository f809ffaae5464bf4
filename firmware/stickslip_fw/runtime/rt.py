"""Real-time process setup when permitted: SCHED_FIFO, CPU affinity, mlockall, gc freeze.

Each step is applied and reported separately. Without ``require`` a step that is not permitted
is logged as a warning and the loop runs anyway (docs/daemon.md "Real-time settings"); with
``require=True`` (``--require-rt``) any failure undoes what was applied and raises
:class:`RtError` with one line.

Linux notes: ``sched_setscheduler(0, ...)`` and ``sched_setaffinity(0, ...)`` act on the
*calling thread*, so call :func:`apply_rt` from the loop's thread. With ``reset_on_fork`` (the
default) children the daemon starts do not inherit SCHED_FIFO.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import gc
import logging
import os
import platform
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from stickslip_fw.runtime.stop import install_stop_handlers, restore_handlers

if TYPE_CHECKING:
    from stickslip_fw.config import RtSettings

__all__ = [
    "RtConfig",
    "RtError",
    "RtReport",
    "RtSettingResult",
    "apply_rt",
    "freeze_gc",
    "restore_gc",
    "rt_process",
    "undo_rt",
]

log = logging.getLogger(__name__)

# <sys/mman.h>: the values differ on a few architectures.
if platform.machine().lower().startswith(("ppc", "powerpc", "sparc", "alpha")):
    MCL_CURRENT, MCL_FUTURE = 0x2000, 0x4000
else:
    MCL_CURRENT, MCL_FUTURE = 1, 2


class RtError(RuntimeError):
    """Real-time setup was required but (part of) it is not permitted."""


@dataclass(frozen=True)
class RtConfig:
    """What real-time setup to attempt.

    Attributes:
        priority: SCHED_FIFO priority 1..99, or 0 to leave the scheduling policy alone.
        cpus: CPU indices to pin the loop thread to; empty = leave affinity alone.
        mlockall: lock current and future memory (``MCL_CURRENT | MCL_FUTURE``).
        gc_freeze: ``gc.collect(); gc.freeze(); gc.disable()`` (do it after warm-up).
        reset_on_fork: add SCHED_RESET_ON_FORK so child processes start as SCHED_OTHER.
    """

    priority: int = 0
    cpus: tuple[int, ...] = ()
    mlockall: bool = False
    gc_freeze: bool = False
    reset_on_fork: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.priority, bool) or not isinstance(self.priority, int):
            raise ValueError(f"priority must be an int, got {self.priority!r}")
        if not (self.priority == 0 or 1 <= self.priority <= 99):
            raise ValueError(f"priority must be 0 (none) or 1..99, got {self.priority}")
        cpus = tuple(self.cpus)
        if any(isinstance(c, bool) or not isinstance(c, int) or c < 0 for c in cpus):
            raise ValueError(f"cpus must be non-negative ints, got {self.cpus!r}")
        object.__setattr__(self, "cpus", cpus)

    @property
    def requested(self) -> bool:
        """True if any step is requested."""
        return bool(self.priority or self.cpus or self.mlockall or self.gc_freeze)


def rt_config_of(settings: RtSettings) -> RtConfig:
    """The :class:`RtConfig` of ``[rt]`` to apply at start-up (gc freezing comes after
    warm-up)."""
    return RtConfig(priority=settings.priority, cpus=settings.cpus, mlockall=settings.mlockall,
                    gc_freeze=False)


@dataclass(frozen=True)
class RtSettingResult:
    """Outcome of one real-time setting (CPU affinity, SCHED_FIFO, mlockall, gc freeze).

    Attributes:
        name: ``"sched_fifo"``, ``"affinity"``, ``"mlockall"`` or ``"gc_freeze"``.
        requested: whether the config asked for it.
        applied: whether it is now in effect.
        detail: human-readable outcome, e.g. ``"not permitted: EPERM (Operation not permitted)"``.
        errno: the OS error number on failure, else None.
    """

    name: str
    requested: bool
    applied: bool
    detail: str
    errno: int | None = None

    @property
    def failed(self) -> bool:
        """Requested but not applied."""
        return self.requested and not self.applied


@dataclass(frozen=True)
class RtReport:
    """Per-step results of :func:`apply_rt`, plus what :func:`undo_rt` needs to restore."""

    config: RtConfig
    steps: tuple[RtSettingResult, ...]
    prev_policy: int
    prev_priority: int
    prev_affinity: frozenset[int]
    gc_was_enabled: bool
    undone: list[bool] = field(default_factory=lambda: [False], compare=False, repr=False)

    @property
    def ok(self) -> bool:
        """True if every requested step was applied."""
        return not any(s.failed for s in self.steps)

    @property
    def warnings(self) -> tuple[str, ...]:
        """One line per failed step."""
        return tuple(f"{s.name}: {s.detail}" for s in self.steps if s.failed)

    def step(self, name: str) -> RtSettingResult:
        """The result of step ``name``."""
        for s in self.steps:
            if s.name == name:
                return s
        raise KeyError(name)

    def applied(self, name: str) -> bool:
        """Whether step ``name`` was applied."""
        return self.step(name).applied


def _reason(exc: OSError) -> tuple[str, int | None]:
    code = exc.errno
    name = errno.errorcode.get(code, str(code)) if code is not None else "?"
    kind = "not permitted" if code in (errno.EPERM, errno.EACCES) else "failed"
    return f"{kind}: {name} ({os.strerror(code) if code else exc})", code


_libc: ctypes.CDLL | None = None


def _get_libc() -> ctypes.CDLL:
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return _libc


def _mlockall() -> None:
    libc = _get_libc()
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code))


def _munlockall() -> None:
    libc = _get_libc()
    if libc.munlockall() != 0:
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code))


def freeze_gc() -> bool:
    """``gc.collect(); gc.freeze(); gc.disable()``; return whether gc was enabled before.

    Objects alive now move to the permanent generation and are never scanned again; with the
    collector disabled, reference cycles created later are not freed until :func:`restore_gc`
    (or an explicit ``gc.collect()`` outside the hot path), so keep the loop cycle-free.
    """
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    return was_enabled


def restore_gc(enable: bool = True) -> None:
    """Undo :func:`freeze_gc`: ``gc.unfreeze()`` and (if ``enable``) ``gc.enable()``."""
    gc.unfreeze()
    if enable:
        gc.enable()


def apply_rt(cfg: RtConfig, require: bool = False) -> RtReport:
    """Apply ``cfg`` to the calling thread/process; report every step.

    Order: affinity, SCHED_FIFO, mlockall, gc freeze. Failures are logged as warnings unless
    ``require`` is True, in which case everything applied is undone and :class:`RtError` is
    raised with one line naming every failed step.
    """
    prev_policy = os.sched_getscheduler(0)
    prev_priority = os.sched_getparam(0).sched_priority
    prev_affinity = frozenset(os.sched_getaffinity(0))
    gc_was_enabled = gc.isenabled()
    steps: list[RtSettingResult] = []

    # CPU affinity
    if cfg.cpus:
        try:
            os.sched_setaffinity(0, cfg.cpus)
        except OSError as exc:
            detail, code = _reason(exc)
            steps.append(
                RtSettingResult("affinity", True, False, f"cpus {list(cfg.cpus)} {detail}", code)
            )
        else:
            steps.append(RtSettingResult("affinity", True, True,
                                         f"pinned to cpus {list(cfg.cpus)}"))
    else:
        steps.append(RtSettingResult("affinity", False, False, "not requested"))

    # SCHED_FIFO
    if cfg.priority:
        policy = os.SCHED_FIFO | (os.SCHED_RESET_ON_FORK if cfg.reset_on_fork else 0)
        try:
            os.sched_setscheduler(0, policy, os.sched_param(cfg.priority))
        except OSError as exc:
            detail, code = _reason(exc)
            steps.append(
                RtSettingResult("sched_fifo", True, False, f"priority {cfg.priority} {detail}",
                                code)
            )
        else:
            detail = f"SCHED_FIFO priority {cfg.priority}"
            steps.append(RtSettingResult("sched_fifo", True, True, detail))
    else:
        steps.append(RtSettingResult("sched_fifo", False, False, "not requested"))

    # mlockall
    if cfg.mlockall:
        try:
            _mlockall()
        except OSError as exc:
            detail, code = _reason(exc)
            steps.append(RtSettingResult("mlockall", True, False, detail, code))
        else:
            steps.append(RtSettingResult("mlockall", True, True, "MCL_CURRENT|MCL_FUTURE locked"))
    else:
        steps.append(RtSettingResult("mlockall", False, False, "not requested"))

    # gc freeze
    if cfg.gc_freeze:
        freeze_gc()
        steps.append(RtSettingResult("gc_freeze", True, True, "gc frozen and disabled"))
    else:
        steps.append(RtSettingResult("gc_freeze", False, False, "not requested"))

    report = RtReport(cfg, tuple(steps), prev_policy, prev_priority, prev_affinity, gc_was_enabled)
    if not report.ok:
        if require:
            undo_rt(report)
            raise RtError("real-time setup required but refused: " + "; ".join(report.warnings))
        for w in report.warnings:
            log.warning("real-time %s; continuing without it", w)
    for s in report.steps:
        if s.applied:
            log.info("real-time %s: %s", s.name, s.detail)
    return report


def undo_rt(report: RtReport) -> None:
    """Restore the state before :func:`apply_rt` for every applied step (idempotent).

    Scheduling policy and priority, CPU affinity, memory locks and the gc are restored; errors
    are logged, not raised.
    """
    if report.undone[0]:
        return
    report.undone[0] = True
    for s in reversed(report.steps):
        if not s.applied:
            continue
        try:
            if s.name == "gc_freeze":
                restore_gc(report.gc_was_enabled)
            elif s.name == "mlockall":
                _munlockall()
            elif s.name == "sched_fifo":
                os.sched_setscheduler(0, report.prev_policy, os.sched_param(report.prev_priority))
            elif s.name == "affinity":
                os.sched_setaffinity(0, report.prev_affinity)
        except OSError as exc:
            log.warning("could not undo real-time %s: %s", s.name, _reason(exc)[0])


@contextlib.contextmanager
def rt_process(cfg: RtConfig | None = None, *, require: bool = False,
               on_stop: Callable[[str], None] | None = None,
               freeze: bool = False) -> Iterator[RtReport | None]:
    """The process set-up of a real-time loop (the daemon's and the emulator's), undone on exit.

    In order: :func:`apply_rt` of ``cfg`` if it requests anything (``require``: RtError, with
    nothing left applied, if refused), SIGTERM/SIGINT call ``on_stop`` (see
    :func:`~stickslip_fw.runtime.stop.install_stop_handlers`), and with ``freeze`` what is
    alive now is moved to the permanent generation (``gc.collect(); gc.freeze()``: it is never
    garbage, and a full collection over the loaded DBC and libraries would stall the loop for
    milliseconds). Yields the :class:`RtReport` (None if nothing was requested). On exit:
    ``gc.unfreeze()``, the old signal handlers, :func:`undo_rt`.
    """
    report = apply_rt(cfg, require=require) if cfg is not None and cfg.requested else None
    try:
        old = install_stop_handlers(on_stop) if on_stop is not None else {}
        try:
            if freeze:
                gc.collect()
                gc.freeze()
            yield report
        finally:
            if freeze:
                gc.unfreeze()
            restore_handlers(old)
    finally:
        if report is not None:
            undo_rt(report)
