"""gymnasium environments of the double-gyre navigation task (docs/design.md).

NavigationCore steps N episodes together as arrays; DoubleGyreNavEnv (one episode) and
DoubleGyreNavVectorEnv (N episodes, same-step autoreset) are thin gymnasium faces over it,
so both produce bit-identical numbers for the same seeds and actions.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y, HORIZON
from gyre_agent.contract.readings import Readings
from gyre_agent.contract.sensors import sensor_of_feature
from gyre_agent.observations import ObservationBuilder, ObservationSpec, normalisation
from gyre_sim import dynamics
from gyre_sim.episodes import UNIFORMS, Episodes, Preset, draw_episode, get_preset
from gyre_sim.flows import DoubleGyre, Flow, load_flow
from gyre_sim.reward import ALPHA, DELTA, is_success, reward_terms
from gyre_sim.sensors import BOUNDS, add_sensor_noise, check_noise, noise_rng, read_sensors


def make_spec(observation: str | ObservationSpec, memory: int, with_params: bool,
              preset: Preset) -> ObservationSpec:
    if isinstance(observation, ObservationSpec):
        return observation
    return ObservationSpec(observation, memory, with_params,
                           preset.observed if with_params else ())


def check_actions(action, n: int) -> np.ndarray:
    """(n, 2) float64 commands, or a ValueError naming what is wrong with them."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (n, 2):
        want = '(2,)' if n == 1 else f'({n}, 2)'
        raise ValueError(f'action must have shape {want}, got {np.shape(action)}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'action contains NaN or infinite values: {a[~np.isfinite(a)][:4]}')
    return a


class BuilderGroup:
    """Observation builders of consecutive blocks of n episodes, one spec per block: what
    NavigationCore calls for the envs of several agents stepped as one physics batch. Its
    reset, push and observe return one (n, dim_i) array per block."""

    def __init__(self, specs: Sequence[ObservationSpec], n: int) -> None:
        self.n = n
        self.builders = [ObservationBuilder(s, n) for s in specs]
        self.blocks = [slice(i * n, (i + 1) * n) for i in range(len(specs))]

    def reset(self, readings: Readings, mask: np.ndarray | None = None) -> list[np.ndarray]:
        return [b.reset(readings.take(s), None if mask is None else mask[s])
                for b, s in zip(self.builders, self.blocks)]

    def push(self, readings: Readings) -> list[np.ndarray]:
        return [b.push(readings.take(s)) for b, s in zip(self.builders, self.blocks)]

    def observe(self, readings: Readings) -> list[np.ndarray]:
        return [b.observe(readings.take(s)) for b, s in zip(self.builders, self.blocks)]


def resolve_flow(flow: 'str | Flow | None', specs: Sequence[ObservationSpec] = ()) -> Flow:
    """A Flow from a name or file ('double_gyre' or a NetCDF / Zarr path) or as given (None:
    the double gyre); a ValueError when one of `specs` observes flow parameters the flow
    lacks."""
    f = DoubleGyre() if flow is None else flow if isinstance(flow, Flow) else load_flow(flow)
    for spec in specs:
        if spec.with_params and not f.param_names:
            raise ValueError(f'observations with parameters ({spec.kind}, with_params) read '
                             f'the flow\'s parameters, and flow {f.flow_id} has none')
        missing = [n for n in spec.params if n not in f.param_names]
        if missing:
            raise ValueError(f'observations with parameters ({spec.kind}) read {missing}, '
                             f'which flow {f.flow_id} lacks (it has {list(f.param_names)})')
    return f


@dataclasses.dataclass(frozen=True)
class Separation:
    """The optional separation term of a fleet's reward: each robot pays
    weight * sum over fleet-mates j of (max(0, radius - d_ij) / radius)^2 per step (0 when
    every other robot is farther than radius)."""

    radius: float = 0.1
    """m: closer than this costs."""
    weight: float = 0.0
    """0: no separation term (the paper's reward)."""

    def __post_init__(self) -> None:
        if not (self.radius > 0 and np.isfinite(self.radius)):
            raise ValueError(f'separation radius must be > 0 m, got {self.radius}')
        if not (self.weight >= 0 and np.isfinite(self.weight)):
            raise ValueError(f'separation weight must be >= 0, got {self.weight}')

    def cost(self, dist: np.ndarray) -> np.ndarray:
        """(N,) costs from a fleet's distances (F, R, R) (inf on the diagonal)."""
        close = np.maximum(0.0, 1.0 - dist / self.radius)
        return self.weight * (close * close).sum(axis=2).reshape(-1)


def fleet_offsets(position: np.ndarray, fleet: int) -> tuple[np.ndarray, np.ndarray]:
    """Robots at (N, 2) positions in consecutive fleets of `fleet`: per fleet the offsets
    (F, R, R, 2) of robot j from robot i and their lengths (F, R, R), infinite from a robot
    to itself."""
    pos = position.reshape(-1, fleet, 2)
    rel = pos[:, None, :, :] - pos[:, :, None, :]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    dist[:, np.arange(fleet), np.arange(fleet)] = np.inf
    return rel, dist


class NavigationCore:
    """State and physics of N episodes that step together (all arrays float64) in one flow
    (default: the double gyre). The observations come from one ObservationBuilder of `spec`,
    or with `builder` given from that (a BuilderGroup: blocks of episodes with their own
    specs). The episodes carry the flow's parameters (none in a flow without them: the
    preset's are dropped)."""

    def __init__(self, n: int, spec: ObservationSpec, preset: Preset, dt: float = dynamics.DT,
                 horizon: int = HORIZON, integrator: str = 'rk4', alpha: float = ALPHA,
                 delta: float = DELTA, u_max: float = dynamics.U_MAX,
                 sensor_noise: Mapping[str, float] | None = None, noise_seed: int = 0,
                 builder: 'BuilderGroup | None' = None, flow: 'str | Flow | None' = None,
                 fleet: int = 1, separation: Separation = Separation()) -> None:
        dynamics.check_settings(dt, horizon, integrator)
        if not u_max > 0:
            raise ValueError(f'u_max must be > 0, got {u_max}')
        group = builder.builders if builder is not None else ()
        specs = [spec] + [b.spec for b in group]
        self.flow = resolve_flow(flow, specs)
        if isinstance(fleet, bool) or not isinstance(fleet, (int, np.integer)) or fleet < 1 \
                or n % fleet:
            raise ValueError(f'fleet must be an integer >= 1 that divides the {n} episodes '
                             f'into fleets, got {fleet!r}')
        if not isinstance(separation, Separation):
            raise TypeError(f'separation must be a Separation(radius, weight), got '
                            f'{separation!r}')
        if separation.weight > 0 and fleet == 1:
            raise ValueError('a separation term needs fleets (fleet >= 2): with one robot per '
                             'flow there is nobody to keep away from')
        self.fleet, self.separation = int(fleet), separation
        self.neighbours = max(s.neighbours for s in specs)
        if self.neighbours > self.fleet - 1:
            raise ValueError(f'observations of {self.neighbours} neighbours need fleets of at '
                             f'least {self.neighbours + 1} robots, got fleet = {self.fleet}')
        self.sensor_noise = check_noise(sensor_noise)
        self.noise_rng = noise_rng(noise_seed)
        self.n, self.spec, self.preset = n, spec, preset
        self.dt, self.horizon, self.integrator = float(dt), int(horizon), integrator
        self.alpha, self.delta, self.u_max = float(alpha), float(delta), float(u_max)
        self.builder = builder if builder is not None else ObservationBuilder(spec, n)
        self.x = np.zeros(n)
        self.y = np.zeros(n)
        self.k = np.zeros(n, dtype=np.int64)
        self.hits = np.zeros(n, dtype=np.int64)
        names = self.flow.param_names
        if names and preset.param_names != names:
            raise ValueError(f'preset {preset.name!r} draws parameters '
                             f'{list(preset.param_names)} of flow {preset.flow}; flow '
                             f'{self.flow.flow_id} takes {list(names)}')
        self.episodes = Episodes(np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, len(names))))
        self._columns()
        self.last_readings: Readings | None = None  # readings at the current step
        self._fleet_dist: np.ndarray | None = None  # fleets: their distances at those readings
        self._flow_now: tuple[np.ndarray, np.ndarray] | None = None  # flow there (x, y)

    @property
    def t(self) -> np.ndarray:
        return self.k * self.dt

    @property
    def position(self) -> np.ndarray:
        return np.stack([self.x, self.y], axis=1)

    def _columns(self) -> None:
        # each parameter as a contiguous (N,) array, kept beside episodes.params (updated at
        # every start): the flow and the readings take them at every step
        p = self.episodes.params
        cols = tuple(np.ascontiguousarray(p[:, i]) for i in range(p.shape[1]))
        self._params = cols if cols else None
        self._named = dict(zip(self.flow.param_names, cols))

    @property
    def params(self) -> tuple[np.ndarray, ...] | None:
        """The flow's parameters as its interface takes them: one (N,) array per name."""
        return self._params

    def named_params(self) -> dict[str, np.ndarray]:
        return self._named

    def readings(self) -> Readings:
        ep, t = self.episodes, self.t
        ff = self.flow.fields(self.x, self.y, t, self.params)
        self._flow_now = (ff.vx, ff.vy)
        params = self.named_params()
        neighbours = None
        if self.fleet > 1:  # the fleet's distances at these positions, for the step's terms
            rel, self._fleet_dist = fleet_offsets(self.position, self.fleet)
            if self.neighbours:
                neighbours = self._nearest(rel, self._fleet_dist)
        return Readings(t, self.position, ep.goal,
                        read_sensors(self.x, self.y, t, params, ff), params, neighbours)

    def _nearest(self, rel: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """(N, 2k): each robot's k nearest fleet-mates relative to it (dx, dy), nearest
        first."""
        k = self.neighbours
        order = np.argsort(dist, axis=2, kind='stable')[:, :, :k]
        near = np.take_along_axis(rel, order[..., None], axis=2)  # (F, R, k, 2)
        return near.reshape(self.n, 2 * k)

    def nearest_distance(self) -> np.ndarray:
        """(N,): each robot's distance to its nearest fleet-mate at the current readings
        (inf outside a fleet)."""
        if self.fleet == 1:
            return np.full(self.n, np.inf)
        return self._fleet_dist.min(axis=2).reshape(self.n)

    def sensed(self, r: Readings) -> Readings:
        """The readings as the sensors report them (the physics keeps the exact ones)."""
        return add_sensor_noise(r, self.noise_rng, self.sensor_noise)

    def start(self, episodes: Episodes, mask: np.ndarray) -> np.ndarray:
        """Begin `episodes` (one per True in mask) in those slots; returns all observations."""
        params = episodes.params[:, :len(self.flow.param_names)]
        # (Episodes defines __len__, which NamedTuple._replace trips on)
        episodes = Episodes(self.flow.place(episodes.start), self.flow.place(episodes.goal),
                            params)
        for field, new in zip(self.episodes, episodes):
            field[mask] = new
        if self.fleet > 1:
            # one flow per fleet: every robot takes its fleet's first robot's parameters
            whole = mask.reshape(-1, self.fleet)
            if not (whole.all(1) | ~whole.any(1)).all():
                raise ValueError(f'a fleet of {self.fleet} starts its episodes together; the '
                                 'mask starts part of one')
            p = self.episodes.params.reshape(-1, self.fleet, self.episodes.params.shape[1])
            p[:] = p[:, :1]
        self._columns()
        self.x[mask] = episodes.start[:, 0]
        self.y[mask] = episodes.start[:, 1]
        self.k[mask] = 0
        self.hits[mask] = 0
        self.last_readings = self.readings()
        return self.builder.reset(self.sensed(self.last_readings), mask)

    def step(self, action) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Apply (N, 2) commands; returns observations after the step and per-step terms."""
        u = dynamics.saturate(check_actions(action, self.n), self.u_max)
        ep = self.episodes
        self.x, self.y = self.flow.advance(self.x, self.y, self.t, u[:, 0], u[:, 1],
                                           self.params, self.dt, self.integrator,
                                           flow_now=self._flow_now)
        self.k += 1
        terms = reward_terms(self.position, ep.goal, u, self.alpha, self.delta)
        self.hits += terms.bonus.astype(np.int64)
        self.last_readings = self.readings()
        obs = self.builder.push(self.sensed(self.last_readings))
        info = {'reward': terms.reward, 'distance_cost': terms.distance_cost,
                'control_cost': terms.control_cost, 'hits': self.hits.copy(),
                'is_success': is_success(self.hits), 'applied_action': u}
        if self.fleet > 1:
            info['nearest_neighbour'] = self.nearest_distance()
            if self.separation.weight > 0:
                cost = self.separation.cost(self._fleet_dist)
                info['separation_cost'] = cost
                info['reward'] = terms.reward - cost
        return obs, info


def _episode_of(rng: np.random.Generator, preset: Preset, options: Mapping | None,
                i: int | None) -> Episodes:
    """Draw one episode; options pin keys, either scalars/pairs or per-env arrays (row i)."""
    if not options:
        return draw_episode(rng, preset)
    if 'episodes' in options:
        eps_all: Episodes = options['episodes']
        rng.random(4 + max(UNIFORMS - 4, len(preset.params)))  # aligned with unpinned draws
        return eps_all.select(slice(i or 0, (i or 0) + 1))
    pinned = {}
    for key, value in options.items():
        if key not in preset.pin_keys:
            raise ValueError(f'unknown reset option {key!r}; allowed: '
                             f'{preset.pin_keys + ("episodes",)}')
        v = np.asarray(value, dtype=np.float64)
        per_env = (v.ndim == 2) if key in ('start', 'goal') else (v.ndim == 1)
        pinned[key] = v[i] if (per_env and i is not None) else value
    return draw_episode(rng, preset, pinned)


def observation_bounds(spec: ObservationSpec, preset: Preset, horizon: int,
                       dt: float, flow: Flow | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Finite (low, high) float32 bounds of every observation feature, from the physics:
    the episode's duration, the domain, each sensor's largest reading under the preset, the
    preset's parameter ranges. Sensors without a registered bound, and every sensor in a
    flow other than the double gyre, are unbounded."""
    low, high = [], []
    ranges = preset.ranges
    closed_form = flow is None or isinstance(flow, DoubleGyre)
    x0, x1, y0, y1 = (0.0, DOMAIN_X, 0.0, DOMAIN_Y) if flow is None else flow.domain
    for name in spec.feature_names():
        sensor = sensor_of_feature(name)
        if sensor is not None:
            channel = sensor.features.index(name.split('[', 1)[0])
            bound = BOUNDS.get(sensor.name)
            b = float(bound(ranges)[channel]) if bound and closed_form else np.inf
            lo, hi = -b, b
        elif name == 't':
            lo, hi = 0.0, horizon * dt
        elif name == 'd_x' or name.endswith('_dx'):  # a goal's or a neighbour's offset
            lo, hi = -(x1 - x0), x1 - x0
        elif name == 'd_y' or name.endswith('_dy'):
            lo, hi = -(y1 - y0), y1 - y0
        else:  # a flow parameter
            lo, hi = ranges[name]
        low.append(lo), high.append(hi)
    low, high = np.asarray(low), np.asarray(high)
    pad = 1e-6 * np.maximum(np.abs(low), np.abs(high)) + 1e-9  # float32 rounding
    return (low - pad).astype(np.float32), (high + pad).astype(np.float32)


class DoubleGyreNavEnv(gym.Env):
    """Navigate to a goal and keep station in a double-gyre flow faster than the robot.

    ## Description
    A robot in the domain (0, 2) x (0, 1) m drifts with the parametric double-gyre flow
    psi = A sin(pi f) sin(pi y), f = a x^2 + b x, a = eps sin(omega t), b = 1 - 2a, and
    adds its own velocity command, at most 0.2 m/s per component: a third of the flow's
    top speed. It must reach a random goal and stay within 0.055 m of it. The paper:
    "Flow-aware Optimal Navigation in Unsteady Flows through Reinforcement Learning".

    ## Action space
    `Box(-0.2, 0.2, (2,), float32)`: the command (u_x, u_y) in m/s, held for one step of
    dt = 0.1 s; larger commands are saturated per component (info['applied_action']).

    ## Observation space
    `Box(low, high, (dim,), float32)` in the layout of `observation` (docs/design.md), with
    d = robot - goal: naive (t, d_x, d_y); velocity (d, v_x, v_y); vorticity (d, zeta);
    velocity_history / vorticity_history (d and the last `memory` readings, newest first);
    `with_params` appends (eps, omega) under preset paper, (A, omega) under paper-literal.
    The bounds come from the physics (the domain, the flow's largest velocity and vorticity
    under the preset). Raw SI values, or with `normalize=True` the fixed per-feature
    scaling gyre's own policies apply ((obs - loc) / scale, about [-1, 1]; the loc and
    scale are `observation_loc` and `observation_scale`).

    ## Rewards
    r = -|x' - g|^2 - 10 |u|^2 + [|x' - g| < 0.055]: distance cost, control cost (u as
    applied) and a bonus inside the target circle; info holds distance_cost, control_cost,
    hits (bonus steps so far) and is_success (hits > 100).

    ## Starting state
    Start and goal uniform in [0.1, 1.9] x [0.1, 0.9], omega ~ U[0.5, 2 pi/3], and by
    preset: `paper` A = 0.1, eps ~ U[0, 0.5]; `paper-literal` A ~ U[0, 0.5], eps = 0.1.
    `reset(options=...)` pins any of start, goal, A, eps, omega (the flow's parameters by
    name); `ranges` changes the draws. The reset info holds start, goal and the parameters.

    ## Episode end
    Truncated after `horizon` (800) steps, never terminated (the task is to keep station).

    ## Arguments
    `gym.make('gyre_sim/DoubleGyreNav-v0', observation='velocity_history', memory=10,
    with_params=False, preset='paper', dt=0.1, horizon=800, integrator='rk4', ranges=None,
    normalize=False, render_mode=None, flow=None)`. `ranges` maps preset range names
    (start_x, start_y, goal_x, goal_y, A, eps, omega) to (low, high); unknown arguments are
    a TypeError. render_mode 'rgb_array': render() returns a (200, 400, 3) uint8 frame of the
    vorticity field, the target circle, the trail and the robot. `flow`: another flow than
    the double gyre (a gyre_sim.flows.Flow, or the path of a CF NetCDF / Zarr file): the same
    task in it, starts and goals mapped onto its domain, its own parameters (reset info and
    options by name; none in a flow from data, where with_params is refused); its sensor
    bounds are infinite.

    ## Version history
    v0: the paper's task; DoubleGyreNavVectorEnv is its vector form (same draws and
    numbers for the same seeds).
    """

    metadata = {'render_modes': ['rgb_array'], 'render_fps': 10}

    def __init__(self, observation: str | ObservationSpec = 'velocity_history', memory: int = 10,
                 with_params: bool = False, preset: str | Preset = 'paper',
                 dt: float = dynamics.DT, horizon: int = HORIZON, integrator: str = 'rk4',
                 ranges: Mapping[str, tuple[float, float]] | None = None,
                 normalize: bool = False, render_mode: str | None = None,
                 flow: str | Flow | None = None) -> None:
        if render_mode not in (None, *self.metadata['render_modes']):
            raise ValueError(f'render_mode {render_mode!r} is not one of '
                             f'{[None, *self.metadata["render_modes"]]}')
        self.render_mode = render_mode
        self.preset = _preset(preset, ranges)
        self.spec_obs = make_spec(observation, memory, with_params, self.preset)
        self.core = NavigationCore(1, self.spec_obs, self.preset, dt, horizon, integrator,
                                   flow=flow)
        self.normalize = bool(normalize)
        self.observation_loc, self.observation_scale = normalisation(
            self.spec_obs, self.preset.strength, self.preset.param_normalisation, horizon * dt)
        low, high = observation_bounds(self.spec_obs, self.preset, horizon, dt, self.core.flow)
        if self.normalize:
            low = (low - self.observation_loc) / self.observation_scale
            high = (high - self.observation_loc) / self.observation_scale
        self.observation_space = gym.spaces.Box(low, high, (self.spec_obs.dim,), np.float32)
        self.action_space = gym.spaces.Box(-dynamics.U_MAX, dynamics.U_MAX, (2,), np.float32)
        self._needs_reset = True
        self._trail: list[np.ndarray] = []

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        obs = obs[0].astype(np.float32)
        if self.normalize:
            obs = (obs - self.observation_loc) / self.observation_scale
        return obs

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        ep = _episode_of(self.np_random, self.preset, options, None)
        obs = self.core.start(ep, np.ones(1, dtype=bool))
        self._needs_reset = False
        self._trail = [self.core.position[0].copy()]
        return self._obs(obs), self._info_start()

    def _info_start(self) -> dict[str, Any]:
        ep = self.core.episodes
        return {'start': ep.start[0].copy(), 'goal': ep.goal[0].copy(),
                **{n: float(v[0]) for n, v in self.core.named_params().items()}}

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError('step() called before reset() or after the episode ended')
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f'action must have shape (2,), got {a.shape}')
        obs, terms = self.core.step(a[None])
        truncated = bool(self.core.k[0] >= self.core.horizon)
        self._needs_reset = truncated
        self._trail.append(self.core.position[0].copy())
        info = {k: (v[0] if v.ndim == 1 else v[0].copy()) for k, v in terms.items()
                if k != 'reward'}
        info['position'] = self.core.position[0]
        return (self._obs(obs), float(terms['reward'][0]), False, truncated,
                {k: (v.item() if isinstance(v, np.generic) else v) for k, v in info.items()})

    def render(self) -> np.ndarray | None:
        """render_mode 'rgb_array': the current frame (gyre_sim.render.frame)."""
        if self.render_mode is None:
            gym.logger.warn('render() without a render_mode: make the env with '
                            "render_mode='rgb_array'")
            return None
        if not self._trail:
            raise RuntimeError('render() before reset()')
        from gyre_sim.render import frame  # noqa: PLC0415 - matplotlib's colour map
        ep = self.core.episodes
        return frame(self.core.flow, float(self.core.t[0]), ep.params[0], ep.goal[0],
                     np.stack(self._trail))


