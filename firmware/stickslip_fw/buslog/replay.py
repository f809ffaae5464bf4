"""Offline replay of a recorded bus log through the controller node.

The recorded drives' feedback is fed, tick by tick, into the same
:class:`stickslip_fw.node.ControllerNode` the daemon and the lockstep runner drive
(``start_tick`` / ``handle`` / ``finish_tick``; no clock, no bus), and its torque commands are
compared with the DRIVE_COMMAND frames the recorded controller sent.

Ticks come from the log: each SYNC of the recorded controller opens one. The feedback frames
answering that SYNC that were recorded *before* the controller's first command of the tick are
what the controller collected (later ones reached it after its collect deadline and are not
fed, as in the daemon). A tick ends at its first DRIVE_COMMAND (or at the next SYNC). The
comparison ends at the recorded controller's shutdown (its first disable command). A gap
between two recorded SYNCs longer than 1.5 periods is passed to ``note_gap`` as the daemon
does. Both torques are compared at the DBC's resolution (the replayed command is encoded and
decoded through the same codec as the recorded one), together with the command mode.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from stickslip_fw.config import RobotConfig, config_from_dict, default_config, wheel_setups
from stickslip_fw.node import ControllerNode
from stickslip_fw.wire.frames import CanAdapter, Command
from stickslip_fw.wire.screen import screen_frame

__all__ = ["Divergence", "ReplayResult", "load_replay_config", "plot_replay", "replay",
           "replay_log"]


@dataclass(frozen=True, slots=True)
class Divergence:
    """One wheel in one tick: the replayed command against the recorded one."""

    tick: int  # index of the tick in the log (0 = first SYNC)
    t: float  # [s] time of its SYNC, relative to the first SYNC
    wheel: int
    replayed: float  # [Nm]
    recorded: float  # [Nm]
    replayed_mode: int
    recorded_mode: int

    @property
    def diff(self) -> float:  # [Nm]
        return abs(self.replayed - self.recorded)

    def as_dict(self) -> dict[str, Any]:
        return {"tick": self.tick, "t": round(self.t, 6), "wheel": self.wheel,
                "replayed": self.replayed, "recorded": self.recorded,
                "diff": round(self.diff, 9), "replayed_mode": self.replayed_mode,
                "recorded_mode": self.recorded_mode}


@dataclass
class ReplayResult:
    """Tick-by-tick comparison; ``series[wheel]`` = [(t, replayed, recorded), ...]."""

    ticks: int = 0  # recorded SYNCs replayed
    compared: int = 0  # (tick, wheel) pairs with both a recorded and a replayed command
    missing_recorded: int = 0  # replayed commands the log has no recorded command for
    first: Divergence | None = None
    largest: Divergence | None = None
    tolerance: float = 0.0  # [Nm]
    shutdown_tick: int | None = None  # the recorded controller's shutdown began here
    series: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)

    @property
    def diverged(self) -> bool:
        return self.first is not None

    def as_dict(self) -> dict[str, Any]:
        return {"ticks": self.ticks, "compared": self.compared,
                "missing_recorded": self.missing_recorded, "tolerance": self.tolerance,
                "shutdown_tick": self.shutdown_tick,
                "diverged": self.diverged,
                "first_divergence": None if self.first is None else self.first.as_dict(),
                "largest_difference": None if self.largest is None else self.largest.as_dict()}

    def lines(self) -> list[str]:
        """Two lines for humans: the first divergence, the largest difference."""
        if self.first is None:
            first = (f"no divergence: {self.compared} commands over {self.ticks} ticks "
                     f"match within {self.tolerance:g} Nm")
        else:
            d = self.first
            first = (f"first divergence: tick {d.tick} (t {d.t:.3f} s), wheel {d.wheel}: "
                     f"replayed {d.replayed:.3f} Nm (mode {d.replayed_mode}), recorded "
                     f"{d.recorded:.3f} Nm (mode {d.recorded_mode})")
        if self.largest is None:
            largest = "largest difference: none (no commands compared)"
        else:
            d = self.largest
            largest = (f"largest difference: {d.diff:.3f} Nm at tick {d.tick} (t {d.t:.3f} s), "
                       f"wheel {d.wheel}")
        return [first, largest]


def load_replay_config(config: Path | None, params: Path | None) -> RobotConfig:
    """The config the recorded run used (default: the built-in one) with ``params``' tables
    merged over it key by key (e.g. ``[traction] k_i = 5``). Validated as the daemon's."""
    from stickslip_fw.config import ConfigError, read_config_text

    data: dict[str, Any] = {}
    name = "defaults"
    for p in (config, params):
        if p is None:
            continue
        try:
            over = tomllib.loads(read_config_text(p))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(str(p), f"not valid TOML: {exc}") from None
        for k, v in over.items():
            if isinstance(v, dict) and isinstance(data.get(k), dict):
                data[k] = {**data[k], **v}
            else:
                data[k] = v
        name = str(p) if name == "defaults" else f"{name} + {p}"
    if not data:
        return default_config()
    return config_from_dict(data, name, config.resolve() if config is not None else None)


