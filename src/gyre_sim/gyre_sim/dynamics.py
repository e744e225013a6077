"""Robot kinematics in the flow: dx/dt = v(x, t) + u (docs/design.md, Physics).

One control step integrates over dt with u held constant (zero-order hold), by classic RK4
(default) or forward Euler, then clamps the position to the closed domain. Commands are
saturated per component to [-U_MAX, U_MAX]. All functions work on (N,) float64 arrays.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y, DT, U_MAX

INTEGRATORS = ('rk4', 'euler')


def check_settings(dt: float, horizon: int, integrator: str) -> None:
    """The one validation of a step length, an episode length and an integrator (the env,
    the evaluator and sim_node); a ValueError names the bad setting."""
    if not (isinstance(dt, (int, float)) and dt > 0 and np.isfinite(dt)):
        raise ValueError(f'dt must be a positive number of seconds, got {dt!r}')
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f'horizon must be an integer >= 1 step, got {horizon!r}')
    if integrator not in INTEGRATORS:
        raise ValueError(f'unknown integrator {integrator!r}; choose one of {INTEGRATORS}')


def saturate(u: np.ndarray, limit: float = U_MAX) -> np.ndarray:
    """Per-component saturation of commands to [-limit, limit]."""
    return np.clip(u, -limit, limit)


def clamp_to_domain(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clamp positions to the closed domain [0, 2] x [0, 1]."""
    return np.clip(x, 0.0, DOMAIN_X), np.clip(y, 0.0, DOMAIN_Y)


def integrate(velocity: Callable[[np.ndarray, np.ndarray, np.ndarray | float],
                                  tuple[np.ndarray, np.ndarray]],
              x: np.ndarray, y: np.ndarray, t, ux: np.ndarray, uy: np.ndarray,
              dt: float = DT, integrator: str = 'rk4',
              flow_now: tuple[np.ndarray, np.ndarray] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """One step of dx/dt = velocity(x, y, t) + u of any flow (u held), not clamped: the
    integrator of Flow.advance (gyre_sim.flows.double_gyre.advance is the same scheme fused
    with the double gyre's closed form)."""
    if integrator == 'euler':
        vx, vy = flow_now if flow_now is not None else velocity(x, y, t)
        return x + dt * (vx + ux), y + dt * (vy + uy)
    if integrator != 'rk4':
        raise ValueError(f'unknown integrator {integrator!r}; choose one of {INTEGRATORS}')
    h = 0.5 * dt
    k1x, k1y = flow_now if flow_now is not None else velocity(x, y, t)
    k1x, k1y = k1x + ux, k1y + uy
    k2x, k2y = velocity(x + h * k1x, y + h * k1y, t + h)
    k2x, k2y = k2x + ux, k2y + uy
    k3x, k3y = velocity(x + h * k2x, y + h * k2y, t + h)
    k3x, k3y = k3x + ux, k3y + uy
    k4x, k4y = velocity(x + dt * k3x, y + dt * k3y, t + dt)
    k4x, k4y = k4x + ux, k4y + uy
    sixth = dt / 6.0
    return (x + sixth * (k1x + 2.0 * (k2x + k3x) + k4x),
            y + sixth * (k1y + 2.0 * (k2y + k3y) + k4y))
