"""The bus the cross-process HIL tests run on, chosen once for every HIL module."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
from stickslip_fw.runtime.bus import kernel_has_can
from stickslip_fw.runtime.netns import can_make_netns, enter_private_netns_cmd
from stickslip_sim.harness.launch import UDP_CHANNEL

DRIVER = Path(__file__).parent / "hil" / "driver.py"

NO_HIL = ("no vcan0 and no private network namespace possible (not root, no user "
          "namespaces)")


PSI_CPU = Path("/proc/pressure/cpu")
#: the CPU pressure over a run above which a claim that the host's timing decides is not
#: judged (skipped, with the figure): the share of the run's wall time during which some
#: runnable task waited for a CPU (the kernel's PSI "some" line); without PSI, a 1-minute
#: load average above the number of cores
LOADED_PRESSURE = 0.25


def _psi_some_us() -> int | None:
    try:
        line = PSI_CPU.read_text().splitlines()[0]
    except (OSError, IndexError):
        return None
    return int(line.rsplit("total=", 1)[1])


class HostLoad:
    """The host's load over a window (a run), measured from the kernel: CPU pressure (PSI)
    and the load average. Starts when made; :meth:`stop` ends the window (else: now)."""

    def __init__(self) -> None:
        self.cores = len(os.sched_getaffinity(0))
        self._t0, self._psi0 = time.monotonic(), _psi_some_us()
        self._end: tuple[float, int | None, float] | None = None

    def stop(self) -> HostLoad:
        self._end = (time.monotonic(), _psi_some_us(), os.getloadavg()[0])
        return self

    def _now(self) -> tuple[float, int | None, float]:
        return self._end or (time.monotonic(), _psi_some_us(), os.getloadavg()[0])

    @property
    def pressure(self) -> float | None:
        """Share of the window during which some task waited for a CPU (None: no PSI)."""
        t1, psi1, _ = self._now()
        if self._psi0 is None or psi1 is None or t1 <= self._t0:
            return None
        return (psi1 - self._psi0) * 1e-6 / (t1 - self._t0)

    @property
    def loaded(self) -> bool:
        p = self.pressure
        return p > LOADED_PRESSURE if p is not None else self._now()[2] > self.cores

    def describe(self) -> str:
        t1, _, avg = self._now()
        p = self.pressure
        cpu = (f"some task waited for a CPU {p * 100:.0f} % of the {t1 - self._t0:.0f} s"
               if p is not None else "no CPU pressure figure")
        return f"{cpu}, load average {avg:.1f} on {self.cores} cores"


def timing_claim(load: HostLoad, claim: str, ok: bool, detail: object = "") -> None:
    """Judge a claim that the host's timing decides (docs/testing.md): it holds; or the host
    was loaded during the run (:data:`LOADED_PRESSURE`) and the test is skipped, in one line
    naming the measured load; or it fails, with the load it failed under."""
    if ok:
        return
    if load.loaded:
        pytest.skip(f"host too loaded for a timing claim ({claim}): {load.describe()}")
    raise AssertionError(f"{claim}: {detail} (the host was not loaded: {load.describe()})")


def hil_env() -> tuple[list[str], str, str] | None:
    """(prefix, interface, channel): vcan0 where the kernel has it, else udp_multicast in a
    private network namespace (prefix ``["netns"]``); None if neither is possible."""
    if kernel_has_can() and Path("/sys/class/net/vcan0").exists():
        return [], "socketcan", "vcan0"
    if can_make_netns():
        return ["netns"], "udp_multicast", UDP_CHANNEL
    return None



def run_driver(driver: Path, out: Path, timeout: float) -> dict[str, Any]:
    """Run a cross-process driver script (tests/hil/*_driver.py) as ``driver OUT IFACE
    CHANNEL`` in a private network namespace where one is needed, and return its
    ``OUT/result.json`` (skip when this host has no bus for it). The driver's stderr tail is
    in the message of a failed run."""
    env = hil_env()
    if env is None:
        pytest.skip(NO_HIL)
    prefix, iface, channel = env
    argv = [sys.executable, str(driver), str(out), iface, channel]
    r = subprocess.run(enter_private_netns_cmd(argv) if prefix else argv,
                       capture_output=True, text=True, timeout=timeout)
    result = out / "result.json"
    assert result.exists(), r.stderr[-3000:]
    data: dict[str, Any] = json.loads(result.read_text())
    assert r.returncode == 0, (r.stderr[-3000:], data.get("steps", [])[-1:])
    return data


def driver_steps(res: dict[str, Any], *argv: str) -> list[dict[str, Any]]:
    """A driver's steps whose command line starts with ``stickslip ARGV``."""
    n = len(argv) + 1
    return [s for s in res["steps"] if s["argv"][:n] == ["stickslip", *argv]]


def step_value(step: dict[str, Any]) -> int:
    """The ``value`` of a step's JSON output (a ``drives get --json``), which must be rc 0."""
    assert step["rc"] == 0, step
    return int(json.loads(step["out"])["value"])

def run_hil(out: Path, duration: float, controller: str, dbc: Path,
            config: Path | None = None) -> dict[str, Any]:
    """One phase of tests/hil/driver.py (daemon, emulator, logger as processes) in the HIL
    bus environment; its result with the bus log decoded through ``dbc`` (``decoded``:
    (t, id, signals) per frame) and the host's load over the run (``host_load``, a
    :class:`HostLoad`). Skips the test if no environment is possible."""
    env = hil_env()
    if env is None:
        pytest.skip(NO_HIL)
    prefix, iface, channel = env
    argv = [sys.executable, str(DRIVER), str(out), str(duration), controller, iface, channel]
    if config is not None:
        argv.append(str(config))
    cmd = enter_private_netns_cmd(argv) if prefix else argv
    load = HostLoad()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 120)
    load.stop()
    assert r.returncode == 0, r.stderr[-2000:]
    res: dict[str, Any] = json.loads((out / "result.json").read_text())
    res["host_load"] = load  # the host's load over the run (timing_claim)
    db = cantools.database.load_file(str(dbc))
    frames = []
    with can.LogReader(res["log"]) as reader:
        for m in reader:
            frames.append((m.timestamp, m.arbitration_id,
                           db.decode_message(m.arbitration_id, m.data, decode_choices=False)))
    res["decoded"] = frames
    return res


def threshold_switches(telemetry: list[list[dict[str, float]]], alpha_max: float,
                       alpha_min: float, res: float = 0.01,
                       stepped: list[list[bool]] | None = None) -> int:
    """Check the literal eq. 15 on telemetry (one list of CTRL_TELEMETRY signals per wheel):
    st_{k+1} = 2 iff a_k > alpha_max, 3 iff a_k < alpha_min, else st_k (``res``: the
    telemetry resolution of alpha_hat [rad/s^2]); the number of state switches.
    ``stepped``: per wheel and tick, whether its controller stepped (see :func:`not_stepped`:
    not on the priming tick after a loop gap, nor while its drive holds the wheel)."""
    switches = 0
    for w, tel in enumerate(telemetry):
        for k, (a, b) in enumerate(itertools.pairwise(tel), start=1):
            if a["flag_stale"] or b["flag_stale"]:
                continue  # the controller did not step on a stale tick
            if stepped is not None and not stepped[w][k]:
                continue  # nor after a gap or on a held wheel: it kept its state
            if a["alpha_hat"] > alpha_max + res:
                assert b["ramp_state"] == 2, (w, k, a, b)
            elif a["alpha_hat"] < alpha_min - res:
                assert b["ramp_state"] == 3, (w, k, a, b)
            elif alpha_min + res < a["alpha_hat"] < alpha_max - res:
                assert b["ramp_state"] == a["ramp_state"], (w, k, a, b)
            switches += a["ramp_state"] != b["ramp_state"]
    return switches


def by_tick(res: dict[str, Any]) -> list[list[tuple[int, dict[str, float]]]]:
    """The decoded bus log from the first SYNC on, in SYNC-started groups of (id, signals)."""
    out: list[list[tuple[int, dict[str, float]]]] = []
    for _, fid, sig in res["decoded"]:
        if fid == 0x080:
            out.append([])
        if out:
            out[-1].append((fid, sig))
    return out


#: the drives' command ids (native DRIVE_COMMAND_n, cia402 RPDO1 of node n)
COMMAND_IDS = frozenset(range(0x201, 0x207))

Frames = list[tuple[int, dict[str, float]]]


def split_end(res: dict[str, Any]) -> tuple[list[Frames], Frames]:
    """The end of a run over the bus (docs/daemon.md, "The end of a run"): the daemon's
    ``ticks`` control ticks (each its SYNC-started group of (id, signals)) and the stop's frames.

    The stop begins with the daemon's first frame after its last control tick: the shutdown's
    zero torque + disable command to every drive, sent before the stop's first SYNC, so in the
    last control tick's group (there a drive's second command); every later SYNC's group is
    the stop's. A control tick has one command per drive. The frames that answer the last
    control SYNC (feedback, plant truth) stay in that tick wherever the logger put them.
    """
    groups = by_tick(res)
    n = res["daemon"]["ticks"]
    ticks = [list(g) for g in groups[:n]]
    stop: Frames = []
    if ticks:
        seen: set[int] = set()
        keep: Frames = []
        for fid, sig in ticks[-1]:
            if fid in COMMAND_IDS:
                if fid in seen or stop:
                    stop.append((fid, sig))
                    continue
                seen.add(fid)
            keep.append((fid, sig))
        ticks[-1] = keep
    for g in groups[n:]:
        stop.extend(g)
    return ticks, stop


def undisturbed_ticks(res: dict[str, Any], profile: str = "native") -> int:
    """How many ticks from the first one the host left undisturbed, from the bus log alone.

    A tick is disturbed by a skipped deadline (the SYNC counter jumps), a drive's answer that
    missed the collect phase (a wheel's telemetry flags it stale) or, for the native drives
    (which stamp their sample; CiA 402 drives do not), a sample off the lockstep grid (a drive's
    sample time not k periods after its first: the emulator put that SYNC into another plant
    step than lockstep does). Up to the first disturbed tick the run over the bus must be the
    lockstep run, command for command; after it, the two are different runs of a chaotic
    system, and only invariants can be compared.
    """
    ticks = split_end(res)[0]
    period_us = round(res["daemon"]["period_s"] * 1e6)
    native = profile == "native"
    first: dict[int, int] = {}
    prev = None
    for k, tick in enumerate(ticks):
        counter = int(tick[0][1]["sync_counter"])
        # consecutive counters: native 8 bits, CiA 301's SYNC counter 1..240
        if prev is not None and counter != ((prev + 1) % 256 if native else prev % 240 + 1):
            return k
        prev = counter
        for fid, sig in tick:
            if 0x690 < fid <= 0x696 and sig["flag_stale"]:
                return k
            if native and 0x180 < fid <= 0x186:
                st = int(sig["sample_time"])
                t0 = first.setdefault(fid, st - k * period_us)
                if (st - t0) % (1 << 20) != (k * period_us) % (1 << 20):
                    return k
    return len(ticks)


def not_stepped(run: dict[str, Any]) -> list[set[int]]:
    """Per tick of the log, the wheels whose controller did not step (the node holds the last
    command): a stale tick; the first tick after a loop gap (the SYNCs more than 1.5 periods
    apart: the encoder is re-primed); a drive that reports its watchdog hold (native status
    bit 2) or is not in OPERATION ENABLED (cia402 statusword), and the tick after it (the
    controller resumes bumplessly from the held command)."""
    period = run["daemon"]["period_s"]
    out: list[set[int]] = []
    t_prev = None
    held_before: set[int] = set()
    tick: set[int] = set()
    for t, i, sig in run["decoded"]:
        if i == 0x080:
            gap = t_prev is not None and t - t_prev > 1.5 * period
            t_prev = t
            tick = set(range(1, 7)) if gap else set(held_before)
            held_before = set()
            out.append(tick)
        elif not out:
            continue
        elif 0x690 < i <= 0x696 and sig["flag_stale"]:
            tick.add(i - 0x690)
        elif 0x180 < i <= 0x186:
            st = int(sig["status"]) if "status" in sig else None
            held = (st is not None and bool(st & 0b100)) or (
                "statusword" in sig and int(sig["statusword"]) & 0x6F != 0x27)
            if held:
                tick.add(i - 0x180)
                held_before.add(i - 0x180)
    return out
