"""The paper's parametric double gyre behind the flow interface: the closed form of
gyre_sim.flow, bit for bit, with (A, eps, omega) as the episode's parameter vector."""
from __future__ import annotations

from gyre_agent.contract.constants import DOMAIN_X, DOMAIN_Y
from gyre_sim import dynamics, flow
from gyre_sim.flows.base import Flow, FlowFields

RMS_SPEED = 0.2236
"""Under preset `paper` over the domain, 80 s and the parameter draws (200,000 samples)."""


class DoubleGyre(Flow):
    name = 'double_gyre'
    param_names = ('A', 'eps', 'omega')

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
        A, eps, omega = self.check_params(params)  # the fused closed-form RK4, bit for bit
        return dynamics.step(x, y, t, ux, uy, A, eps, omega, dt, integrator, flow_now)

    def place(self, points):
        return points

    def describe(self) -> dict:
        return {'kind': self.name, 'psi': 'A sin(pi f) sin(pi y), f = a x^2 + b x, '
                'a = eps sin(omega t), b = 1 - 2a'}
