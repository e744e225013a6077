"""The sensor table and the observation kinds built from it (docs/design.md, Observations).

A sensor is a local flow reading the simulator publishes every step as a
geometry_msgs/Vector3Stamped on its topic; its row names the vector components it fills, its
observation feature names, its unit, the normalisation scale the policy divides it by, and
its noise parameter. Everything else follows from the row: the codec, the reading
assembler, policy_node's subscriptions, the recorder's topics, the dataset builder, the
normalisation, sensor noise and report labels. The flow-model function that produces the
reading lives in gyre_sim.sensors (a robot has the sensor, not the model).

An observation kind is (relative position, and optionally time, one sensor, a memory of it).
Adding a sensor is one register_sensor() row plus its gyre_sim reading; a kind that reads it
is one register_kind() row (docs/recipes.md).
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
from typing import Callable, Iterator

MSG_TYPE = 'geometry_msgs/msg/Vector3Stamped'
COMPONENTS = ('x', 'y', 'z')


@dataclasses.dataclass(frozen=True)
class Sensor:
    name: str
    topic: str
    fields: tuple[str, ...]
    """Components of Vector3Stamped.vector that carry the reading, in order."""
    features: tuple[str, ...]
    """Observation feature names of the components (memory adds [t], [t-1], ...)."""
    unit: str
    scale: Callable[[float], float]
    """Normalisation scale of every component given the preset's flow strength (the double
    gyre's: its largest amplitude A, m^2/s)."""
    description: str

    msg_type = MSG_TYPE

    def __post_init__(self) -> None:
        if not self.fields or any(f not in COMPONENTS for f in self.fields) or \
                len(set(self.fields)) != len(self.fields):
            raise ValueError(f'sensor {self.name!r}: fields {self.fields} must be distinct '
                             f'components of {COMPONENTS}')
        if len(self.features) != len(self.fields):
            raise ValueError(f'sensor {self.name!r}: one feature name per field')

    @property
    def channels(self) -> int:
        return len(self.fields)

    @property
    def noise_parameter(self) -> str:
        """sim_node parameter: std of the Gaussian noise on this reading."""
        return f'noise.{self.name}_std'


@dataclasses.dataclass(frozen=True)
class Kind:
    name: str
    sensor: str | None
    """The sensor it reads (None: position only)."""
    history: bool = False
    """Keeps the last M readings (memory M) instead of one."""
    time: bool = False
    """Observes the episode time t first (the naive agent's proxy for the flow's phase)."""
    label: str = ''

    @property
    def display(self) -> str:
        return self.label or self.name.replace('_', ' ')


SENSORS: dict[str, Sensor] = {}
KINDS: dict[str, Kind] = {}


def register_sensor(sensor: Sensor) -> Sensor:
    if sensor.name in SENSORS or sensor.name == 'params':
        raise ValueError(f'sensor {sensor.name!r} is registered already')
    if any(s.topic == sensor.topic for s in SENSORS.values()):
        raise ValueError(f'sensor {sensor.name!r}: topic {sensor.topic!r} is taken')
    SENSORS[sensor.name] = sensor
    return sensor


def register_kind(kind: Kind) -> Kind:
    if kind.name in KINDS:
        raise ValueError(f'observation kind {kind.name!r} is registered already')
    if kind.sensor is not None and kind.sensor not in SENSORS:
        raise ValueError(f'observation kind {kind.name!r}: no sensor {kind.sensor!r}')
    if kind.sensor is None and kind.history:
        raise ValueError(f'observation kind {kind.name!r}: a memory needs a sensor')
    KINDS[kind.name] = kind
    return kind


@contextlib.contextmanager
def registered(sensor: Sensor, *kinds: Kind) -> Iterator[Sensor]:
    """A sensor (and kinds reading it) registered for the duration of a with block."""
    register_sensor(sensor)
    try:
        for k in kinds:
            register_kind(k)
        yield sensor
    finally:
        for k in kinds:
            KINDS.pop(k.name, None)
        SENSORS.pop(sensor.name, None)


def kind(name: str) -> Kind:
    try:
        return KINDS[name]
    except KeyError:
        raise ValueError(f'unknown observation kind {name!r}; choose one of '
                         f'{tuple(KINDS)}') from None


def sensor_of_feature(feature: str) -> Sensor | None:
    """The sensor a feature name (v_x[t-3], zeta[t]) belongs to, or None."""
    base = feature.split('[', 1)[0]
    for s in SENSORS.values():
        if base in s.features:
            return s
    return None


# Scales of a flow strength s: velocity pi s, vorticity 2 pi^2 s (the double gyre's top speed
# and a bound of its vorticity when s is its largest amplitude A).
register_sensor(Sensor('velocity', 'flow/velocity', ('x', 'y'), ('v_x', 'v_y'), 'm/s',
                       lambda strength: max(math.pi * strength, 1e-3),
                       'local flow velocity at the robot'))
register_sensor(Sensor('vorticity', 'flow/vorticity', ('z',), ('zeta',), '1/s',
                       lambda strength: max(2.0 * math.pi ** 2 * strength, 1e-3),
                       'local vorticity at the robot'))
register_kind(Kind('naive', None, time=True))
register_kind(Kind('velocity', 'velocity'))
register_kind(Kind('vorticity', 'vorticity'))
register_kind(Kind('velocity_history', 'velocity', history=True))
register_kind(Kind('vorticity_history', 'vorticity', history=True))