def _preset(preset: str | Preset, ranges: Mapping[str, tuple[float, float]] | None) -> Preset:
    base = get_preset(preset)
    if not ranges:
        return base
    if not isinstance(ranges, Mapping):
        raise TypeError(f'ranges must map range names to (low, high), got {ranges!r}')
    unknown = sorted(set(ranges) - set(base.range_keys))
    if unknown:
        raise TypeError(f'unknown ranges {unknown}; the preset has {list(base.range_keys)}')
    return base.with_ranges(**ranges)




class DoubleGyreNavVectorEnv(VectorEnv):
    """N episodes stepped together as arrays, same-step autoreset.

    When episodes end (all at the horizon), the returned observations already belong to the
    next episodes; info['final_obs'] holds the last observations of the ended ones (mask
    info['_final_obs']) and the other info arrays describe the step that ended them.
    Env i seeded with seed + i draws exactly the episodes of DoubleGyreNavEnv seeded so.

    `fleet=R` makes envs R*f .. R*f + R - 1 one fleet: R robots in one flow (each fleet's
    first env's parameter draw), starting and ending together; an observation spec with
    `neighbours=k` (k < R) sees the k nearest fleet-mates relative to itself, and
    `separation=Separation(radius, weight)` adds the separation term to the reward
    (info['separation_cost'], info['nearest_neighbour']). One policy acting on all envs is
    one shared actor for every robot of every fleet (parameter sharing).
    """

    metadata = {'autoreset_mode': AutoresetMode.SAME_STEP, 'render_modes': []}

    def __init__(self, num_envs: int = 1, observation: str | ObservationSpec = 'velocity_history',
                 memory: int = 10, with_params: bool = False, preset: str | Preset = 'paper',
                 dt: float = dynamics.DT, horizon: int = HORIZON, integrator: str = 'rk4',
                 ranges: Mapping[str, tuple[float, float]] | None = None,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 flow: str | Flow | None = None, fleet: int = 1,
                 separation: Separation = Separation()) -> None:
        if num_envs < 1:
            raise ValueError(f'num_envs must be >= 1, got {num_envs}')
        if max_episode_steps is not None:  # gym.make_vec passes the registry's time limit
            horizon = min(horizon, int(max_episode_steps))
        if render_mode is not None:
            raise ValueError('the vector env has no render mode; render a DoubleGyreNavEnv')
        self.num_envs = num_envs
        self.render_mode = None
        self.preset = _preset(preset, ranges)
        self.spec_obs = make_spec(observation, memory, with_params, self.preset)
        self.core = NavigationCore(num_envs, self.spec_obs, self.preset, dt, horizon, integrator,
                                   flow=flow, fleet=fleet, separation=separation)
        low, high = observation_bounds(self.spec_obs, self.preset, horizon, dt, self.core.flow)
        self.single_observation_space = gym.spaces.Box(low, high, (self.spec_obs.dim,),
                                                       np.float32)
        self.single_action_space = gym.spaces.Box(-dynamics.U_MAX, dynamics.U_MAX, (2,),
                                                  np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space,
                                                              num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._started = False

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None):
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) \
                else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f'need {self.num_envs} seeds, got {len(seeds)}')
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        if options and 'episodes' in options and len(options['episodes']) != self.num_envs:
            raise ValueError(f"options['episodes'] holds {len(options['episodes'])} episodes, "
                             f'need {self.num_envs}')
        eps = Episodes.concatenate([_episode_of(self._rngs[i], self.preset, options, i)
                                    for i in range(self.num_envs)])
        obs = self.core.start(eps, np.ones(self.num_envs, dtype=bool))
        self._started = True
        return obs.astype(np.float32), self._info_start()

    def _info_start(self) -> dict[str, Any]:
        ep = self.core.episodes
        return {'start': ep.start.copy(), 'goal': ep.goal.copy(),
                **{n: v.copy() for n, v in self.core.named_params().items()}}

    def get_state(self) -> tuple[list[dict], Episodes]:
        """The bit-generator states of the envs' episode streams and the episodes they run:
        what a trainer saves at an episode boundary to resume exactly."""
        return [r.bit_generator.state for r in self._rngs], self.core.episodes

    def set_state(self, rng_states: Sequence[dict], episodes: Episodes) -> np.ndarray:
        """Restore get_state() of an env of the same size: the streams, and the episodes
        started afresh at step 0. Returns the observations."""
        if len(rng_states) != self.num_envs or len(episodes) != self.num_envs:
            raise ValueError(f'state of {len(rng_states)} envs for a vector env of '
                             f'{self.num_envs}')
        for r, state in zip(self._rngs, rng_states):
            r.bit_generator.state = state
        obs = self.core.start(episodes, np.ones(self.num_envs, dtype=bool))
        self._started = True
        return obs.astype(np.float32)

    def step(self, actions):
        if not self._started:
            raise RuntimeError('step() called before reset()')
        obs, info = self.core.step(actions)
        reward = info.pop('reward')
        obs, final, truncated = autoreset(self.core, self._rngs, self.preset, obs)
        if final is not None:
            info['final_obs'] = final.astype(np.float32)
            info['_final_obs'] = truncated.copy()
        terminated = np.zeros(self.num_envs, dtype=bool)
        return obs.astype(np.float32), reward, terminated, truncated, info


