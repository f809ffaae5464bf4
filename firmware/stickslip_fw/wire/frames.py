"""Typed frames and the CAN boundary adapter.

The core never sees a ``can.Message``: ``CanAdapter.to_message`` turns a typed
frame into one, ``CanAdapter.from_message`` turns a received message into a
typed frame (or raises ``FrameError``, which callers count and drop). Message
names and ids come from the DBC through the codec; nothing here hard-codes an
id the DBC defines.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import IntEnum

import can
import cantools

from stickslip_fw.core.limits import TORQUE_ENCODABLE
from stickslip_fw.wire.codec import Codec, CodecError, FrameCodec
from stickslip_fw.wire.screen import BAD_DATA, BAD_ID, ERROR_FRAME, screen_frame


class FrameError(ValueError):
    """A received frame is malformed or not one this node understands."""

    def __init__(self, reason: str, kind: str) -> None:
        super().__init__(reason)
        self.kind = kind  # "malformed" | "unknown"


@dataclass(frozen=True, slots=True)
class Sync:
    counter: int  # rolling 0..255


@dataclass(frozen=True, slots=True)
class Feedback:
    node: int  # drive node id 1..6
    count: int  # encoder counts, int32
    sample_time_us: int  # drive clock [us], 20-bit wrapping
    status: int  # bit0 enabled, bit1 fault, bit2 timeout hold, bit3 torque limited
    sync: int  # SYNC counter answered


@dataclass(frozen=True, slots=True)
class Command:
    node: int
    torque: float  # [Nm] at the wheel
    enable: bool
    mode: int  # 0 TORQUE, 1 HOLD, 2 FREEWHEEL
    counter: int  # tick this was computed in


@dataclass(frozen=True, slots=True)
class Heartbeat:
    node: int
    state: int  # 5 OPERATIONAL, 128 TIMEOUT_HOLD, ...


@dataclass(frozen=True, slots=True)
class Telemetry:
    node: int
    omega: float  # [rad/s]
    alpha_hat: float  # [rad/s^2]
    torque: float  # [Nm]
    ramp_state: int  # 2 / 3, 0 for a PID wheel
    kind: int  # 0 traction, 1 velocity
    stale: bool
    safe: bool
    slip: bool
    limit: bool
    bad_frame: bool
    tick: int


@dataclass(frozen=True, slots=True)
class CtrlStatus:
    lateness_us: int
    compute_us: int
    overruns: int
    dropped: int
    counter: int


@dataclass(frozen=True, slots=True)
class CtrlRejects:
    """Rejection counters by reason (each wraps at 256) and integrity flags."""

    malformed: int
    unknown: int
    error_frames: int
    feedback: int
    foreign: int
    tuning: int
    bus_errors: int
    drive_mismatch: int  # bit n-1: drive n not in the commanded state
    foreign_seen: bool
    safe_stop: bool


@dataclass(frozen=True, slots=True)
class TuneRequest:
    op: int  # 0 get, 1 set
    wheel: int  # 1..6, 0 = all applicable wheels
    param: int  # parameter id (DBC value table)
    seq: int
    value: float


@dataclass(frozen=True, slots=True)
class TuneResponse:
    result: int  # result code (DBC value table)
    wheel: int
    param: int
    seq: int
    value: float


@dataclass(frozen=True, slots=True)
class PlantTruth:
    """Simulation only: the drive emulator's plant truth for one drive, sent after its feedback
    (PLANT_TRUTH_n; a robot's bus never carries it)."""

    node: int
    slip_velocity: float  # [m/s] at the wheel's main contact, + spinning forward
    slip_distance: float  # [m] running integral of |slip_velocity|
    contact_work: float  # [J] dissipated at the wheel's contacts so far


@dataclass(frozen=True, slots=True)
class CtrlFriction:
    """A selfcal traction wheel's friction estimates (CTRL_FRICTION_n, every 10th tick)."""

    node: int
    friction_s: float  # [Nm] breakaway torque estimate (0: none yet)
    friction_k: float  # [Nm] kinetic level estimate (0: none yet)
    cycles: int  # accepted stick-slip cycles (wraps at 65536)
    tick: int


Frame = (Sync | Feedback | Command | Heartbeat | Telemetry | CtrlStatus | CtrlRejects | TuneRequest
         | TuneResponse | PlantTruth | CtrlFriction)



class DriveMode(IntEnum):
    """Command mode, as in the DBC ``DRIVE_COMMAND`` ``mode`` signal: the one definition."""

    TORQUE = 0
    HOLD = 1
    FREEWHEEL = 2


#: The modes as plain ints (what the frames carry), derived from :class:`DriveMode`.
MODE_TORQUE, MODE_HOLD, MODE_FREEWHEEL = (
    int(DriveMode.TORQUE), int(DriveMode.HOLD), int(DriveMode.FREEWHEEL))

_NODE_RE = re.compile(
    r"^(DRIVE_FEEDBACK|DRIVE_COMMAND|DRIVE_HEARTBEAT|CTRL_TELEMETRY|CTRL_FRICTION|PLANT_TRUTH)"
    r"_(\d+)$")


# The positional order the adapter packs in; checked against the DBC at start-up.
_SIGNAL_ORDER = {
    "SYNC": ("sync_counter",),
    "DRIVE_FEEDBACK": ("encoder_count", "sample_time", "status", "sync_echo"),
    "DRIVE_COMMAND": ("torque", "enable", "mode", "cmd_counter"),
    "DRIVE_HEARTBEAT": ("drive_state",),
    "PLANT_TRUTH": ("slip_velocity", "slip_distance", "contact_work"),
    "CTRL_FRICTION": ("friction_s", "friction_k", "cal_cycles", "friction_counter"),
    "CTRL_TELEMETRY": ("omega", "alpha_hat", "torque_cmd", "ramp_state", "ctrl_kind", "flag_stale",
                       "flag_safe", "flag_slip", "flag_limit", "flag_bad_frame", "tick_counter"),
    "CTRL_STATUS": ("lateness", "compute_time", "overruns", "dropped_frames", "status_counter"),
    "CTRL_REJECTS": ("rej_malformed", "rej_unknown", "rej_error_frames", "rej_feedback",
                     "rej_foreign", "rej_tuning", "rej_bus_errors", "drive_mismatch",
                     "flag_foreign", "flag_safe_stop"),
    "TUNE_REQUEST": ("tune_op", "tune_wheel", "tune_param", "tune_seq", "tune_value"),
    "TUNE_RESPONSE": ("tune_result", "tune_wheel", "tune_param", "tune_seq", "tune_value"),
}


def _limits(sig: cantools.database.can.Signal) -> tuple[float, float]:
    lo, hi = sig.minimum, sig.maximum
    if lo is None or hi is None:
        raise CodecError(f"{sig.name}: the DBC must give a [min|max] range")
    return float(lo), float(hi)


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class CanAdapter:
    """Translate between typed frames and ``can.Message`` via the DBC codec."""

    def __init__(self, codec: Codec | None = None) -> None:
        self.codec = codec if codec is not None else Codec()
        c = self.codec
        self.sync = c.message("SYNC")
        self.status = c.message("CTRL_STATUS")
        self.rejects = c.message("CTRL_REJECTS")
        self.tune_req = c.message("TUNE_REQUEST")
        self.tune_resp = c.message("TUNE_RESPONSE")
        per_node: dict[str, dict[int, FrameCodec]] = {
            "DRIVE_FEEDBACK": {}, "DRIVE_COMMAND": {}, "DRIVE_HEARTBEAT": {}, "CTRL_TELEMETRY": {},
            "PLANT_TRUTH": {}, "CTRL_FRICTION": {},
        }
        self._kind_by_id: dict[int, tuple[str, int]] = {}
        for name in c.names():
            m = _NODE_RE.match(name)
            if m:
                fc = c.message(name)
                per_node[m.group(1)][int(m.group(2))] = fc
                self._kind_by_id[fc.frame_id] = (m.group(1), int(m.group(2)))
        for name in ("SYNC", "CTRL_STATUS", "CTRL_REJECTS", "TUNE_REQUEST", "TUNE_RESPONSE"):
            self._kind_by_id[c.frame_id(name)] = (name, 0)
        self.feedback = per_node["DRIVE_FEEDBACK"]
        self.command = per_node["DRIVE_COMMAND"]
        self.heartbeat = per_node["DRIVE_HEARTBEAT"]
        self.telemetry = per_node["CTRL_TELEMETRY"]
        #: the selfcal wheels' friction estimates (a DBC without them has none)
        self.friction = per_node["CTRL_FRICTION"]
        # simulation only (the emulator's plant truth); a DBC without it (cia402.dbc) has none
        self.truth = per_node["PLANT_TRUTH"]
        self.nodes: tuple[int, ...] = tuple(sorted(self.feedback))
        for fams, want in _SIGNAL_ORDER.items():
            for fc in self._family(fams):
                if fc.signal_names != want:
                    raise CodecError(
                        f"{fc.name}: signals {fc.signal_names}, adapter expects {want}")
        tel = next(iter(self.telemetry.values()))
        sig = {s.name: s for s in c.db.get_message_by_frame_id(tel.frame_id).signals}
        self._omega_lim = _limits(sig["omega"])
        self._alpha_lim = _limits(sig["alpha_hat"])
        self._tq_lim = _limits(sig["torque_cmd"])
        self._truth_lim: tuple[tuple[float, float], ...] = ()
        self._friction_lim = (0.0, 0.0)
        for fr in list(self.friction.values())[:1]:
            fsig = {s.name: s for s in c.db.get_message_by_frame_id(fr.frame_id).signals}
            self._friction_lim = _limits(fsig["friction_s"])
        for tr in list(self.truth.values())[:1]:
            tsig = {s.name: s for s in c.db.get_message_by_frame_id(tr.frame_id).signals}
            self._truth_lim = tuple(_limits(tsig[k]) for k in _SIGNAL_ORDER["PLANT_TRUTH"])
        # The parameter bounds (core/limits.py) promise that any accepted torque limit is
        # encodable: check that this DBC keeps that promise.
        # (A DBC of another drive profile, e.g. cia402.dbc, has no DRIVE_* frames: the
        # profile encodes the drive side, see stickslip_fw.profiles.base.)
        for cmd in list(self.command.values())[:1]:
            csig = {s.name: s for s in c.db.get_message_by_frame_id(cmd.frame_id).signals}
            lo, hi = _limits(csig["torque"])
            if hi < TORQUE_ENCODABLE or lo > -TORQUE_ENCODABLE:
                raise CodecError(f"{cmd.name}.torque: range [{lo}, {hi}] cannot encode the "
                                 f"+-{TORQUE_ENCODABLE} Nm the parameter bounds allow")

    def _family(self, fam: str) -> list[FrameCodec]:
        table = {"DRIVE_FEEDBACK": self.feedback, "DRIVE_COMMAND": self.command,
                 "DRIVE_HEARTBEAT": self.heartbeat, "CTRL_TELEMETRY": self.telemetry,
                 "PLANT_TRUTH": self.truth, "CTRL_FRICTION": self.friction}
        if fam in table:
            return list(table[fam].values())
        return [self.codec.message(fam)]

    def kind_of(self, frame_id: int) -> tuple[str, int] | None:
        """(message family, node) for an id, e.g. ("DRIVE_FEEDBACK", 3); None if unknown."""
        return self._kind_by_id.get(frame_id)

    # -- encode ------------------------------------------------------------
    def encode(self, f: Frame) -> tuple[int, bytes]:
        """(arbitration id, payload) of a typed frame. CodecError if out of range."""
        if isinstance(f, Command):
            fc = self.command[f.node]
            return fc.frame_id, fc.pack(f.torque, int(f.enable), f.mode, f.counter)
        if isinstance(f, Telemetry):
            fid, m = self.telemetry[f.node].frame_id, self.telemetry_message(
                f.node, f.omega, f.alpha_hat, f.torque, f.ramp_state, f.kind,
                (f.stale, f.safe, f.slip, f.limit, f.bad_frame), f.tick,
            )
            return fid, bytes(m.data)
        if isinstance(f, Feedback):
            fc = self.feedback[f.node]
            return fc.frame_id, fc.pack(f.count, f.sample_time_us, f.status, f.sync)
        if isinstance(f, Sync):
            return self.sync.frame_id, self.sync.pack(f.counter)
        if isinstance(f, Heartbeat):
            fc = self.heartbeat[f.node]
            return fc.frame_id, fc.pack(f.state)
        if isinstance(f, CtrlStatus):
            return self.status.frame_id, self.status.pack(
                min(f.lateness_us, 65535), min(f.compute_us, 65535), f.overruns & 0xFFFF,
                f.dropped & 0xFF, f.counter,
            )
        if isinstance(f, CtrlRejects):
            return self.rejects.frame_id, self.rejects.pack(
                f.malformed & 0xFF, f.unknown & 0xFF, f.error_frames & 0xFF, f.feedback & 0xFF,
                f.foreign & 0xFF, f.tuning & 0xFF, f.bus_errors & 0xFF, f.drive_mismatch & 0x3F,
                int(f.foreign_seen), int(f.safe_stop))
        if isinstance(f, TuneRequest):
            return self.tune_req.frame_id, self.tune_req.pack(f.op, f.wheel, f.param, f.seq,
                                                              f.value)
        if isinstance(f, TuneResponse):
            return self.tune_resp.frame_id, self.tune_resp.pack(
                f.result, f.wheel, f.param, f.seq, f.value
            )
        if isinstance(f, PlantTruth):
            m = self.truth_message(f.node, f.slip_velocity, f.slip_distance, f.contact_work)
            return m.arbitration_id, bytes(m.data)
        if isinstance(f, CtrlFriction):
            m = self.friction_message(f.node, f.friction_s, f.friction_k, f.cycles, f.tick)
            return m.arbitration_id, bytes(m.data)
        raise TypeError(f"not a frame: {f!r}")

    def to_message(self, f: Frame, timestamp: float = 0.0) -> can.Message:
        """A ``can.Message`` (standard 11-bit id) carrying the frame."""
        fid, data = self.encode(f)
        return can.Message(
            timestamp=timestamp, arbitration_id=fid, data=data, is_extended_id=False,
            check=False,
        )

    def command_message(
        self, node: int, torque: float, enable: bool, mode: int, counter: int,
        timestamp: float = 0.0,
    ) -> can.Message:
        """Hot path: a DRIVE_COMMAND message without building a typed frame first."""
        fc = self.command[node]
        return can.Message(
            timestamp=timestamp, arbitration_id=fc.frame_id, is_extended_id=False, check=False,
            data=fc.pack(torque, int(enable), mode, counter),
        )

    def telemetry_message(
        self, node: int, omega: float, alpha_hat: float, torque: float, ramp_state: int, kind: int,
        flags: tuple[bool, bool, bool, bool, bool], tick: int, timestamp: float = 0.0,
    ) -> can.Message:
        """Hot path: CTRL_TELEMETRY; ``flags`` = (stale, safe, slip, limit, bad_frame).

        Values saturate at the DBC range rather than failing the tick.
        """
        fc = self.telemetry[node]
        o_lo, o_hi = self._omega_lim
        a_lo, a_hi = self._alpha_lim
        t_lo, t_hi = self._tq_lim
        st, sf, sl, li, bf = flags
        return can.Message(
            timestamp=timestamp, arbitration_id=fc.frame_id, is_extended_id=False, check=False,
            data=fc.pack(
                _clip(omega, o_lo, o_hi), _clip(alpha_hat, a_lo, a_hi), _clip(torque, t_lo, t_hi),
                ramp_state, kind, int(st), int(sf), int(sl), int(li), int(bf), tick,
            ),
        )

    def truth_message(self, node: int, slip_velocity: float, slip_distance: float,
                      contact_work: float, timestamp: float = 0.0) -> can.Message:
        """PLANT_TRUTH of one drive (simulation only); values saturate at the DBC range."""
        fc = self.truth[node]
        (v_lo, v_hi), (s_lo, s_hi), (w_lo, w_hi) = self._truth_lim
        return can.Message(
            timestamp=timestamp, arbitration_id=fc.frame_id, is_extended_id=False, check=False,
            data=fc.pack(_clip(slip_velocity, v_lo, v_hi), _clip(slip_distance, s_lo, s_hi),
                         _clip(contact_work, w_lo, w_hi)))

    def friction_message(self, node: int, friction_s: float, friction_k: float, cycles: int,
                         tick: int, timestamp: float = 0.0) -> can.Message:
        """CTRL_FRICTION of one selfcal wheel; the estimates [Nm] saturate at the DBC range."""
        fc = self.friction[node]
        lo, hi = self._friction_lim
        return can.Message(
            timestamp=timestamp, arbitration_id=fc.frame_id, is_extended_id=False, check=False,
            data=fc.pack(_clip(friction_s, lo, hi), _clip(friction_k, lo, hi), cycles & 0xFFFF,
                         tick & 0xFF))

    # -- decode ------------------------------------------------------------
    def from_message(self, msg: can.Message) -> Frame:
        """Typed frame of a received message; FrameError if unknown or malformed."""
        fid = msg.arbitration_id
        why = screen_frame(msg)
        if why == BAD_ID:
            raise FrameError(f"invalid arbitration id {fid!r}", "malformed")
        if why == ERROR_FRAME:
            raise FrameError("error frame", "malformed")
        if why == BAD_DATA:
            raise FrameError(f"0x{fid:03X}: payload is not bytes", "malformed")
        if why is not None:  # remote frame, extended id
            raise FrameError(f"unexpected frame 0x{fid:X}", "unknown")
        k = self._kind_by_id.get(msg.arbitration_id)
        if k is None:
            raise FrameError(f"unknown id 0x{msg.arbitration_id:03X}", "unknown")
        fam, node = k
        try:
            if fam == "DRIVE_FEEDBACK":
                return Feedback(node, *self.feedback[node].unpack(msg.data))
            if fam == "DRIVE_COMMAND":
                tq, en, mode, ctr = self.command[node].unpack(msg.data)
                return Command(node, tq, bool(en), mode, ctr)
            if fam == "SYNC":
                return Sync(self.sync.unpack(msg.data)[0])
            if fam == "CTRL_TELEMETRY":
                om, al, tq, rs, kd, st, sf, sl, li, bf, tk = self.telemetry[node].unpack(msg.data)
                return Telemetry(node, om, al, tq, rs, kd, bool(st), bool(sf), bool(sl), bool(li),
                                 bool(bf), tk)
            if fam == "DRIVE_HEARTBEAT":
                return Heartbeat(node, self.heartbeat[node].unpack(msg.data)[0])
            if fam == "PLANT_TRUTH":
                return PlantTruth(node, *self.truth[node].unpack(msg.data))
            if fam == "CTRL_FRICTION":
                return CtrlFriction(node, *self.friction[node].unpack(msg.data))
            if fam == "CTRL_STATUS":
                return CtrlStatus(*self.status.unpack(msg.data))
            if fam == "CTRL_REJECTS":
                ma, un, er, fb, fo_n, tu, be, dm, fo, ss = self.rejects.unpack(msg.data)
                return CtrlRejects(ma, un, er, fb, fo_n, tu, be, dm, bool(fo), bool(ss))
            if fam == "TUNE_REQUEST":
                return TuneRequest(*self.tune_req.unpack(msg.data))
            return TuneResponse(*self.tune_resp.unpack(msg.data))
        except CodecError as exc:
            raise FrameError(str(exc), "malformed") from exc

    def choices(self, message: str, signal: str) -> dict[str, int]:
        """Value table of a signal as {label: value}, from the DBC."""
        sig = self.codec.db.get_message_by_name(message).get_signal_by_name(signal)
        return {str(label): int(value) for value, label in (sig.choices or {}).items()}
