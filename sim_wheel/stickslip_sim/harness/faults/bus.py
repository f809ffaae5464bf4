"""A fault-injecting python-can bus: wraps any ``can.BusABC``, seeded, so every run repeats.

:class:`FaultBus` sits between a node and its bus, in lockstep (around a simulated bus) and
across processes (``stickslip emulate --faults SPEC``). Faults apply to frames *received*
(``rx``: what the wrapped node hears) and/or *sent* (``tx``), optionally only to some ids and
only inside a time window:

* drop (a fraction, or every frame of the chosen ids), delay (by a fixed time), duplicate,
  reorder (hold a frame back behind the next one), flip one bit of the payload, truncate the
  DLC;
* inject error frames into what is received;
* ``ENOBUFS`` on send for a while; bus-off (send and receive fail) and back;
* a foreign sender: SYNC and/or DRIVE_COMMAND frames injected into what is received, at a
  rate, as a second controller would put them on the bus.

Everything random comes from one ``random.Random(seed)``; the time base is the ``clock``
passed in (simulated time in lockstep, ``time.monotonic`` across processes).
"""

from __future__ import annotations

import errno
import json
import random
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import can

__all__ = ["FaultBus", "FaultSpec"]


@dataclass(frozen=True)
class FaultSpec:
    """What to inject. Fractions are per frame (0..1); times are seconds of ``clock``."""

    seed: int = 1
    direction: str = "rx"  # "rx", "tx" or "both"
    ids: tuple[int, ...] = ()  # frames the faults apply to; () = every id
    window: tuple[float, float] = (0.0, float("inf"))  # [from, to) since the wrapper started
    drop: float = 0.0
    delay: float = 0.0  # [s] every affected frame is delayed this long
    duplicate: float = 0.0
    reorder: float = 0.0
    bitflip: float = 0.0
    truncate: float = 0.0
    error_frames: float = 0.0  # error frames injected per received frame (rx)
    enobufs: tuple[float, float] | None = None  # send raises ENOBUFS in [from, to)
    bus_off: tuple[float, float] | None = None  # send and recv raise in [from, to)
    foreign_sync_hz: float = 0.0  # foreign SYNC frames injected into rx
    foreign_command_hz: float = 0.0  # foreign DRIVE_COMMAND frames injected into rx
    foreign_ids: dict[str, int] = field(default_factory=lambda: {"sync": 0x080,
                                                                  "command": 0x203})

    def __post_init__(self) -> None:
        if self.direction not in ("rx", "tx", "both"):
            raise ValueError(f"direction: rx, tx or both, got {self.direction!r}")
        for f in ("drop", "duplicate", "reorder", "bitflip", "truncate", "error_frames"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{f}: a fraction 0..1, got {v!r}")
        if self.delay < 0 or self.foreign_sync_hz < 0 or self.foreign_command_hz < 0:
            raise ValueError("delay and rates must be >= 0")
        object.__setattr__(self, "ids", tuple(int(i) for i in self.ids))
        object.__setattr__(self, "window", (float(self.window[0]), float(self.window[1])))

    @classmethod
    def from_json(cls, text: str) -> FaultSpec:
        d = json.loads(text)
        known = {f.name for f in fields(cls)}
        bad = set(d) - known
        if bad:
            raise ValueError(f"unknown fault keys: {', '.join(sorted(bad))}")
        for k in ("ids", "window", "enobufs", "bus_off"):
            if d.get(k) is not None:
                d[k] = tuple(d[k])
        return cls(**d)

    def to_json(self) -> str:
        d = asdict(self)
        if d["window"][1] == float("inf"):
            d["window"] = [d["window"][0], 1e18]
        return json.dumps(d)


def _copy(m: can.Message, **kw: Any) -> can.Message:
    args: dict[str, Any] = dict(
        timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=bytes(m.data),
        is_extended_id=m.is_extended_id, is_remote_frame=m.is_remote_frame,
        is_error_frame=m.is_error_frame, channel=m.channel, dlc=m.dlc, is_rx=m.is_rx,
        check=False)
    args.update(kw)
    return can.Message(**args)


class FaultBus(can.BusABC):
    """``bus`` with the faults of ``spec``. Counts what it did in :meth:`counts`."""

    def __init__(self, bus: can.BusABC, spec: FaultSpec,
                 clock: Callable[[], float] = time.monotonic, **kwargs: Any) -> None:
        self._bus = bus
        self.spec = spec
        self._clock = clock
        self._t0 = clock()
        self._rng = random.Random(spec.seed)
        self._ids = frozenset(spec.ids)
        self._rx_later: deque[tuple[float, can.Message]] = deque()  # (due, msg), due order
        self._rx_ready: deque[can.Message] = deque()
        self._held: can.Message | None = None  # reorder: waits behind the next frame
        self._next_sync = 0.0
        self._next_cmd = 0.0
        self._foreign_ctr = 0
        self.stats = dict.fromkeys(("dropped", "delayed", "duplicated", "reordered", "flipped",
                                    "truncated", "error_frames", "enobufs", "bus_off",
                                    "foreign_sync", "foreign_command", "tx_duplicated"), 0)
        super().__init__(channel=getattr(bus, "channel_info", "faults"), **kwargs)
        self.channel_info = f"faults({getattr(bus, 'channel_info', type(bus).__name__)})"

    # -- helpers -----------------------------------------------------------------------
    def _t(self) -> float:
        return self._clock() - self._t0

    @staticmethod
    def _inside(w: tuple[float, float] | None, t: float) -> bool:
        return w is not None and w[0] <= t < w[1]

    def _applies(self, m: can.Message, t: float, way: str) -> bool:
        s = self.spec
        if s.direction != "both" and s.direction != way:
            return False
        if not self._inside(s.window, t):
            return False
        return not self._ids or m.arbitration_id in self._ids

    def _mutate(self, m: can.Message) -> list[can.Message]:
        """The frames that go on for ``m`` (0, 1 or 2), payload faults applied."""
        s, r = self.spec, self._rng
        if s.drop and r.random() < s.drop:
            self.stats["dropped"] += 1
            return []
        if s.bitflip and m.data and r.random() < s.bitflip:
            data = bytearray(m.data)
            bit = r.randrange(len(data) * 8)
            data[bit // 8] ^= 1 << (bit % 8)
            m = _copy(m, data=bytes(data))
            self.stats["flipped"] += 1
        if s.truncate and m.data and r.random() < s.truncate:
            n = r.randrange(len(m.data))
            m = _copy(m, data=bytes(m.data[:n]), dlc=n)
            self.stats["truncated"] += 1
        out = [m]
        if s.duplicate and r.random() < s.duplicate:
            out.append(_copy(m))
            self.stats["duplicated"] += 1
        return out

    def _bus_off(self, t: float) -> bool:
        if self._inside(self.spec.bus_off, t):
            self.stats["bus_off"] += 1
            return True
        return False

    # -- send ----------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        t = self._t()
        if self._bus_off(t):
            raise can.CanOperationError("bus-off (injected)")
        if self._inside(self.spec.enobufs, t):
            self.stats["enobufs"] += 1
            raise can.CanOperationError("[Errno 105] No buffer space available (injected)",
                                        error_code=errno.ENOBUFS)
        if not self._applies(msg, t, "tx"):
            self._bus.send(msg, timeout)
            return
        out = self._mutate(msg)
        if len(out) > 1:
            self.stats["tx_duplicated"] += 1  # a second copy on the bus (the log sees both)
        if out and self.spec.reorder and self._rng.random() < self.spec.reorder \
                and self._held is None:
            self._held = out.pop(0)
            self.stats["reordered"] += 1
        for m in out:
            self._bus.send(m, timeout)
        if self._held is not None and out:
            held, self._held = self._held, None
            self._bus.send(held, timeout)
        # tx delay is not modelled: a sender cannot hold its own frames without a thread

    # -- receive -------------------------------------------------------------------------
    def _inject(self, t: float) -> None:
        s = self.spec
        if not self._inside(s.window, t):
            return
        if s.foreign_sync_hz > 0 and t >= self._next_sync:
            self._next_sync = t + 1.0 / s.foreign_sync_hz
            self._foreign_ctr = (self._foreign_ctr + 1) & 0xFF
            self._rx_ready.append(can.Message(timestamp=time.time(),
                                              arbitration_id=s.foreign_ids["sync"],
                                              data=bytes([self._foreign_ctr]),
                                              is_extended_id=False, check=False))
            self.stats["foreign_sync"] += 1
        if s.foreign_command_hz > 0 and t >= self._next_cmd:
            self._next_cmd = t + 1.0 / s.foreign_command_hz
            # 20 Nm, enabled, TORQUE: a spoofed command
            data = (20000).to_bytes(2, "little", signed=True) + bytes([1, 0])
            self._rx_ready.append(can.Message(timestamp=time.time(),
                                              arbitration_id=s.foreign_ids["command"],
                                              data=data, is_extended_id=False, check=False))
            self.stats["foreign_command"] += 1

    def _take(self, m: can.Message, t: float) -> None:
        """A frame from the wrapped bus: apply rx faults, queue what goes on."""
        if not self._applies(m, t, "rx"):
            self._rx_ready.append(m)
            return
        s = self.spec
        if s.error_frames and self._rng.random() < s.error_frames:
            self._rx_ready.append(can.Message(timestamp=m.timestamp, is_error_frame=True,
                                              arbitration_id=0, check=False))
            self.stats["error_frames"] += 1
        out = self._mutate(m)
        if s.delay > 0:
            for x in out:
                self._rx_later.append((t + s.delay, x))
                self.stats["delayed"] += 1
            return
        if out and s.reorder and self._rng.random() < s.reorder and self._held is None:
            self._held = out.pop(0)
            self.stats["reordered"] += 1
            self._rx_ready.extend(out)
            return
        self._rx_ready.extend(out)
        if self._held is not None and out:
            self._rx_ready.append(self._held)
            self._held = None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        t = self._t()
        if self._bus_off(t):
            raise can.CanOperationError("bus-off (injected)")
        self._inject(t)
        while self._rx_later and self._rx_later[0][0] <= t:
            self._rx_ready.append(self._rx_later.popleft()[1])
        if self._rx_ready:
            return self._rx_ready.popleft(), False
        wait = timeout
        if self._rx_later:
            due = max(self._rx_later[0][0] - t, 0.0)
            wait = due if wait is None else min(wait, due)
        m = self._bus.recv(wait)
        t = self._t()
        if m is not None:
            self._take(m, t)
        while self._rx_later and self._rx_later[0][0] <= t:
            self._rx_ready.append(self._rx_later.popleft()[1])
        if self._rx_ready:
            return self._rx_ready.popleft(), False
        return None, False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """As ``BusABC.recv``, but the timeout is measured on this wrapper's ``clock`` (so it
        also holds on a simulated clock)."""
        start = self._clock()
        left = timeout
        while True:
            msg, filtered = self._recv_internal(left)
            if msg is not None and (filtered or self._matches_filters(msg)):
                return msg
            if timeout is not None:
                left = timeout - (self._clock() - start)
                if left <= 0:
                    return None

    def counts(self) -> dict[str, int]:
        """What was injected so far."""
        return dict(self.stats)

    def fileno(self) -> int:
        return self._bus.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        self._bus.shutdown()