def replay(messages: Iterable[can.Message], cfg: RobotConfig, *,
           controller: str | None = None, adapter: CanAdapter | None = None,
           tolerance: float = 1e-9, profile: str | None = None,
           where: str = "the log") -> ReplayResult:
    """Replay ``messages`` (a recorded bus log, in order) through a fresh ControllerNode.

    ``profile``: the drive profile of the log (default: told from the log,
    :func:`~stickslip_fw.buslog.profile.detect_profile`); ``adapter`` is used when its DBC
    carries that profile. cia402: TPDO1s are the feedback, heartbeats, EMCYs and SDO answers
    go to the profile too, RPDO1s are the commands (per mille compared in Nm at the wheel
    through ``[drives]``' torque scale). A ``profile`` the log's frames contradict is a
    one-line ValueError naming ``where``
    (:func:`~stickslip_fw.buslog.profile.check_log_profile`)."""
    from stickslip_fw.buslog.profile import check_log_profile, log_profile, told_profile
    from stickslip_fw.profiles.registry import DEFAULT_PROFILE

    messages = list(messages)
    told = told_profile(messages)
    if profile is None:
        profile = told or DEFAULT_PROFILE
    check_log_profile(profile, told, where)
    lp = log_profile(profile, cfg.drives, adapter)
    pl = lp.plugin
    ad, prof = pl.make(cfg.drives, cfg.loop.period, lp.adapter)
    pl.prepare_replay(prof, cfg.drives, lp.scale)  # as the boot leaves it (cia402: 0x6072)
    node = ControllerNode(wheel_setups(cfg, controller), ad, cfg.loop.period,
                          cfg.drives.counts_per_rev, tuning=None, integrity=None,
                          profile=prof)
    read_command = pl.command_reader(ad, lp.scale)
    period = cfg.loop.period
    sync_id = prof.sync_id
    fb_ids = set(prof.feedback_ids)
    cmd_ids = set(prof.command_ids)
    passive_ids = set(prof.passive_ids)  # heartbeats, EMCY: the profile judges them
    res = ReplayResult(tolerance=tolerance)
    res.series = {n: [] for n in node.wheels}

    tick = -1  # index of the open tick
    counter = -1  # its SYNC counter
    t_sync = 0.0
    t_first: float | None = None
    last_sync_ts: float | None = None
    finished = True
    replayed: dict[int, Command] = {}

    def finish() -> None:
        nonlocal finished
        finished = True
        replayed.clear()
        for m in node.finish_tick(t_sync):
            if m.arbitration_id in cmd_ids:
                f = read_command(m)  # through the codec: the DBC's resolution
                replayed[f.node] = f

    for msg in messages:
        fid = msg.arbitration_id
        if screen_frame(msg) is not None:
            continue
        if fid == sync_id:
            try:
                counter = pl.sync_counter(ad, msg)  # -1: the commands carry no counter
            except Exception:
                continue
            if not finished:
                finish()
            tick += 1
            res.ticks += 1
            if t_first is None:
                t_first = msg.timestamp
                if counter >= 0:
                    node.tick = counter - 1  # a log that starts mid-run: take the counter
            t_sync = msg.timestamp - t_first
            node.start_tick(t_sync)
            if last_sync_ts is not None and msg.timestamp - last_sync_ts > 1.5 * period:
                node.note_gap(msg.timestamp - last_sync_ts)
            last_sync_ts = msg.timestamp
            finished = False
            replayed.clear()
        elif fid in fb_ids:
            if tick >= 0 and not finished:
                node.handle(msg)
        elif fid in passive_ids:
            if tick >= 0:
                node.handle(msg)
        elif fid in cmd_ids:
            try:
                rec = read_command(msg)
            except Exception:
                continue
            if not rec.enable:
                # the recorded controller stopped (the daemon's shutdown: zero torque and
                # disable to every drive); nothing after it is the control loop
                res.shutdown_tick = tick + 1 if finished else tick
                res.ticks = res.shutdown_tick
                break
            if tick < 0 or (rec.counter >= 0 and (rec.counter & 0xFF) != counter):
                continue  # a command of a tick before the log's first SYNC, or stale
            if not finished:
                finish()
            mine = replayed.pop(rec.node, None)
            if mine is None:
                res.missing_recorded += 1
                continue
            res.compared += 1
            res.series.setdefault(rec.node, []).append((t_sync, mine.torque, rec.torque))
            d = Divergence(tick, t_sync, rec.node, mine.torque, rec.torque, mine.mode, rec.mode)
            if d.diff > tolerance or mine.mode != rec.mode:
                if res.first is None:
                    res.first = d
            if res.largest is None or d.diff > res.largest.diff:
                res.largest = d
    return res


