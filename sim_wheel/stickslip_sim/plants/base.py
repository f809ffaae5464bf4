"""The drive/plant seam: what every plant behind the drive emulator offers.

One :class:`Plant` sits behind all drives. Per plant step the owner (a
:class:`~stickslip_sim.drives.model.DriveBank`) asks every drive for the torque it applies from that
wheel's ``theta``/``omega``, then calls ``plant.step(torques)`` once: the plant advances all
wheels together, so a coupled robot model (the body couples the wheels) fits behind the same
drives as independent single wheels.

Implementations here: :class:`IndependentWheels` (any number of single-wheel plants of eq. 1,
uncoupled). The robot on stairs (``stickslip_sim.stairs``) implements the same protocol.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from stickslip_sim.plants.wheel import WheelPlant, WheelState

__all__ = ["PLANT_DT", "IndependentWheels", "Plant", "WheelTruth"]

PLANT_DT = 1e-3  # [s] default plant integration step (Table 2: 1 ms)


@dataclass(frozen=True, slots=True)
class WheelTruth:
    """Plant truth of one wheel at one instant (what simulated traces and metrics report)."""

    slip_velocity: float  # [m/s] r omega - v at the contact
    traction: float  # [N] traction force at the contact
    normal_force: float  # [N]
    mu_s_n: float  # [N] maximum static friction force mu_s N
    mu_k_n: float  # [N] kinetic friction force mu_k N
    slip_distance: float  # [m] integral |v_slip| dt so far
    contact_work: float  # [J] dissipated at the contact so far
    work_in: float  # [J] drive work, integral tau omega dt so far
    x: float  # [m] travel of the wheel's body (0 for a blocked wheel)
    arc: float  # [m] r * theta


@runtime_checkable
class Plant(Protocol):
    """Contract of a plant behind the drives: all wheels advance together, one ``dt`` per step."""

    nodes: tuple[int, ...]  # drive node ids this plant has wheels for
    dt: float  # [s] integration step

    @property
    def t(self) -> float:
        """Plant time [s]."""
        ...

    def theta(self, node: int) -> float:
        """Wheel angle [rad] as its encoder measures it (relative to its mount)."""
        ...

    def omega(self, node: int) -> float:
        """Rate of :meth:`theta` [rad/s]."""
        ...

    def step(self, torques: Mapping[int, float]) -> None:
        """Advance ALL wheels together by one ``dt``; ``torques`` [Nm] per node, held."""
        ...

    def truth(self, node: int) -> WheelTruth:
        """Plant truth of one wheel now."""
        ...

    def body(self) -> tuple[float, float, float] | None:
        """``(x [m], z [m], pitch [rad])`` of the robot body; None for wheel plants."""
        ...


class IndependentWheels:
    """Uncoupled single-wheel plants (eq. 1), one :class:`WheelState` per node, one model.

    Each step is exactly ``plant.step(state, torque, dt)`` per wheel, so a wheel's states are
    bit for bit those of stepping its :class:`WheelPlant` alone. A node missing from the
    torques of a step gets 0 Nm.
    """

    __slots__ = ("_states", "_t", "dt", "nodes", "plant")

    def __init__(
        self,
        plant: WheelPlant,
        nodes: Iterable[int],
        dt: float = PLANT_DT,
        states: Mapping[int, WheelState] | None = None,
    ) -> None:
        self.plant = plant
        self.nodes = tuple(nodes)
        if len(set(self.nodes)) != len(self.nodes):
            raise ValueError(f"nodes: must be distinct, got {self.nodes!r}")
        if isinstance(dt, bool) or not isinstance(dt, int | float) or not 0.0 < dt < 1.0:
            raise ValueError(f"dt: must be a number in (0, 1) s, got {dt!r}")
        self.dt = float(dt)
        given = dict(states) if states is not None else {}
        for n in given:
            if n not in self.nodes:
                raise ValueError(f"states: node {n} is not one of the plant's nodes")
        self._states = {n: given.get(n) or plant.initial_state() for n in self.nodes}
        ts = {s.t for s in self._states.values()}
        if len(ts) > 1:
            raise ValueError(f"states: all wheels must start at the same time, got {sorted(ts)}")
        self._t = ts.pop() if ts else 0.0

    @property
    def t(self) -> float:
        """Plant time [s]."""
        return self._t

    def state(self, node: int) -> WheelState:
        """The full :class:`WheelState` of one wheel (energy bookkeeping included)."""
        return self._states[node]

    def theta(self, node: int) -> float:
        """Wheel angle [rad]."""
        return self._states[node].theta

    def omega(self, node: int) -> float:
        """Wheel speed [rad/s]."""
        return self._states[node].omega

    def step(self, torques: Mapping[int, float]) -> None:
        """One ``dt`` for every wheel with its torque [Nm] (0 if absent)."""
        step = self.plant.step
        dt = self.dt
        states = self._states
        for k, st in states.items():
            states[k] = step(st, torques.get(k, 0.0), dt)
        self._t += dt

    def step_held(self, torques: Mapping[int, float], n: int) -> None:
        """``n`` steps with ``torques`` [Nm] held: bit for bit ``n`` :meth:`step` calls.

        Not part of :class:`Plant`; a :class:`~stickslip_sim.drives.model.DriveBank` uses it, when a
        plant has it, for spans over which no drive's torque depends on the wheel.
        """
        steps = self.plant.steps
        dt = self.dt
        states = self._states
        for k, st in states.items():
            states[k] = steps(st, torques.get(k, 0.0), n, dt)
        t = self._t
        for _ in range(n):
            t += dt  # as the wheels' own clocks
        self._t = t

    def truth(self, node: int) -> WheelTruth:
        """Plant truth of one wheel now."""
        s = self._states[node]
        return WheelTruth(s.slip_velocity, s.traction, s.normal_force, s.mu_s_n, s.mu_k_n,
                          s.slip_distance, s.contact_loss, s.work_in, s.x,
                          self.plant.params.r * s.theta)

    def body(self) -> None:
        """Wheel plants have no robot body."""
        return None
