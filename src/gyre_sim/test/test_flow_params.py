"""A flow with a parameter vector of its own goes through every layer by name: the preset's
draw and pins, the env's observations and reset info, the simulator's episode record and
flow/params, the reading assembler and the observation builder."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gyre_agent.contract import codec, topics
from gyre_agent.contract.assembler import ReadingAssembler
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.observations import ObservationSpec
from gyre_sim.env import DoubleGyreNavEnv
from gyre_sim.episodes import Preset, register_preset, unregister_preset
from gyre_sim.flows import Flow, FlowFields, register_flow, unregister_flow
from gyre_sim.simulator import SimConfig, Simulator


class Drift(Flow):
    """A uniform current of a drawn speed and heading."""

    name = 'drift_test'
    param_names = ('speed', 'heading')
    param_bounds = {'speed': (0.0, 1.0), 'heading': (-math.pi, math.pi)}

    @property
    def domain(self):
        return (0.0, 2.0, 0.0, 1.0)

    @property
    def characteristic_speed(self):
        return 0.1

    def fields(self, x, y, t, params=None):
        speed, heading = self.check_params(params)
        shape = np.broadcast(np.asarray(x), np.asarray(y), np.asarray(t)).shape
        vx = np.broadcast_to(speed * np.cos(heading), shape).astype(np.float64)
        vy = np.broadcast_to(speed * np.sin(heading), shape).astype(np.float64)
        return FlowFields(vx, vy, np.zeros(shape))

    def describe(self):
        return {'kind': self.name}


@pytest.fixture
def drift():
    register_flow(Drift)  # before its preset: a preset checks its flow's parameters
    try:
        register_preset(Preset('drift_test', params=(('speed', (0.05, 0.15)),
                                                     ('heading', (-3.0, 3.0))),
                               observed=('heading', 'speed'), flow='drift_test'))
        yield
    finally:
        unregister_preset('drift_test')
        unregister_flow(Drift.name)


def test_the_env_observes_the_flows_own_parameters_by_name(drift):
    env = DoubleGyreNavEnv('velocity', with_params=True, preset='drift_test', flow='drift_test')
    assert env.spec_obs.feature_names() == ['d_x', 'd_y', 'v_x[t]', 'v_y[t]', 'heading',
                                           'speed']
    obs, info = env.reset(seed=2)
    assert set(info) == {'start', 'goal', 'speed', 'heading'}
    assert 0.05 <= info['speed'] <= 0.15
    np.testing.assert_allclose(obs[2:4], [info['speed'] * math.cos(info['heading']),
                                          info['speed'] * math.sin(info['heading'])], rtol=1e-6)
    np.testing.assert_allclose(obs[4:], [info['heading'], info['speed']], rtol=1e-6)
    # the default normalisation of a parameter: the middle and half-width of its range
    np.testing.assert_allclose(env.observation_scale[4:], [3.0, 0.05], rtol=1e-6)
    _, pinned = env.reset(seed=2, options={'speed': 0.1})
    assert pinned['speed'] == 0.1 and pinned['heading'] == info['heading']  # draws unshifted
    with pytest.raises(ValueError, match=r"allowed: \('start', 'goal', 'speed', 'heading'"):
        env.reset(options={'A': 0.1})
    with pytest.raises(ValueError, match=r'pinned: speed must lie in \[0, 1\], got 2.0'):
        env.reset(options={'speed': 2.0})
    with pytest.raises(ValueError, match=r"read \['eps', 'omega'\], which flow drift_test"):
        DoubleGyreNavEnv('velocity', with_params=True, flow='drift_test')
    shown = DoubleGyreNavEnv('naive', preset='drift_test', flow='drift_test',
                             render_mode='rgb_array')
    shown.reset(seed=1)
    assert shown.render().shape == (200, 400, 3)  # frames of any flow


def test_episode_record_flow_params_and_assembler_carry_the_names(drift):
    sim = Simulator(SimConfig(seed=4, horizon=5, episodes=1, preset='drift_test',
                              flow='drift_test'))
    info = sim.begin_episode()
    assert info.param_names == ('speed', 'heading')
    assert EpisodeInfo.from_json(info.to_json()) == info
    latched = dict(sim.episode_messages())
    params = codec.flow_params(latched[topics.PARAMS], info.param_names)
    assert latched[topics.PARAMS].layout.dim[0].label == 'speed,heading'
    assert params == info.params
    from gyre_sim import viz
    assert isinstance(viz.flow_of(info, viz.VizConfig()), Drift)  # the viz draws this flow
    row = sim.summary(0, 0, 0, False)
    assert row['speed'] == dict(info.params)['speed'] and 'A' not in row
    spec = ObservationSpec('naive', with_params=True, params=('speed',))
    assert spec.dim == 4 and spec.feature_names() == ['t', 'd_x', 'd_y', 'speed']
    asm = ReadingAssembler(spec.needs)
    asm.on_episode(info)
    asm.on_goal(info.start_ns, np.array(info.goal))
    asm.on_odom(info.start_ns, np.array(info.start))
    assert asm.pop_ready() == []  # waits for the episode's flow/params
    asm.on_params(params)
    (step,) = asm.pop_ready()
    assert {n: v.tolist() for n, v in step.readings.params.items()} == \
        {n: [v] for n, v in info.params}


def test_a_preset_names_its_flows_parameters():
    with pytest.raises(ValueError, match=r"flow double_gyre takes parameters \['A', 'eps', "):
        Preset('bad', params=(('speed', (0.0, 1.0)),))
    with pytest.raises(ValueError, match=r"observes \['speed'\], which it does not draw"):
        Preset('bad', params=(('A', (0.1, 0.1)), ('eps', (0.0, 0.5)), ('omega', (0.5, 2.0))),
               observed=('speed',))
    with pytest.raises(ValueError, match="unknown flow 'nowhere'"):
        Preset('bad', params=(('x', (0.0, 1.0)),), flow='nowhere')
    with pytest.raises(ValueError, match=r"params must be a tuple of parameter names, got 'eps'"):
        ObservationSpec('velocity', 1, True, 'eps')
    old = {'kind': 'velocity', 'memory': 1, 'with_params': True, 'varied': 'A'}
    assert ObservationSpec.from_dict(old).params == ('A', 'omega')  # earlier checkpoints
