"""The drive emulator's library entry point: ``stickslip emulate`` is a click shell over
:func:`prepare_emulator` and :func:`run_emulator`; the harnesses start it as a child process,
``python -m stickslip_sim.emulate OPTIONS_JSON`` (:func:`emulator_main`, through
:func:`stickslip_fw.runtime.entry.child_main`).
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import can
from stickslip_fw.runtime.stop import EarlySignals

__all__ = ["EmulatorSetup", "emulator_main", "prepare_emulator", "run_emulator"]


@dataclass(frozen=True)
class EmulatorSetup:
    """What :func:`prepare_emulator` checked before any bus opens."""

    cfg: Any  # RobotConfig
    emulator: Any  # EmulatorConfig
    plant: Any  # the plant behind the drives
    until: Any  # the stop rule (a finish line) or None
    profile: str
    scale: Any  # TorqueScale, or None: the profile's commands carry Nm
    #: a line for stderr when [emulator] plant_dt overrides the plant's own step, else None
    step_note: str | None = None


def prepare_emulator(cfg: Any, *, plant: str | None = None,
                     nodes: Sequence[int] | None = None, until_finish: bool = False,
                     profile: str | None = None, rated_torque: float | None = None,
                     gear_ratio: float | None = None,
                     efficiency: float | None = None) -> EmulatorSetup:
    """The emulator config, the plant and the torque scale of ``cfg`` with the options'
    overrides; a plant that cannot be built fails here, before the bus opens. ValueError for
    ``until_finish`` with a plant that has no body (the message names the plant)."""
    from stickslip_fw.config import NODES
    from stickslip_fw.profiles.registry import plugin
    from stickslip_fw.wire.ds402 import TorqueScale

    from stickslip_sim.config import build_plant, emulator_config_of, own_step

    ecfg = emulator_config_of(cfg)  # ConfigError: one line naming the file and key
    if plant is not None:
        ecfg = dataclasses.replace(ecfg, plant=plant)
    the_plant = build_plant(ecfg, nodes if nodes is not None else NODES)
    own = own_step(ecfg.plant)
    note = None
    if ecfg.plant_dt is not None and own is not None and ecfg.plant_dt != own:
        note = (f"emulate: plant {ecfg.plant!r} steps at {ecfg.plant_dt * 1e3:g} ms, set by "
                f"[emulator] plant_dt (its own step: {own * 1e3:g} ms)")
    until = None
    if until_finish:
        if the_plant.body() is None:
            raise ValueError(f"needs a plant with a body (--plant stairs), not {ecfg.plant!r}")
        from stickslip_sim.stairs.scenario import StairsScenario

        until = StairsScenario().finish_rule()
    dc = cfg.drives  # the units the master uses: one source for both ends of the bus
    profile = profile if profile is not None else dc.profile
    scale = plugin(profile).torque_scale(dc)  # None: the profile's commands carry Nm
    if scale is not None:
        scale = TorqueScale(rated_torque if rated_torque is not None else scale.rated_torque,
                            gear_ratio if gear_ratio is not None else scale.gear_ratio,
                            efficiency if efficiency is not None else scale.efficiency)
    return EmulatorSetup(cfg, ecfg, the_plant, until, profile, scale, note)


def run_emulator(setup: EmulatorSetup, bus: can.BusABC, *, adapter: Any = None,
                 nodes: Sequence[int] | None = None,
                 silence: Sequence[tuple[int, float, float]] = (), rt_priority: int = 0,
                 kernel_rx_time: bool = True, truth: bool = True,
                 duration: float | None = None,
                 early: EarlySignals | None = None) -> dict[str, Any]:
    """Play the drives of ``setup`` on ``bus`` until a stop signal, ``duration`` [s] or the
    stop rule; the exit summary (with ``rt``: the real-time settings applied)."""
    from stickslip_fw.runtime.rt import RtConfig

    from stickslip_sim.harness.realtime import RealtimeEmulator

    if adapter is None:
        from stickslip_fw.wire.frames import CanAdapter

        adapter = CanAdapter()
    emu = RealtimeEmulator(setup.cfg, bus, nodes=None if nodes is None else tuple(nodes),
                           adapter=adapter, silence=list(silence),
                           emulator=setup.emulator, plant=setup.plant, until=setup.until,
                           kernel_rx_time=kernel_rx_time, profile=setup.profile,
                           scale=setup.scale, truth=truth)
    if early is not None:
        early.forward_to(emu)
    summary: dict[str, Any] = emu.run(duration, rt=RtConfig(priority=rt_priority, mlockall=True)
                                      if rt_priority else None)
    rep = emu.rt_report
    if rep is not None:
        summary["rt"] = {s.name: s.applied for s in rep.steps if s.requested}
    summary["plant_dt_s"] = setup.plant.dt
    summary["plant_dt_from"] = ("[emulator] plant_dt" if setup.emulator.plant_dt is not None
                                else f"the {setup.emulator.plant} plant's own")
    return summary


def emulator_main(config: str | None = None, interface: str | None = None,
                  channel: str | None = None, bitrate: int | None = None,
                  duration: float | None = None, plant: str | None = None,
                  nodes: Sequence[int] | None = None,
                  silence: Sequence[Sequence[float]] = (), rt_priority: int = 0,
                  until_finish: bool = False, kernel_rx_time: bool = True,
                  profile: str | None = None, rated_torque: float | None = None,
                  gear_ratio: float | None = None, efficiency: float | None = None,
                  truth: bool = True, stats_json: str | None = None,
                  force: bool = False) -> dict[str, Any]:
    """The emulator as a child process (the options of ``stickslip emulate``, by keyword;
    ``silence``: [node, from, to] triples [s]); the summary."""
    from stickslip_fw.runtime.entry import check_outputs, load, open_bus_of, write_summary

    early = EarlySignals()
    try:
        cfg = load(config)
        setup = prepare_emulator(cfg, plant=plant, nodes=nodes, until_finish=until_finish,
                                 profile=profile, rated_torque=rated_torque,
                                 gear_ratio=gear_ratio, efficiency=efficiency)
        if setup.step_note is not None:
            sys.stderr.write(setup.step_note + "\n")
        check_outputs(force, stats_json)
        bus = open_bus_of(cfg, interface, channel, bitrate)
        try:
            summary = run_emulator(
                setup, bus, nodes=nodes,
                silence=[(int(n), float(a), float(b)) for n, a, b in silence],
                rt_priority=rt_priority, kernel_rx_time=kernel_rx_time, truth=truth,
                duration=duration, early=early)
        finally:
            bus.shutdown()
    finally:
        early.restore()
    write_summary(stats_json, summary, force)
    return summary


if __name__ == "__main__":
    from stickslip_fw.runtime.entry import child_main

    sys.exit(child_main(emulator_main))
