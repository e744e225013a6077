"""The oracle: a sampling model-predictive controller that knows the flow model and the
episode's parameters. It is a heuristic planner with full flow knowledge: what it reaches is a
lower bound on what full knowledge allows, not an upper bound on what an agent can reach.

Every `block` seconds it plans the next `horizon` seconds as piecewise-constant commands
(one per block) by the cross-entropy method: sample command sequences around the current
plan, roll them out with the exact flow model, keep the elites, refit, repeat. The first
block of the plan is then held (zero-order hold, as the robot's own commands are) until the
next replan; the plan is shifted by one block to warm-start the next. A rollout integrates
each block in `substeps` RK4 steps; the default, block / dt, is exactly the env's own step,
and every step is scored with the env's reward (gyre_sim.reward), so the planner optimises the
return it is evaluated on. Commands respect the 0.2 m/s per-component saturation by
construction (samples clipped).

It acts on raw readings (position, time, goal, the flow's parameters), not on an observation
vector: `uses_readings = True`, `act_readings(readings)`; the evaluator and policy_node pass them.
Its model is a gyre_sim.flows.Flow (the double gyre unless `use_flow` names another, as the
evaluator does for the flow it runs), stepped by the flow's own integrator.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from gyre_agent.contract.readings import Readings
from gyre_agent.controllers import ReadingsController
from gyre_agent.observations import ObservationSpec
from gyre_sim import dynamics
from gyre_sim.flows import DoubleGyre, Flow
from gyre_sim.reward import reward_terms


@dataclasses.dataclass(frozen=True)
class OracleConfig:
    horizon: float = 4.0
    """Planning horizon in seconds."""
    block: float = 0.5
    """Seconds per command block: the plan's resolution and the replanning period."""
    samples: int = 64
    """Command sequences sampled per robot and iteration."""
    iterations: int = 3
    """Cross-entropy iterations per replan."""
    elites: int = 8
    """Best samples the sampling distribution is refitted to."""
    init_std: float = 0.15
    """Initial standard deviation of the commands (m/s, per component)."""
    u_max: float = dynamics.U_MAX
    """Saturation of each command component (m/s)."""
    dt: float = dynamics.DT
    """Control step of the robot (s); a block is block / dt steps."""
    substeps: int = 5
    """RK4 steps per block in a rollout, each scored with the reward; block / dt (5) is the
    env's own step. 1 is the coarse planner of earlier versions (one 0.5 s RK4 step)."""
    seed: int = 0
    """Seed of the sampling."""

    def __post_init__(self) -> None:
        if not (self.block > 0 and self.horizon >= self.block):
            raise ValueError(f'oracle: need 0 < block <= horizon, got block={self.block}, '
                             f'horizon={self.horizon}')
        if not 0 < self.elites <= self.samples:
            raise ValueError(f'oracle: need 0 < elites <= samples, got {self.elites}, '
                             f'{self.samples}')
        if self.iterations < 1 or self.init_std <= 0:
            raise ValueError('oracle: iterations >= 1 and init_std > 0 required')
        if self.substeps < 1:
            raise ValueError(f'oracle: substeps must be >= 1, got {self.substeps}')

    @property
    def blocks(self) -> int:
        return int(round(self.horizon / self.block))

    @property
    def steps_per_block(self) -> float:
        return self.block / self.dt


