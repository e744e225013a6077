import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import gyre_sim  # noqa: F401  (registers the env ids)
from gyre_agent.controllers import make_controller
from gyre_agent.observations import KINDS
from gyre_sim.env import DoubleGyreNavEnv, DoubleGyreNavVectorEnv
from gyre_sim.episodes import heldout_episodes

ENV_ID = 'gyre_sim/DoubleGyreNav-v0'


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('preset', ['paper', 'paper-literal'])
def test_check_env_without_a_warning(kind, preset):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        env = gym.make(ENV_ID, observation=kind, memory=4, with_params=True, preset=preset,
                       render_mode='rgb_array')
        check_env(env.unwrapped)
    assert not caught, [str(w.message) for w in caught]
    assert np.isfinite(env.observation_space.low).all()


@pytest.mark.parametrize('kind', KINDS)
def test_observations_stay_inside_the_physical_bounds(kind):
    for preset in ('paper', 'paper-literal'):
        v = DoubleGyreNavVectorEnv(64, kind, memory=3, with_params=True, preset=preset)
        obs, _ = v.reset(seed=1)
        space = v.single_observation_space
        rng = np.random.default_rng(0)
        for _ in range(800):
            obs, *_ = v.step(rng.uniform(-0.2, 0.2, (64, 2)))
            assert (obs >= space.low).all() and (obs <= space.high).all()


def test_render_and_normalized_observations():
    env = gym.make(ENV_ID, render_mode='rgb_array', normalize=True)
    assert env.spec.max_episode_steps == 800
    assert env.metadata['render_modes'] == ['rgb_array'] and env.metadata['render_fps'] == 10
    obs, _ = env.reset(seed=2)
    raw = DoubleGyreNavEnv()
    raw_obs, _ = raw.reset(seed=2)
    u = env.unwrapped
    np.testing.assert_allclose(obs, (raw_obs - u.observation_loc) / u.observation_scale,
                               rtol=1e-6)
    for _ in range(20):
        env.step(np.array([0.1, 0.0]))
    f = env.render()
    assert f.shape == (200, 400, 3) and f.dtype == np.uint8 and f.std() > 10


def test_make_and_pinned_reset():
    env = gym.make(ENV_ID, observation='velocity_history', memory=10, with_params=False,
                   preset='paper')
    obs, info = env.reset(seed=1, options={'start': (0.5, 0.5), 'goal': (1.5, 0.25), 'A': 0.1,
                                           'eps': 0.2, 'omega': 1.0})
    assert obs.dtype == np.float32 and obs.shape == (22,)
    np.testing.assert_allclose(obs[:2], [-1.0, 0.25])
    assert info['eps'] == 0.2 and info['omega'] == 1.0
    # the left gyre at eps sin(0) = 0: v at (0.5, 0.5) is (0, 0) ... exactly the centre
    np.testing.assert_allclose(obs[2:], 0.0, atol=1e-7)


def test_truncation_at_800_never_terminated_and_costs():
    env = DoubleGyreNavEnv('naive')
    obs, _ = env.reset(seed=3)
    ret = dist = ctrl = 0.0
    for k in range(800):
        obs, r, term, trunc, info = env.step(np.array([0.1, -0.3]))
        assert not term
        assert trunc == (k == 799)
        ret += r
        dist += info['distance_cost']
        ctrl += info['control_cost']
        assert info['applied_action'][1] == -0.2  # saturated
    assert obs[0] == pytest.approx(80.0)
    assert info['control_cost'] == pytest.approx(10 * (0.01 + 0.04))
    assert ret == pytest.approx(-dist - ctrl + info['hits'])
    with pytest.raises(RuntimeError):
        env.step(np.zeros(2))


@pytest.mark.parametrize('bad, match', [
    (np.array([np.nan, 0.0]), 'NaN or infinite'),
    (np.array([np.inf, 0.0]), 'NaN or infinite'),
    (np.zeros(3), r'shape \(2,\)'),
])
def test_bad_actions_rejected(bad, match):
    env = DoubleGyreNavEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(bad)


def test_bad_construction_rejected():
    with pytest.raises(ValueError, match='unknown observation kind'):
        DoubleGyreNavEnv('pressure')
    with pytest.raises(ValueError, match=r'M must be in \[1, 800\]'):
        DoubleGyreNavEnv('velocity_history', memory=0)
    with pytest.raises(ValueError, match='empty'):
        DoubleGyreNavEnv(ranges={'omega': (2.0, 1.0)})
    with pytest.raises(TypeError, match="unknown ranges \\['omgea'\\]"):
        DoubleGyreNavEnv(ranges={'omgea': (2.0, 1.0)})
    with pytest.raises(TypeError, match='memroy'):
        gym.make(ENV_ID, memroy=5)
    with pytest.raises(ValueError, match='render_mode'):
        DoubleGyreNavEnv(render_mode='human')
    with pytest.raises(ValueError, match='outside the domain'):
        DoubleGyreNavEnv().reset(options={'start': (3.0, 0.5)})
    venv = DoubleGyreNavVectorEnv(4)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r'\(4, 2\)'):
        venv.step(np.zeros((3, 2)))


@pytest.mark.parametrize('kind', ['velocity_history', 'naive', 'vorticity_history'])
def test_vector_env_equals_single_envs_bit_for_bit(kind):
    n, steps = 5, 1700  # crosses two autoresets
    venv = DoubleGyreNavVectorEnv(n, kind, memory=6, with_params=True, preset='paper-literal')
    singles = [DoubleGyreNavEnv(kind, memory=6, with_params=True, preset='paper-literal')
               for _ in range(n)]
    vobs, _ = venv.reset(seed=11)
    sobs = np.stack([e.reset(seed=11 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(vobs, sobs)
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, n, 2))
    for k in range(steps):
        vobs, vr, vterm, vtrunc, vinfo = venv.step(actions[k])
        outs = [e.step(actions[k, i]) for i, e in enumerate(singles)]
        assert np.array_equal(vr, [o[1] for o in outs])
        assert np.array_equal(vtrunc, [o[3] for o in outs])
        assert np.array_equal(vinfo['hits'], [o[4]['hits'] for o in outs])
        if vtrunc.any():
            assert np.array_equal(vinfo['final_obs'], np.stack([o[0] for o in outs]))
            sobs = np.stack([e.reset()[0] for e in singles])
            assert np.array_equal(vobs, sobs)
        else:
            assert np.array_equal(vobs, np.stack([o[0] for o in outs]))


def test_make_vec_and_heldout_pinning():
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode='vector_entry_point',
                        observation='velocity')
    held = heldout_episodes(3)
    obs, info = venv.reset(seed=0, options={'episodes': held})
    np.testing.assert_array_equal(info['goal'], held.goal)
    np.testing.assert_allclose(obs[:, :2], held.start - held.goal, rtol=1e-6)


@pytest.mark.parametrize('preset, lo, hi', [('paper', 0.52, 0.70), ('paper-literal', 0.17, 0.35)])
def test_straight_success_rate_matches_independent_implementation(preset, lo, hi):
    # Independent implementation: 61% (paper) and 27% (paper-literal) on 500 episodes.
    env = DoubleGyreNavVectorEnv(500, 'velocity', preset=preset)
    ctl = make_controller('straight', env.spec_obs)
    obs, _ = env.reset(seed=2024)
    for _ in range(800):
        obs, r, term, trunc, info = env.step(ctl.act(obs))
    assert lo < info['is_success'].mean() < hi