class AgentEnvs:
    """The vector envs of K agents (n episodes each, its own observation spec and episode
    streams) stepped as one physics batch of K x n episodes: per agent exactly what its own
    DoubleGyreNavVectorEnv(n, spec) would return (the physics is elementwise), at the cost
    of one step of K x n episodes instead of K steps of n. The trainer's envs.

    reset(seeds) and step(actions (K, n, 2)) return per-agent lists of observations and
    (K, n) arrays; get_state / set_state hold one (rng states, episodes) pair per agent, the
    same as each agent's vector env's.
    """

    def __init__(self, specs: Sequence[ObservationSpec], n: int,
                 preset: str | Preset = 'paper', horizon: int = HORIZON,
                 flow: str | Flow | None = None, fleet: int = 1,
                 separation: Separation = Separation()) -> None:
        if n < 1 or not specs:
            raise ValueError(f'need at least one agent and one env each, got {len(specs)} x {n}')
        self.k, self.n = len(specs), n
        self.specs = list(specs)
        self.preset = _preset(preset, None)
        self.group = BuilderGroup(specs, n)
        if n % fleet:
            raise ValueError(f'an agent\'s {n} envs cannot be fleets of {fleet} robots (a '
                             'multiple of it is needed)')
        self.core = NavigationCore(self.k * n, specs[0], self.preset, horizon=horizon,
                                   builder=self.group, flow=flow, fleet=fleet,
                                   separation=separation)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.k * n)]
        self._started = False

    def _split(self, flat: np.ndarray) -> np.ndarray:
        return flat.reshape(self.k, self.n, *flat.shape[1:])

    def observe(self) -> list[np.ndarray]:
        """Every agent's current observations (n, dim_i), float32."""
        return [o.astype(np.float32) for o in self.group.observe(self.core.readings())]

    def reset(self, seeds: Sequence[Sequence[int]]) -> list[np.ndarray]:
        """seeds[i][j]: the seed of agent i's env j (as its vector env's reset(seed=...))."""
        if len(seeds) != self.k or any(len(s) != self.n for s in seeds):
            raise ValueError(f'need {self.k} lists of {self.n} seeds')
        self._rngs = [seeding.np_random(s)[0] for agent in seeds for s in agent]
        eps = Episodes.concatenate([draw_episode(r, self.preset) for r in self._rngs])
        obs = self.core.start(eps, np.ones(self.k * self.n, dtype=bool))
        self._started = True
        return [o.astype(np.float32) for o in obs]

    def get_state(self) -> list[tuple[list[dict], Episodes]]:
        """Per agent: its envs' bit-generator states and the episodes they run."""
        out = []
        for i, s in enumerate(self.group.blocks):
            ep = self.core.episodes
            out.append(([r.bit_generator.state for r in self._rngs[s]],
                        Episodes(*(np.array(f[s]) for f in ep))))
        return out

    def set_state(self, states: Sequence[tuple[Sequence[dict], Episodes]]) -> list[np.ndarray]:
        """Restore get_state() (or each agent's vector env's): streams, and episodes started
        afresh at step 0."""
        if len(states) != self.k:
            raise ValueError(f'state of {len(states)} agents for {self.k}')
        for (rngs, episodes), s in zip(states, self.group.blocks):
            if len(rngs) != self.n or len(episodes) != self.n:
                raise ValueError(f'state of {len(rngs)} envs for agents of {self.n}')
            for r, st in zip(self._rngs[s], rngs):
                r.bit_generator.state = st
        eps = Episodes.concatenate([e for _, e in states])
        obs = self.core.start(eps, np.ones(self.k * self.n, dtype=bool))
        self._started = True
        return [o.astype(np.float32) for o in obs]

    def step(self, actions: np.ndarray):
        """actions (K, n, 2) in m/s -> (obs list, reward (K, n), terminated (K, n), truncated
        (K, n), info with (K, n) arrays and, when episodes ended, 'final_obs': the per-agent
        last observations of the ended episodes)."""
        if not self._started:
            raise RuntimeError('step() called before reset()')
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.k, self.n, 2):
            raise ValueError(f'actions of shape {actions.shape}, need ({self.k}, {self.n}, 2): '
                             'one (x, y) command per env of every agent')
        obs, info = self.core.step(actions.reshape(self.k * self.n, 2))
        out = {k: self._split(v) for k, v in info.items()}
        obs, final, truncated = autoreset(self.core, self._rngs, self.preset, obs)
        if final is not None:
            out['final_obs'] = [o.astype(np.float32) for o in final]
        reward = out.pop('reward')
        return ([o.astype(np.float32) for o in obs], reward,
                np.zeros((self.k, self.n), dtype=bool), self._split(truncated), out)


def autoreset(core, rngs, preset: Preset, obs):
    """Same-step autoreset of the episodes of `core` that reached the horizon: (the
    observations after it, the last observations of the ended episodes or None, the mask of
    ended episodes). Each ended env draws its next episode from its own generator."""
    truncated = core.k >= core.horizon
    if not truncated.any():
        return obs, None, truncated
    idx = np.flatnonzero(truncated)
    episodes = Episodes.concatenate([draw_episode(rngs[i], preset) for i in idx])
    return core.start(episodes, truncated), obs, truncated


def register() -> None:
    env_id = 'gyre_sim/DoubleGyreNav-v0'
    if env_id not in gym.registry:
        gym.register(env_id, entry_point='gyre_sim.env:DoubleGyreNavEnv',
                     vector_entry_point='gyre_sim.env:DoubleGyreNavVectorEnv',
                     max_episode_steps=HORIZON, disable_env_checker=False)
