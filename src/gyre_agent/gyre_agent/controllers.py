"""Classical controllers behind the policy interface: `.spec` and `.act(obs) -> (N, 2) m/s`.

- straight: full thrust toward the goal (the largest command in the saturation box that
  points at the goal).
- flow_compensating: cancel the sensed flow, then add full thrust toward the goal, and
  saturate per component (needs a velocity observation).
- random: uniform commands in the saturation box (first round of data collection).
- oracle: sampling MPC that knows the flow model and the episode's parameters
  (gyre_sim.oracle; it acts on raw readings: `uses_readings`, `act_readings`).
"""
from __future__ import annotations

import numpy as np

from gyre_agent.observations import ObservationSpec

U_MAX = 0.2


def _goal_offset(obs: np.ndarray, spec: ObservationSpec) -> np.ndarray:
    col = 1 if spec.kind == 'naive' else 0
    return obs[:, col:col + 2]


def full_thrust_toward(d: np.ndarray, u_max: float = U_MAX) -> np.ndarray:
    """Command of maximal per-component size along -d (robot minus goal); zero at the goal."""
    scale = np.max(np.abs(d), axis=1, keepdims=True)
    with np.errstate(invalid='ignore', divide='ignore'):
        u = np.where(scale > 0.0, -d / scale, 0.0) * u_max
    return u


class Controller:
    """Base: validates (N, dim) observations against the spec."""

    name = 'controller'
    default_spec = ObservationSpec('velocity', 1)

    def __init__(self, spec: ObservationSpec | None = None, u_max: float = U_MAX) -> None:
        self.spec = spec or self.default_spec
        self.u_max = u_max

    def _check(self, obs) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim == 1:
            obs = obs[None]
        if obs.ndim != 2 or obs.shape[1] != self.spec.dim:
            raise ValueError(f'{self.name}: observation must be (N, {self.spec.dim}) for '
                             f'{self.spec.kind}, got {np.shape(obs)}')
        return obs

    def act(self, obs) -> np.ndarray:
        raise NotImplementedError

    def reset(self) -> None:
        """Controllers are memoryless; present for symmetry with stateful policies."""


class Straight(Controller):
    name = 'straight'

    def act(self, obs) -> np.ndarray:
        obs = self._check(obs)
        return full_thrust_toward(_goal_offset(obs, self.spec), self.u_max)


class FlowCompensating(Controller):
    name = 'flow_compensating'

    def __init__(self, spec: ObservationSpec | None = None, u_max: float = U_MAX) -> None:
        super().__init__(spec, u_max)
        if self.spec.channels != 2:
            raise ValueError(f'flow_compensating needs a velocity observation, got kind '
                             f'{self.spec.kind!r}')

    def act(self, obs) -> np.ndarray:
        obs = self._check(obs)
        v = obs[:, 2:4]
        u = -v + full_thrust_toward(_goal_offset(obs, self.spec), self.u_max)
        return np.clip(u, -self.u_max, self.u_max)


class Random(Controller):
    """Uniform random commands in the saturation box (the first round of data collection)."""

    name = 'random'

    def __init__(self, spec: ObservationSpec | None = None, u_max: float = U_MAX,
                 seed: int = 0) -> None:
        super().__init__(spec, u_max)
        self.rng = np.random.default_rng(seed)

    def act(self, obs) -> np.ndarray:
        obs = self._check(obs)
        return self.rng.uniform(-self.u_max, self.u_max, (obs.shape[0], 2))


CONTROLLERS: dict[str, type[Controller]] = {'straight': Straight,
                                            'flow_compensating': FlowCompensating,
                                            'random': Random}


CONTROLLER_NAMES = sorted([*CONTROLLERS, 'oracle'])


def make_controller(name: str, spec: ObservationSpec | None = None) -> Controller:
    if name == 'oracle':
        from gyre_sim.oracle import Oracle  # noqa: PLC0415 - it needs the flow model
        return Oracle()
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f'unknown controller {name!r}; choose one of {CONTROLLER_NAMES}') \
            from None
    return cls(spec)
