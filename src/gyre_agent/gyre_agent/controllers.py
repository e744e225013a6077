"""Controllers behind the policy interface, and the registry that names them.

Two declared interfaces (docs/recipes.md, add a controller):
- ObservationController: `.spec` and `.act(obs) -> (N, 2)` commands in m/s for (N, dim)
  observations in the layout of its spec (what a trained Policy offers too);
- ReadingsController: `.act_readings(readings) -> (N, 2)` on raw readings (position, time,
  goal, flow parameters, sensors) for controllers that need more than an observation, such
  as a planner with the flow model.

Built in: straight (full thrust toward the goal: the largest command in the saturation box
that points at the goal), flow_compensating (cancel the sensed flow, then add full thrust
toward the goal, saturated per component; needs a velocity observation) and random (uniform
commands in the saturation box). Other packages register theirs under the entry-point group
`gyre.controllers` (gyre_sim registers `oracle`, a sampling MPC with the flow model), so
gyre_agent never imports the simulator: policy_node finds the oracle where gyre_sim is
installed and says so where it is not.
"""
from __future__ import annotations

import abc
import dataclasses
from importlib import metadata
from typing import Callable

import numpy as np

from gyre_agent.contract.constants import U_MAX
from gyre_agent.contract.readings import Readings
from gyre_agent.observations import ObservationSpec, check_observations

ENTRY_POINT_GROUP = 'gyre.controllers'


class ObservationController(abc.ABC):
    """Acts on (N, dim) observations of its spec."""

    name = 'controller'
    default_spec = ObservationSpec('velocity', 1)

    def __init__(self, spec: ObservationSpec | None = None, u_max: float = U_MAX) -> None:
        self.spec = spec or self.default_spec
        self.u_max = u_max

    def _check(self, obs) -> np.ndarray:
        return check_observations(obs, self.spec, self.name)

    @abc.abstractmethod
    def act(self, obs) -> np.ndarray:
        """(N, 2) commands in m/s."""

    def reset(self) -> None:
        """Start of new episodes (a stateless controller has nothing to forget)."""


class ReadingsController(abc.ABC):
    """Acts on raw Readings of N robots; `spec` only says which readings it needs."""

    name = 'readings_controller'
    spec = ObservationSpec('naive')

    @abc.abstractmethod
    def act_readings(self, readings: Readings) -> np.ndarray:
        """(N, 2) commands in m/s."""

    def act(self, obs) -> np.ndarray:
        raise TypeError(f'{self.name} acts on readings (act_readings), not on observations')

    def reset(self) -> None:
        """Start of new episodes."""


def uses_readings(actor: object) -> bool:
    """Whether an actor is a ReadingsController (the evaluator and policy_node pass it
    readings instead of observations)."""
    return isinstance(actor, ReadingsController)


def _goal_offset(obs: np.ndarray, spec: ObservationSpec) -> np.ndarray:
    col = 1 if spec.kind_row.time else 0
    return obs[:, col:col + 2]


def full_thrust_toward(d: np.ndarray, u_max: float = U_MAX) -> np.ndarray:
    """Command of maximal per-component size along -d (robot minus goal); zero at the goal."""
    scale = np.max(np.abs(d), axis=1, keepdims=True)
    with np.errstate(invalid='ignore', divide='ignore'):
        u = np.where(scale > 0.0, -d / scale, 0.0) * u_max
    return u


class Straight(ObservationController):
    name = 'straight'

    def act(self, obs) -> np.ndarray:
        obs = self._check(obs)
        return full_thrust_toward(_goal_offset(obs, self.spec), self.u_max)


class FlowCompensating(ObservationController):
    name = 'flow_compensating'

    def __init__(self, spec: ObservationSpec | None = None, u_max: float = U_MAX) -> None:
        super().__init__(spec, u_max)
        s = self.spec.sensor
        if s is None or s.name != 'velocity':
            raise ValueError(f'flow_compensating needs a velocity observation, got kind '
                             f'{self.spec.kind!r}')

    def act(self, obs) -> np.ndarray:
        obs = self._check(obs)
        v = obs[:, 2:4]
        u = -v + full_thrust_toward(_goal_offset(obs, self.spec), self.u_max)
        return np.clip(u, -self.u_max, self.u_max)


class Random(ObservationController):
    """Uniform random commands in the saturation box (the first round of data collection)."""

    name = 'random'

    def __init__(self, spec: ObservationSpec | None = None, u_max: float = U_MAX,
                 seed: int = 0) -> None:
        super().__init__(spec, u_max)
        self.rng = np.random.default_rng(seed)

    def act(self, obs) -> np.ndarray:
        obs = self._check(obs)
        return self.rng.uniform(-self.u_max, self.u_max, (obs.shape[0], 2))


@dataclasses.dataclass(frozen=True)
class Registered:
    name: str
    factory: Callable[..., ObservationController | ReadingsController]
    """Called with the observation spec (or None for the controller's default)."""
    source: str


REGISTRY: dict[str, Registered] = {}


def register_controller(name: str, factory: Callable, source: str = 'gyre_agent') -> None:
    """Make a controller available by name to make_controller, gyre eval and policy_node.
    factory(spec) returns an ObservationController or a ReadingsController."""
    REGISTRY[name] = Registered(name, factory, source)


for _cls in (Straight, FlowCompensating, Random):
    register_controller(_cls.name, _cls)


def _plugins() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def controller_names() -> list[str]:
    """Built-in and installed (entry point) controllers."""
    return sorted(set(REGISTRY) | set(_plugins()))


def make_controller(name: str, spec: ObservationSpec | None = None):
    if name not in REGISTRY:
        plugin = _plugins().get(name)
        if plugin is None:
            known = ', '.join(controller_names())
            hint = (' (the oracle comes with gyre_sim, which is not installed here)'
                    if name == 'oracle' else '')
            raise ValueError(f'unknown controller {name!r}{hint}; installed: {known}')
        register_controller(name, plugin.load(), plugin.value)
    actor = REGISTRY[name].factory(spec) if spec is not None else REGISTRY[name].factory()
    if not isinstance(actor, (ObservationController, ReadingsController)):
        raise TypeError(f'controller {name!r} ({REGISTRY[name].source}) is neither an '
                        'ObservationController nor a ReadingsController')
    return actor

