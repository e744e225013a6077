"""The paper's parametric double gyre behind the flow interface: the closed form of
gyre_sim.flow, bit for bit, with (A, eps, omega) as the episode's parameter vector.

Everything that knows these three names lives here and in gyre_sim.flow: their bounds, the
two presets' ranges and which of them an agent "with parameters" observes, their
normalisation, the closed-form bounds of the velocity and vorticity readings, and the RK4
step fused with the closed form.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y, DT
from gyre_sim import dynamics, flow
from gyre_sim.flow import PI, flow_terms
from gyre_sim.flows.base import Flow, FlowFields

RMS_SPEED = 0.2236
"""Under preset `paper` over the domain, 80 s and the parameter draws (200,000 samples)."""
A_MAX = 10.0
"""The largest flow amplitude an episode may draw (m^2/s: a top speed of 31 m/s, 150x the
robot's), so that every reading stays finite."""
OMEGA_MAX = 100.0
"""The largest angular frequency (rad/s) an episode may draw."""
OMEGA_RANGE = (0.5, 2.0 * math.pi / 3.0)

PRESETS: dict[str, dict] = {
    # The published code of the paper's group: A fixed, the oscillation amplitude eps random;
    # an agent with parameters observes (eps, omega).
    'paper': {'params': {'A': (0.1, 0.1), 'eps': (0.0, 0.5), 'omega': OMEGA_RANGE},
              'observed': ('eps', 'omega')},
    # The paper's text read literally: A in [0, 0.5], eps fixed at 0.1; observed (A, omega).
    'paper-literal': {'params': {'A': (0.0, 0.5), 'eps': (0.1, 0.1), 'omega': OMEGA_RANGE},
                      'observed': ('A', 'omega')},
}
"""The episode distributions of the double gyre: parameter ranges (low, high) and the
parameters an agent with parameters observes (gyre_sim.episodes.Preset builds on them)."""
ROBUSTNESS = (*(('A', (a, a)) for a in (0.1, 0.3, 0.5, 0.7)),
              *(('omega', r) for r in ((0.2, 0.5), OMEGA_RANGE, (OMEGA_RANGE[1], 3.5))))
"""The paper's robustness conditions: (parameter, (low, high)) replacing a preset's range
(low == high pins it): the amplitude A pinned, omega's range moved."""


class DoubleGyre(Flow):
    name = 'double_gyre'
    param_names = ('A', 'eps', 'omega')
    # f(x) = a x^2 + (1 - 2a) x maps [0, 2] onto itself only for |a| = |eps sin| <= 1/2.
    param_bounds = {'A': (0.0, A_MAX), 'eps': (0.0, 0.5), 'omega': (0.0, OMEGA_MAX)}
    param_descriptions = {'A': 'flow amplitude A (m^2/s)', 'eps': 'oscillation amplitude eps',
                          'omega': 'angular frequency omega (rad/s)'}

    @property
    def domain(self) -> tuple[float, float, float, float]:
        return (0.0, DOMAIN_X, 0.0, DOMAIN_Y)

    @property
    def characteristic_speed(self) -> float:
        return RMS_SPEED

    def fields(self, x, y, t, params=None) -> FlowFields:
        A, eps, omega = self.check_params(params)
        return flow.fields(x, y, t, A, eps, omega)

    def advance(self, x, y, t, ux, uy, params=None, dt=0.1, integrator='rk4', flow_now=None):
        A, eps, omega = self.check_params(params)
        return advance(x, y, t, ux, uy, A, eps, omega, dt, integrator, flow_now)

    def place(self, points):
        return points

    def period(self, params=None) -> float | None:
        omega = float(self.check_params(params)[2])
        return 2 * math.pi / omega if omega > 0 else None

    def describe(self) -> dict:
        return {'kind': self.name, 'psi': 'A sin(pi f) sin(pi y), f = a x^2 + b x, '
                'a = eps sin(omega t), b = 1 - 2a'}

    def strength(self, ranges: Mapping[str, tuple[float, float]]) -> float:
        """The sensor table's normalisation argument: the largest amplitude A of the ranges."""
        return ranges['A'][1]

    def param_normalisation(self, name: str, low: float, high: float) -> tuple[float, float]:
        """(loc, scale) of an observed parameter: omega around the middle of the paper's
        range, an amplitude (A or eps) around half its largest value."""
        if name == 'omega':
            return 1.3, 0.8
        return high / 2, max(high / 2, 1e-3)


def velocity_bound(ranges: Mapping[str, tuple[float, float]]) -> list[float]:
    """The largest |v_x|, |v_y| under the ranges: pi A and pi A (1 + 2 eps)."""
    A, eps = ranges['A'][1], ranges['eps'][1]
    return [math.pi * A, math.pi * A * (1 + 2 * eps)]


def vorticity_bound(ranges: Mapping[str, tuple[float, float]]) -> list[float]:
    # |zeta| <= pi^2 A (f'^2 + 1) + 2 a pi A with |f'| = |2 a x + 1 - 2a| <= 1 + 2 eps
    A, eps = ranges['A'][1], ranges['eps'][1]
    return [math.pi ** 2 * A * ((1 + 2 * eps) ** 2 + 1) + 2 * eps * math.pi * A]


def _flow_at(x, y, a, pa):
    vx, vy, *_ = flow_terms(x, y, a, pa)
    return vx, vy


def advance(x: np.ndarray, y: np.ndarray, t: float | np.ndarray, ux: np.ndarray,
            uy: np.ndarray, A: np.ndarray, eps: np.ndarray, omega: np.ndarray, dt: float = DT,
            integrator: str = 'rk4', flow_now: tuple[np.ndarray, np.ndarray] | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Advance positions by one control step of length dt and clamp them to the domain: the
    scheme of dynamics.integrate fused with the closed form (the sub-step times share their
    sines).

    ux, uy must already be saturated; they are held constant over the step. flow_now, the
    flow velocity at (x, y, t) if already known (flow.velocity gives the same bits), saves
    one evaluation.
    """
    pa = PI * A
    if integrator == 'rk4':
        ah = eps * np.sin(omega * (t + 0.5 * dt))
        a1 = eps * np.sin(omega * (t + dt))
        h = 0.5 * dt
        k1x, k1y = flow_now if flow_now is not None else \
            _flow_at(x, y, eps * np.sin(omega * t), pa)
        k1x = k1x + ux
        k1y = k1y + uy
        k2x, k2y = _flow_at(x + h * k1x, y + h * k1y, ah, pa)
        k2x += ux
        k2y += uy
        k3x, k3y = _flow_at(x + h * k2x, y + h * k2y, ah, pa)
        k3x += ux
        k3y += uy
        k4x, k4y = _flow_at(x + dt * k3x, y + dt * k3y, a1, pa)
        k4x += ux
        k4y += uy
        sixth = dt / 6.0
        nx = x + sixth * (k1x + 2.0 * (k2x + k3x) + k4x)
        ny = y + sixth * (k1y + 2.0 * (k2y + k3y) + k4y)
    elif integrator == 'euler':
        vx, vy = flow_now if flow_now is not None else _flow_at(x, y, eps * np.sin(omega * t), pa)
        nx = x + dt * (vx + ux)
        ny = y + dt * (vy + uy)
    else:
        raise ValueError(f'unknown integrator {integrator!r}; choose one of '
                         f'{dynamics.INTEGRATORS}')
    return dynamics.clamp_to_domain(nx, ny)
