"""A thread that sends frames on a python-can virtual channel while a test runs (the bus
traffic the ``log`` and ``monitor`` tests record)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import can
from stickslip_fw.wire.frames import CanAdapter, Sync

_ADAPTER = CanAdapter()


def sync_frames(k: int) -> list[can.Message]:
    """SYNC number ``k`` (its counter k mod 256)."""
    return [_ADAPTER.to_message(Sync(k & 0xFF))]


@contextmanager
def sending(channel: str, frames: Callable[[int], list[can.Message]], period: float,
            sent: list[can.Message] | None = None) -> Iterator[None]:
    """While the block runs: ``frames(k)`` (k = 0, 1, ...) sent on virtual ``channel`` every
    ``period`` [s], each also appended to ``sent`` if given; stopped and joined after it."""
    stop = threading.Event()

    def sender() -> None:
        tx = can.Bus(interface="virtual", channel=channel)
        k = 0
        try:
            while not stop.is_set():
                for m in frames(k):
                    tx.send(m)
                    if sent is not None:
                        sent.append(m)
                k += 1
                time.sleep(period)
        finally:
            tx.shutdown()

    th = threading.Thread(target=sender, daemon=True)
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join(2)
