"""The flow-model side of the sensor table (gyre_agent.contract.sensors): the function that
produces each sensor's reading from the flow, and sensor noise.

A reading function maps robot positions and times (x, y, t as (N,) arrays), the episodes'
flow parameters (name -> (N,) array; empty in a flow without them) and the FlowFields at the
robots (velocity and vorticity, computed once per step for the integrator anyway) to an
(N, channels) array. Registering a sensor is one row in the
contract's table plus one register_reading() here (docs/recipes.md).
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from gyre_agent.contract.readings import Readings
from gyre_agent.contract.sensors import SENSORS
from gyre_sim.flow import FlowFields
from gyre_sim.flows.double_gyre import velocity_bound, vorticity_bound

ReadingFunction = Callable[[np.ndarray, np.ndarray, np.ndarray, Mapping[str, np.ndarray],
                            FlowFields], np.ndarray]
BoundFunction = Callable[[Mapping[str, tuple[float, float]]], Sequence[float]]
"""A preset's ranges (name -> (low, high)) -> the largest |reading| per channel in the
double gyre (the closed form's bound; other flows' readings are unbounded)."""
READERS: dict[str, ReadingFunction] = {}
BOUNDS: dict[str, BoundFunction] = {}
NOISE_STREAM = 0x6E6F6973  # 'nois': second entropy word of every sensor-noise stream


def register_reading(name: str, fn: ReadingFunction, bound: BoundFunction | None = None) -> None:
    """The reading of sensor `name`, and (for the env's observation space) the largest
    magnitude it takes per channel under a preset (None: unbounded)."""
    READERS[name] = fn
    if bound is not None:
        BOUNDS[name] = bound


def unregister_reading(name: str) -> None:
    READERS.pop(name, None)
    BOUNDS.pop(name, None)


register_reading('velocity', lambda x, y, t, params, ff: np.stack([ff.vx, ff.vy], 1),
                 velocity_bound)
register_reading('vorticity', lambda x, y, t, params, ff: ff.vorticity[:, None],
                 vorticity_bound)


def read_sensors(x, y, t, params: Mapping[str, np.ndarray],
                 ff: FlowFields) -> dict[str, np.ndarray]:
    """Every sensor of the table at the robots: name -> (N, channels)."""
    out = {}
    for name, sensor in SENSORS.items():
        fn = READERS.get(name)
        if fn is None:
            raise LookupError(f'sensor {name!r} is in the sensor table but gyre_sim has no '
                              'reading function for it (gyre_sim.sensors.register_reading)')
        value = np.asarray(fn(x, y, t, params, ff), dtype=np.float64)
        out[name] = value.reshape(len(x), sensor.channels)
    return out


def noise_rng(seed: int) -> np.random.Generator:
    """The sensor-noise stream of a seed (env, evaluation and simulator alike)."""
    return np.random.default_rng([seed, NOISE_STREAM])


def check_noise(stds: Mapping[str, float] | None) -> dict[str, float]:
    """Validated noise stds by sensor name ({} for none)."""
    out = {}
    for name, std in (stds or {}).items():
        if name not in SENSORS:
            raise ValueError(f'sensor noise for {name!r}: no such sensor ({sorted(SENSORS)})')
        std = float(std)
        if not (std >= 0 and np.isfinite(std)):
            raise ValueError(f'sensor noise std of {name} must be >= 0, got {std}')
        if std > 0:
            out[name] = std
    return out


def add_sensor_noise(r: Readings, rng: np.random.Generator,
                     stds: Mapping[str, float]) -> Readings:
    """Readings with Gaussian noise of these stds (sensor units) on the sensors named; the
    same readings (and no draw) where a std is 0 or absent. Draws in the table's order."""
    if not stds:
        return r
    noisy = {}
    for name in SENSORS:
        std = stds.get(name, 0.0)
        if std > 0:
            value = r.sensors[name]
            noisy[name] = value + rng.normal(0.0, std, value.shape)
    return r.with_sensors(**noisy) if noisy else r
