"""The simulator behind sim_node, without ROS: config, episode sequence, stamps, readings.

It drives the env's own NavigationCore for a fleet of N robots in one flow (N = 1: one
robot). One robot draws its episodes exactly as DoubleGyreNavEnv does: reset(seed=seed) for
the first, reset() for the following ones, so a lockstep ROS run reproduces the in-process
rollout of the same seed. A fleet episode draws one episode per robot from the same stream,
robot 0 first, and every robot takes robot 0's flow parameters: one flow, one clock, each
robot its own start and goal; all robots start and end their episodes together.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple, Sequence

import numpy as np
from gymnasium.utils import seeding

from gyre_agent.contract import codec, topics
from gyre_agent.contract.constants import HORIZON, NS_PER_S
from gyre_agent.contract.sensors import SENSORS
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.contract.readings import MAX_NEIGHBOURS, Readings
from gyre_agent.observations import ObservationSpec
from gyre_sim import dynamics
from gyre_sim.env import NavigationCore, check_actions
from gyre_sim.flows import load_flow
from gyre_sim.episodes import Episodes, draw_episode, get_preset
from gyre_sim.sensors import add_sensor_noise, check_noise, noise_rng

MODES = ('lockstep', 'realtime')


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Validated settings of one simulator (sim_node parameters map 1:1 onto these)."""

    mode: str = 'lockstep'
    real_time_factor: float = 1.0
    seed: int = 0
    episodes: int = 0
    """Episodes to run before stopping; 0 runs forever."""
    preset: str = 'paper'
    pinned: tuple[tuple[str, Any], ...] = ()
    """Pinned episode values, (key, value) pairs of PIN_KEYS."""
    ranges: tuple[tuple[str, tuple[float, float]], ...] = ()
    """Overrides of the preset's ranges."""
    dt: float = dynamics.DT
    horizon: int = HORIZON
    integrator: str = 'rk4'
    sensor_noise: tuple[tuple[str, float], ...] = ()
    """(sensor name, std) of the Gaussian noise on its readings (sensor units)."""
    cmd_timeout: float = 0.5
    """realtime: seconds (wall) after the last command at which the command drops to zero."""
    flow: str = 'double_gyre'
    """double_gyre, or a CF NetCDF / Zarr flow file (gyre_sim.flows)."""
    robots: tuple[str, ...] = ('',)
    """The fleet: one namespace per robot ('' once: one robot on the simulator's topics)."""
    neighbours: int = 0
    """k: each robot's k nearest fleet-mates are published (topic neighbours); k < robots."""

    def __post_init__(self) -> None:
        topics.check_namespaces(self.robots)
        if isinstance(self.neighbours, bool) or not isinstance(self.neighbours, int) or \
                not 0 <= self.neighbours <= min(MAX_NEIGHBOURS, len(self.robots) - 1):
            raise ValueError(f'neighbours must be an integer in [0, robots - 1 = '
                             f'{len(self.robots) - 1}] (at most {MAX_NEIGHBOURS}): the nearest '
                             f'fleet-mates of each robot, got {self.neighbours!r}')
        if self.mode not in MODES:
            raise ValueError(f'mode {self.mode!r} is not one of {MODES}')
        if not (self.real_time_factor > 0 and math.isfinite(self.real_time_factor)):
            raise ValueError(f'real_time_factor must be > 0, got {self.real_time_factor}')
        if self.episodes < 0:
            raise ValueError(f'episodes must be >= 0 (0 = forever), got {self.episodes}')
        if self.seed < 0:
            raise ValueError(f'seed must be >= 0, got {self.seed}')
        dynamics.check_settings(self.dt, self.horizon, self.integrator)
        if round(self.dt * NS_PER_S) <= 0 or abs(round(self.dt * 1e9) - self.dt * 1e9) > 1e-3:
            raise ValueError(f'dt must be a whole number of nanoseconds, got {self.dt}')
        check_noise(dict(self.sensor_noise))
        if not (self.cmd_timeout > 0):
            raise ValueError(f'cmd_timeout must be > 0, got {self.cmd_timeout}')
        base = get_preset(self.preset)
        for key, _ in self.pinned:
            if key not in base.pin_keys:
                raise ValueError(f'unknown pinned key {key!r}; allowed {base.pin_keys}')
        for key, _ in self.ranges:
            if key not in base.range_keys:
                raise ValueError(f'unknown range {key!r}; allowed {base.range_keys}')
        # validates preset name, ranges and pins (raises ValueError naming the problem)
        preset = self.preset_obj()
        draw_episode(np.random.default_rng(0), preset, dict(self.pinned))

    def preset_obj(self):
        p = get_preset(self.preset)
        return p.with_ranges(**dict(self.ranges)) if self.ranges else p

    @property
    def dt_ns(self) -> int:
        return int(round(self.dt * NS_PER_S))