def replay_log(path: str | Path, cfg: RobotConfig, **kw: Any) -> ReplayResult:
    """:func:`replay` of a log file (any format :func:`~stickslip_fw.buslog.logio.iter_log`
    reads)."""
    from stickslip_fw.buslog.logio import iter_log

    return replay(iter_log(path), cfg, where=Path(path).name, **kw)


def plot_replay(res: ReplayResult, out: Path, *, title: str = "",
                wheels: Sequence[int] | None = None) -> None:
    """Recorded and replayed torque per wheel (one panel each) and their difference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ws = [w for w in (wheels or sorted(res.series)) if res.series.get(w)]
    if not ws:
        raise ValueError("nothing to plot: no commands were compared")
    fig, axes = plt.subplots(len(ws) + 1, 1, sharex=True, figsize=(9, 1.8 * (len(ws) + 1)),
                             squeeze=False)
    for ax, w in zip(axes[:-1, 0], ws, strict=True):
        t, a, b = zip(*res.series[w], strict=True)
        ax.plot(t, b, "-", color="0.3", lw=2.0, label="recorded")
        ax.plot(t, a, "--", color="tab:red", lw=1.0, label="replayed")
        ax.set_ylabel(f"wheel {w}\ntorque [Nm]")
        ax.legend(loc="upper right", fontsize=7)
    ax = axes[-1, 0]
    styles = ["-", "--", ":", "-."]
    for i, w in enumerate(ws):
        t, a, b = zip(*res.series[w], strict=True)
        ax.plot(t, [x - y for x, y in zip(a, b, strict=True)], styles[i % 4], lw=1.0,
                label=f"wheel {w}")
    ax.set_ylabel("replayed -\nrecorded [Nm]")
    ax.set_xlabel("t [s] (from the first SYNC)")
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    if res.first is not None:
        for a in axes[:, 0]:
            a.axvline(res.first.t, color="tab:orange", lw=0.8)
    fig.suptitle(title or "replay: recorded vs replayed torque commands")
    fig.tight_layout()
    from stickslip_fw.files import write_via

    out = Path(out)
    try:
        write_via(out, lambda tmp: fig.savefig(tmp, format=out.suffix.lstrip(".").lower()
                                               or "png"), force=True)
    finally:
        plt.close(fig)

