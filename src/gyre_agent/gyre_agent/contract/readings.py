"""Readings: what N robots sense at one time, in SI units (the observation builder's input)."""
from __future__ import annotations

from typing import Mapping, NamedTuple

import numpy as np


MAX_NEIGHBOURS = 8
"""The most fleet-mates an observation (and sim_node's neighbours topic) may hold."""


def neighbour_features(k: int) -> tuple[str, ...]:
    """Names of the k nearest fleet-mates' offsets, nearest first: n1_dx, n1_dy, n2_dx, ..."""
    return tuple(f'n{j}_{c}' for j in range(1, k + 1) for c in ('dx', 'dy'))


class Readings(NamedTuple):
    """Raw readings of N robots at one time: t (N,) [s], position and goal (N, 2) [m], one
    (N, channels) array per sensor of the sensor table, the flow's parameters by name
    (N,) each (empty in a flow without parameters), and in a fleet the positions of each
    robot's nearest fleet-mates relative to it, nearest first ((N, 2k): dx, dy per
    neighbour; None outside a fleet)."""

    t: np.ndarray
    position: np.ndarray
    goal: np.ndarray
    sensors: Mapping[str, np.ndarray]
    params: Mapping[str, np.ndarray]
    neighbours: np.ndarray | None = None

    @property
    def velocity(self) -> np.ndarray:
        """The flow velocity reading (N, 2)."""
        return self.sensors['velocity']

    @property
    def vorticity(self) -> np.ndarray:
        """The vorticity reading (N,)."""
        return self.sensors['vorticity'][:, 0]

    def take(self, rows: slice) -> 'Readings':
        """The readings of robots `rows` (views, not copies)."""
        return Readings(self.t[rows], self.position[rows], self.goal[rows],
                        {n: v[rows] for n, v in self.sensors.items()},
                        {n: v[rows] for n, v in self.params.items()},
                        None if self.neighbours is None else self.neighbours[rows])

    def with_sensors(self, **values: np.ndarray) -> 'Readings':
        return self._replace(sensors={**self.sensors, **values})

    @staticmethod
    def stack(steps: 'list[Readings]') -> 'Readings':
        """Readings of one robot over T steps (each N = 1) as one (T, ...) Readings."""
        return Readings(*(np.concatenate([getattr(s, f) for s in steps])
                          for f in ('t', 'position', 'goal')),
                        {n: np.concatenate([s.sensors[n] for s in steps])
                         for n in steps[0].sensors},
                        {n: np.concatenate([s.params[n] for s in steps])
                         for n in steps[0].params},
                        None if steps[0].neighbours is None else
                        np.concatenate([s.neighbours for s in steps]))
