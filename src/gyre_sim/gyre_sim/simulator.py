"""The simulator behind sim_node, without ROS: config, episode sequence, stamps, readings.

It drives the env's own NavigationCore (N = 1), and draws episodes exactly as
DoubleGyreNavEnv does: reset(seed=seed) for the first, reset() for the following ones, so a
lockstep ROS run reproduces the in-process rollout of the same seed.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np
from gymnasium.utils import seeding

from gyre_agent.contract import codec, topics
from gyre_agent.contract.constants import HORIZON, NS_PER_S
from gyre_agent.contract.sensors import SENSORS
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.contract.readings import Readings
from gyre_agent.observations import ObservationSpec
from gyre_sim import dynamics
from gyre_sim.env import NavigationCore, check_actions
from gyre_sim.flows import load_flow
from gyre_sim.episodes import PIN_KEYS, RANGE_KEYS, draw_episode, get_preset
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

    def __post_init__(self) -> None:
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
        for key, _ in self.pinned:
            if key not in PIN_KEYS:
                raise ValueError(f'unknown pinned key {key!r}; allowed {PIN_KEYS}')
        for key, _ in self.ranges:
            if key not in RANGE_KEYS:
                raise ValueError(f'unknown range {key!r}; allowed {RANGE_KEYS}')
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
    reward: float
    distance_cost: float
    control_cost: float
    applied: np.ndarray
    done: bool


class Simulator:
    """Episode sequence of one robot. Stamps are monotonic across episodes: episode e+1
    starts one tick after step `horizon` of episode e."""

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.preset = cfg.preset_obj()
        self.core = NavigationCore(1, ObservationSpec('naive'), self.preset, cfg.dt,
                                   cfg.horizon, cfg.integrator, flow=load_flow(cfg.flow))
        self.rng = seeding.np_random(cfg.seed)[0]
        self.noise_rng = noise_rng(cfg.seed)
        self.episode_index = -1
        self.next_start_ns = 0
        self.info: EpisodeInfo | None = None
        self.last_applied = np.zeros(2)
        self.totals = np.zeros(3)  # return, distance cost, control cost
        self.finished: list[dict[str, Any]] = []

    def reconfigure(self, cfg: SimConfig) -> None:
        """New settings take effect at the next episode (the physics of a running one stays)."""
        if cfg.flow != self.cfg.flow:
            self.core.flow = load_flow(cfg.flow)
        self.cfg = cfg
        self.preset = cfg.preset_obj()
        self.core.preset = self.preset

    @property
    def k(self) -> int:
        return int(self.core.k[0])

    @property
    def stamp_ns(self) -> int:
        # the running episode's own dt: a reconfiguration applies from the next episode on
        return self.info.start_ns + self.k * self.info.dt_ns

    @property
    def all_done(self) -> bool:
        return self.cfg.episodes > 0 and len(self.finished) >= self.cfg.episodes

    def begin_episode(self) -> EpisodeInfo:
        ep = draw_episode(self.rng, self.preset, dict(self.cfg.pinned))
        self.core.dt = self.cfg.dt
        self.core.horizon = self.cfg.horizon
        self.core.integrator = self.cfg.integrator
        self.core.start(ep, np.ones(1, dtype=bool))
        self.episode_index += 1
        flow = self.core.flow
        ep = self.core.episodes  # as placed in the flow's domain
        A, eps, omega = (float(ep.A[0]), float(ep.eps[0]), float(ep.omega[0])) \
            if flow.param_names else (0.0, 0.0, 0.0)
        self.info = EpisodeInfo(
            index=self.episode_index, start_ns=self.next_start_ns, dt_ns=self.cfg.dt_ns,
            horizon=self.cfg.horizon, start=tuple(map(float, ep.start[0])),
            goal=tuple(map(float, ep.goal[0])), A=A, eps=eps, omega=omega,
            preset=self.preset.name, seed=self.cfg.seed, flow=flow.flow_id,
            flow_hash=flow.content_hash)
        self.next_start_ns = self.info.start_ns + (self.cfg.horizon + 1) * self.cfg.dt_ns
        self.last_applied = np.zeros(2)
        self.totals[:] = 0.0
        return self.info

    def readings(self) -> Readings:
        """Readings at the current step, with sensor noise where configured."""
        return add_sensor_noise(self.core.last_readings, self.noise_rng,
                                check_noise(dict(self.cfg.sensor_noise)))

    def reading_messages(self, encoder: codec.Encoder) -> list[tuple[str, bytes]]:
        """The per-step messages of the current step as (topic, CDR bytes), in the order
        sim_node publishes them: every sensor of the table, odom (a policy that has odom for
        a stamp has all of that stamp's readings), then /clock."""
        ns = self.stamp_ns
        r = self.readings()
        out = [(s.topic, encoder.sensor(s, ns, r.sensors[name][0]))
               for name, s in SENSORS.items()]
        out.append((topics.ODOM, encoder.odom(ns, r.position[0], self.ground_velocity())))
        out.append((topics.TF, encoder.tf(ns, r.position[0])))
        out.append((topics.CLOCK, encoder.clock(ns)))
        return out

    def episode_messages(self, frame_id: str = codec.FRAME_ID) -> list[tuple[str, object]]:
        """The latched messages of the running episode as (topic, message object)."""
        info = self.info
        out = [(topics.EPISODE, codec.episode_msg(info)),
               (topics.GOAL, codec.goal_msg(info.start_ns, np.array(info.goal), frame_id))]
        if info.has_params:
            out.append((topics.PARAMS, codec.flow_params_msg(info.A, info.eps, info.omega)))
        return out

    def ground_velocity(self) -> np.ndarray:
        """Flow (true, noise-free) at the robot plus the command held over the last step."""
        return self.core.last_readings.velocity[0] + self.last_applied

    def summary(self, steps: int, hits: int, success: bool) -> dict[str, Any]:
        """The record of the running episode after `steps` steps (sim_node's summary line)."""
        return {'episode': self.episode_index, 'steps': steps,
                'return': float(self.totals[0]), 'distance_cost': float(self.totals[1]),
                'control_cost': float(self.totals[2]), 'hits': hits, 'success': success,
                'start': list(self.info.start), 'goal': list(self.info.goal),
                'A': self.info.A, 'eps': self.info.eps, 'omega': self.info.omega,
                'flow': self.info.flow}

    def abort(self, reason: str, counts: bool = True) -> dict[str, Any]:
        """End the running episode before its horizon; its summary says why and how far it
        got (not a success, whatever its hits). counts: it takes one of the `episodes` (a
        timeout does; an episode a reset replaced does not)."""
        summary = {**self.summary(self.k, int(self.core.hits[0]), False), 'aborted': reason}
        if counts:
            self.finished.append(summary)
        return summary

    def step(self, u) -> StepResult:
        """Apply command u (m/s; saturated here) for one step. u must be finite."""
        _, info = self.core.step(check_actions(np.asarray(u, dtype=np.float64)[None], 1))
        self.last_applied = info['applied_action'][0].copy()
        terms = (float(info['reward'][0]), float(info['distance_cost'][0]),
                 float(info['control_cost'][0]))
        self.totals += terms
        done = self.k >= self.info.horizon
        if done:
            self.finished.append(self.summary(self.info.horizon, int(info['hits'][0]),
                                              bool(info['is_success'][0])))
        return StepResult(*terms, self.last_applied, done)