class StepResult(NamedTuple):
    """One robot's step."""

    reward: float
    distance_cost: float
    control_cost: float
    applied: np.ndarray
    done: bool


class FleetStep(NamedTuple):
    """A fleet's step: per-robot terms (N,) and applied commands (N, 2)."""

    reward: np.ndarray
    distance_cost: np.ndarray
    control_cost: np.ndarray
    applied: np.ndarray
    done: bool


class Simulator:
    """Episode sequence of a fleet (N = 1: one robot). Stamps are monotonic across
    episodes: episode e+1 starts one tick after step `horizon` of episode e."""

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.n = len(cfg.robots)
        self.preset = cfg.preset_obj()
        # one fleet: its distances come with every step's readings (neighbours, separation)
        self.core = NavigationCore(self.n, ObservationSpec('naive', neighbours=cfg.neighbours),
                                   self.preset, cfg.dt, cfg.horizon, cfg.integrator,
                                   flow=load_flow(cfg.flow), fleet=self.n)
        self.rng = seeding.np_random(cfg.seed)[0]
        self.noise_rng = noise_rng(cfg.seed)
        self.episode_index = -1
        self.next_start_ns = 0
        self.infos: list[EpisodeInfo] = []
        """The running episode's record of each robot (the same index, stamps and flow)."""
        self.last_applied = np.zeros((self.n, 2))
        self.totals = np.zeros((self.n, 3))  # return, distance cost, control cost
        self.min_separation = math.inf
        """The fleet's smallest pairwise distance so far in the running episode."""
        self.finished: list[dict[str, Any]] = []
        """Summaries of the finished episodes, one per robot (robot order)."""
        self.episodes_done = 0

    def reconfigure(self, cfg: SimConfig) -> None:
        """New settings take effect at the next episode (the physics of a running one stays)."""
        if cfg.robots != self.cfg.robots:
            raise ValueError('the fleet cannot change while the simulator runs')
        if cfg.flow != self.cfg.flow:
            raise ValueError('the flow cannot change while the simulator runs')
        if cfg.neighbours != self.cfg.neighbours:
            raise ValueError('neighbours cannot change while the simulator runs')
        self.cfg = cfg
        self.preset = cfg.preset_obj()
        self.core.preset = self.preset

    @property
    def info(self) -> EpisodeInfo | None:
        """The running episode's record (robot 0's for a fleet: stamps and flow are shared)."""
        return self.infos[0] if self.infos else None

    @property
    def k(self) -> int:
        return int(self.core.k[0])

    @property
    def stamp_ns(self) -> int:
        # the running episode's own dt: a reconfiguration applies from the next episode on
        return self.info.start_ns + self.k * self.info.dt_ns

    @property
    def all_done(self) -> bool:
        return self.cfg.episodes > 0 and self.episodes_done >= self.cfg.episodes

    def draw_fleet_episode(self) -> Episodes:
        """The next episode of every robot: one draw each in robot order, all in the flow
        of robot 0's draw."""
        pinned = dict(self.cfg.pinned)
        drawn = Episodes.concatenate([draw_episode(self.rng, self.preset, pinned)
                                      for _ in range(self.n)])
        return Episodes(drawn.start, drawn.goal, np.repeat(drawn.params[:1], self.n, axis=0))

    def begin_episode(self) -> EpisodeInfo:
        """Start the next episode of every robot; returns robot 0's record."""
        ep = self.draw_fleet_episode()
        self.core.dt = self.cfg.dt
        self.core.horizon = self.cfg.horizon
        self.core.integrator = self.cfg.integrator
        self.core.start(ep, np.ones(self.n, dtype=bool))
        self.episode_index += 1
        flow = self.core.flow
        ep = self.core.episodes  # as placed in the flow's domain
        params = tuple((n, float(v)) for n, v in zip(flow.param_names, ep.params[0]))
        self.infos = [EpisodeInfo(
            index=self.episode_index, start_ns=self.next_start_ns, dt_ns=self.cfg.dt_ns,
            horizon=self.cfg.horizon, start=tuple(map(float, ep.start[i])),
            goal=tuple(map(float, ep.goal[i])), params=params,
            preset=self.preset.name, seed=self.cfg.seed, flow=flow.flow_id,
            flow_hash=flow.content_hash) for i in range(self.n)]
        self.next_start_ns = self.info.start_ns + (self.cfg.horizon + 1) * self.cfg.dt_ns
        self.last_applied = np.zeros((self.n, 2))
        self.totals[:] = 0.0
        self.min_separation = self._separation()
        return self.info

    def readings(self) -> Readings:
        """Readings at the current step, with sensor noise where configured."""
        return add_sensor_noise(self.core.last_readings, self.noise_rng,
                                check_noise(dict(self.cfg.sensor_noise)))

    def robot_messages(self, encoders: Sequence[codec.Encoder]) -> list[list[tuple[str, bytes]]]:
        """Each robot's per-step messages of the current step as (topic, CDR bytes), in the
        order sim_node publishes them: every sensor of the table, the neighbours (neighbours
        k > 0), then odom (a policy that has odom for a stamp has all of that stamp's
        readings). encoders: one per robot (its frame ids)."""
        ns = self.stamp_ns
        r = self.readings()
        ground = self.ground_velocity_all()
        out = []
        for i, enc in enumerate(encoders):
            messages = [(s.topic, enc.sensor(s, ns, r.sensors[name][i]))
                        for name, s in SENSORS.items()]
            if self.cfg.neighbours:
                messages.append((topics.NEIGHBOURS, enc.neighbours(ns, r.neighbours[i])))
            messages.append((topics.ODOM, enc.odom(ns, r.position[i], ground[i])))
            out.append(messages)
        return out

    def reading_messages(self, encoder: codec.Encoder) -> list[tuple[str, bytes]]:
        """One robot's per-step messages (robot_messages), its /tf, then /clock."""
        self._one_robot()
        ns = self.stamp_ns
        return self.robot_messages([encoder])[0] + [
            (topics.TF, encoder.tf(ns, self.core.position[0])),
            (topics.CLOCK, encoder.clock(ns))]

    def episode_messages(self, frame_id: str = codec.FRAME_ID,
                         robot: int = 0) -> list[tuple[str, object]]:
        """The latched messages of a robot's running episode as (topic, message object)."""
        info = self.infos[robot]
        out = [(topics.EPISODE, codec.episode_msg(info)),
               (topics.GOAL, codec.goal_msg(info.start_ns, np.array(info.goal), frame_id))]
        if info.has_params:
            out.append((topics.PARAMS, codec.flow_params_msg(info.params)))
        return out

    def ground_velocity_all(self) -> np.ndarray:
        """(N, 2): flow (true, noise-free) at each robot plus its command held over the last
        step."""
        return self.core.last_readings.velocity + self.last_applied

    def ground_velocity(self, robot: int = 0) -> np.ndarray:
        return self.ground_velocity_all()[robot]

    def summary(self, robot: int, steps: int, hits: int, success: bool) -> dict[str, Any]:
        """A robot's record of the running episode after `steps` steps (sim_node's summary
        line); a fleet's rows name the robot and the fleet's smallest separation so far."""
        info, totals = self.infos[robot], self.totals[robot]
        out = {'episode': self.episode_index, 'steps': steps,
               'return': float(totals[0]), 'distance_cost': float(totals[1]),
               'control_cost': float(totals[2]), 'hits': hits, 'success': success,
               'start': list(info.start), 'goal': list(info.goal),
               **dict(info.params), 'flow': info.flow}
        if self.n > 1:
            out.update(robot=self.cfg.robots[robot], min_separation=self.min_separation)
        return out

    def abort(self, reason: str, counts: bool = True) -> list[dict[str, Any]]:
        """End the running episode of every robot before its horizon; the summaries say why
        and how far it got (not a success, whatever the hits). counts: it takes one of the
        `episodes` (a timeout does; an episode a reset replaced does not)."""
        rows = [{**self.summary(i, self.k, int(self.core.hits[i]), False), 'aborted': reason}
                for i in range(self.n)]
        if counts:
            self.finished.extend(rows)
            self.episodes_done += 1
        return rows

    def step_fleet(self, u) -> FleetStep:
        """Apply commands u (N, 2) (m/s; saturated here) for one step. u must be finite."""
        _, info = self.core.step(check_actions(np.asarray(u, dtype=np.float64), self.n))
        self.last_applied = info['applied_action'].copy()
        terms = (info['reward'].copy(), info['distance_cost'].copy(),
                 info['control_cost'].copy())
        self.totals += np.stack(terms, axis=1)
        if self.n > 1:  # the core's distances at the new positions
            self.min_separation = min(self.min_separation,
                                      float(info['nearest_neighbour'].min()))
        done = self.k >= self.info.horizon
        if done:
            self.finished.extend(self.summary(i, self.info.horizon, int(info['hits'][i]),
                                              bool(info['is_success'][i]))
                                 for i in range(self.n))
            self.episodes_done += 1
        return FleetStep(*terms, self.last_applied, done)

    def _separation(self) -> float:
        """The fleet's smallest pairwise distance now (from the readings' distances)."""
        return float(self.core.nearest_distance().min())

    def step(self, u) -> StepResult:
        """One robot: apply command u (2,) (m/s; saturated here). u must be finite."""
        self._one_robot()
        res = self.step_fleet(np.asarray(u, dtype=np.float64)[None])
        return StepResult(float(res.reward[0]), float(res.distance_cost[0]),
                          float(res.control_cost[0]), res.applied[0], res.done)

    def _one_robot(self) -> None:
        if self.n != 1:
            raise ValueError(f'this call is for one robot; the fleet has {self.n} '
                             '(robot_messages, step_fleet)')