def rollout_costs(x0: np.ndarray, t0: np.ndarray, goal: np.ndarray, params,
                  u: np.ndarray, cfg: OracleConfig, flow: Flow | None = None) -> np.ndarray:
    """Cost (minus the reward summed over the rollout) of command sequences u (N, S, B, 2)
    from positions x0 (N, 2) at times t0 (N,) in `flow` (None: the double gyre) with the
    episodes' flow parameters (one (N,) array per name of flow.param_names, or None):
    (N, S), lower is better."""
    flow = DoubleGyre() if flow is None else flow
    n, s, b, _ = u.shape
    x = np.broadcast_to(x0[:, None, 0], (n, s)).copy()
    y = np.broadcast_to(x0[:, None, 1], (n, s)).copy()
    t = np.broadcast_to(t0[:, None], (n, s))
    params = tuple(np.broadcast_to(np.asarray(p, dtype=np.float64)[:, None], (n, s))
                   for p in params) if flow.param_names else None
    g = np.broadcast_to(goal[:, None, :], (n, s, 2))
    h = cfg.block / cfg.substeps
    # each substep stands for h / dt control steps of the reward (1 with the default)
    weight = h / cfg.dt
    cost = np.zeros((n, s))
    for j in range(b):
        uj = u[:, :, j]
        for i in range(cfg.substeps):
            x, y = flow.advance(x, y, t + j * cfg.block + i * h, uj[..., 0], uj[..., 1],
                                params, h, 'rk4')
            cost -= weight * reward_terms(np.stack([x, y], axis=-1), g, uj).reward
    return cost


class Oracle(ReadingsController):
    """Sampling MPC with full knowledge of the flow (see the module docstring)."""

    name = 'oracle'
    spec = ObservationSpec('naive')  # not read: the oracle acts on readings

    def __init__(self, config: OracleConfig = OracleConfig()) -> None:
        self.cfg = config
        self.flow: Flow = DoubleGyre()
        self.rng = np.random.default_rng(config.seed)
        self.plan: np.ndarray | None = None  # (N, B, 2)
        self.plan_t: np.ndarray | None = None  # time of each robot's last replan

    def use_flow(self, flow: Flow) -> None:
        """Plan in `flow` from now on (the evaluator calls it with the flow it runs)."""
        self.flow = flow

    def reset(self) -> None:
        self.plan = self.plan_t = None
        self.rng = np.random.default_rng(self.cfg.seed)

    def act_readings(self, r: Readings) -> np.ndarray:
        cfg, n = self.cfg, len(r.t)
        t = np.asarray(r.t, dtype=np.float64)
        if self.plan is None or self.plan.shape[0] != n:
            self.plan = np.zeros((n, cfg.blocks, 2))
            self.plan_t = np.full(n, -np.inf)
        elapsed = t - self.plan_t
        due = (elapsed >= cfg.block - 1e-9) | (elapsed < 0)  # block over, or a new episode
        if due.any():
            idx = np.flatnonzero(due)
            fresh = elapsed[idx] < 0
            mean = np.concatenate([self.plan[idx, 1:], self.plan[idx, -1:]], axis=1)
            mean[fresh] = 0.0
            self.plan[idx] = self._cem(r, idx, mean)
            self.plan_t[idx] = t[idx]
        return self.plan[:, 0].copy()

    def _cem(self, r: Readings, idx: np.ndarray, mean: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        std = np.full_like(mean, cfg.init_std)
        params = [r.params[n][idx] for n in self.flow.param_names]
        args = (r.position[idx], np.asarray(r.t, dtype=np.float64)[idx], r.goal[idx], params)
        best_u = mean.copy()
        best_c = rollout_costs(*args, mean[:, None], cfg, self.flow)[:, 0]
        rows = np.arange(len(idx))[:, None]
        for _ in range(cfg.iterations):
            noise = self.rng.standard_normal((len(idx), cfg.samples) + mean.shape[1:])
            u = np.clip(mean[:, None] + std[:, None] * noise, -cfg.u_max, cfg.u_max)
            c = rollout_costs(*args, u, cfg, self.flow)
            elite = np.argsort(c, axis=1)[:, :cfg.elites]
            eu = u[rows, elite]
            mean, std = eu.mean(axis=1), eu.std(axis=1) + 1e-3
            top = c[rows[:, 0], elite[:, 0]]
            better = top < best_c
            best_c = np.where(better, top, best_c)
            best_u[better] = u[rows[:, 0], elite[:, 0]][better]
        return best_u


def make_oracle(spec: ObservationSpec | None = None) -> Oracle:
    """The `oracle` of the controller registry (entry point gyre.controllers): it reads the
    flow parameters, whatever observation spec it is offered."""
    return Oracle()
