"""AgentEnvs (the trainer's envs of K agents stepped as one physics batch) against each
agent's own DoubleGyreNavVectorEnv: the same observations, rewards, infos and episode ends
through an autoreset, and states that move between the two."""
import numpy as np
import pytest

from gyre_agent.contract.constants import U_MAX
from gyre_agent.observations import ObservationSpec
from gyre_sim.env import AgentEnvs, DoubleGyreNavVectorEnv

SPECS = [ObservationSpec('naive'), ObservationSpec('velocity_history', 3),
         ObservationSpec('vorticity', 1, True, ('eps', 'omega')),
         ObservationSpec('vorticity_history', 5)]
N, HORIZON = 3, 12


def pair():
    seeds = [[10 * i + j for j in range(N)] for i in range(len(SPECS))]
    separate = [DoubleGyreNavVectorEnv(N, s, horizon=HORIZON) for s in SPECS]
    first = [env.reset(seed=sd)[0] for env, sd in zip(separate, seeds)]
    fused = AgentEnvs(SPECS, N, horizon=HORIZON)
    return separate, first, fused, fused.reset(seeds)


def step_both(separate, fused, actions):
    outs = [env.step(actions[i]) for i, env in enumerate(separate)]
    return outs, fused.step(actions)


def assert_same(outs, fused_out):
    obs, reward, term, trunc, info = fused_out
    for i, o in enumerate(outs):
        np.testing.assert_array_equal(obs[i], o[0])
        np.testing.assert_array_equal(reward[i], o[1])
        np.testing.assert_array_equal(term[i], o[2])
        np.testing.assert_array_equal(trunc[i], o[3])
        for key in ('distance_cost', 'control_cost', 'hits', 'applied_action'):
            np.testing.assert_array_equal(info[key][i], o[4][key])
        if o[3].any():
            np.testing.assert_array_equal(info['final_obs'][i], o[4]['final_obs'])


def test_agent_envs_step_as_each_agents_vector_env():
    separate, first, fused, fused_first = pair()
    for a, b in zip(first, fused_first):
        np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(2 * HORIZON + 3):  # through two autoresets
        actions = rng.uniform(-1.5 * U_MAX, 1.5 * U_MAX, (len(SPECS), N, 2))
        outs, out = step_both(separate, fused, actions)
        assert_same(outs, out)
        ends += int(out[3].any())
    assert ends == 2


def test_states_move_between_agent_envs_and_vector_envs():
    separate, _, fused, _ = pair()
    rng = np.random.default_rng(1)
    for _ in range(HORIZON):  # an episode boundary: where the trainer saves
        step_both(separate, fused, rng.uniform(-U_MAX, U_MAX, (len(SPECS), N, 2)))
    states = [env.get_state() for env in separate]
    for (rngs, eps), (frngs, feps) in zip(states, fused.get_state()):
        assert rngs == frngs
        for a, b in zip(eps, feps):
            np.testing.assert_array_equal(a, b)
    other = AgentEnvs(SPECS, N, horizon=HORIZON)
    obs = other.set_state(states)
    for a, b in zip(obs, fused.observe()):
        np.testing.assert_array_equal(a, b)
    for _ in range(HORIZON + 2):
        actions = rng.uniform(-U_MAX, U_MAX, (len(SPECS), N, 2))
        outs, out = step_both(separate, other, actions)
        assert_same(outs, out)


def test_bad_shapes_are_named():
    fused = AgentEnvs(SPECS, N)
    with pytest.raises(ValueError, match='need 4 lists of 3 seeds'):
        fused.reset([[1, 2, 3]])
    with pytest.raises(RuntimeError, match='before reset'):
        fused.step(np.zeros((4, N, 2)))
    fused.reset([[1, 2, 3]] * 4)
    with pytest.raises(ValueError, match=r'actions of shape \(3, 2\), need \(4, 3, 2\)'):
        fused.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match='state of 1 agents for 4'):
        fused.set_state([([], None)])
