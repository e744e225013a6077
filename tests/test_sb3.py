"""Stable-Baselines3 on the gyre env, and its models in gyre: make_vec_env and gym.make_vec
work, SB3's TD3 learns on the env unchanged, `gyre import sb3` turns its TD3 and SAC actors
into gyre checkpoints (never unpickling) that act exactly as SB3 predicts, and gyre eval
runs them."""
from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch

import gyre_sim  # noqa: F401 - registers the env
from gyre_agent.policy import Policy

pytestmark = pytest.mark.slow

ENV_ID = 'gyre_sim/DoubleGyreNav-v0'


def gyre(*args):
    return subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def test_make_vec_env_and_gym_make_vec():
    from stable_baselines3.common.env_util import make_vec_env
    venv = make_vec_env(ENV_ID, n_envs=2, env_kwargs={'observation': 'velocity'})
    obs = venv.reset()
    assert obs.shape == (2, 4)
    obs, reward, done, info = venv.step(np.zeros((2, 2), np.float32))
    assert reward.shape == (2,) and not done.any()
    v = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode='vector_entry_point')
    assert v.reset(seed=0)[0].shape == (3, 22)
    s = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode='sync', observation='naive')
    assert s.reset(seed=0)[0].shape == (2, 3)


@pytest.mark.parametrize('algo', ['TD3', 'SAC'])
def test_an_sb3_model_imports_and_acts_as_sb3_predicts(tmp_path, algo):
    import stable_baselines3 as sb3
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import Logger
    torch.manual_seed(0)
    venv = make_vec_env(ENV_ID, n_envs=2, env_kwargs={'observation': 'velocity_history',
                                                       'memory': 4, 'normalize': True})
    model = getattr(sb3, algo)('MlpPolicy', venv, learning_starts=100, seed=0,
                               policy_kwargs={'net_arch': [32, 32]}, train_freq=1,
                               batch_size=64)
    model.set_logger(Logger(folder=None, output_formats=[]))  # no SB3 folder in /tmp
    model.learn(400)  # a few hundred steps: SB3 learns on the env unchanged
    zip_path = tmp_path / f'{algo}.zip'
    model.save(zip_path)
    out = tmp_path / f'{algo}.pt'
    r = gyre('import', 'sb3', zip_path, '--observation', 'velocity_history', '--memory', 4,
             '--normalized', '--out', out)
    assert r.returncode == 0, r.stderr
    policy = Policy.load(out)
    assert policy.metadata['source']['algo'] == algo.lower()
    env = gym.make(ENV_ID, observation='velocity_history', memory=4)
    norm = gym.make(ENV_ID, observation='velocity_history', memory=4, normalize=True)
    raw, _ = env.reset(seed=5)
    scaled, _ = norm.reset(seed=5)
    for _ in range(30):
        want, _ = model.predict(scaled, deterministic=True)
        got, state = policy.predict(raw, deterministic=True)
        assert state is None and got.shape == (2,)
        np.testing.assert_allclose(got, want, atol=1e-5)
        raw, *_ = env.step(got)
        scaled, *_ = norm.step(got)
    r = gyre('eval', '--ckpt', out, '--episodes', 20, '--no-progress')
    assert r.returncode == 0, r.stderr
    assert f'{algo}.pt' in r.stdout


def test_bad_sb3_inputs_are_named(tmp_path):
    junk = tmp_path / 'junk.zip'
    junk.write_bytes(b'not a zip')
    r = gyre('import', 'sb3', junk, '--out', tmp_path / 'x.pt')
    assert r.returncode == 2 and 'junk.zip' in r.stderr and 'cannot be read' in r.stderr
    import stable_baselines3 as sb3
    from stable_baselines3.common.env_util import make_vec_env
    model = sb3.TD3('MlpPolicy', make_vec_env(ENV_ID, env_kwargs={'observation': 'velocity'}),
                    policy_kwargs={'net_arch': [8]})
    model.save(tmp_path / 'v.zip')
    r = gyre('import', 'sb3', tmp_path / 'v.zip', '--observation', 'naive', '--out',
             tmp_path / 'x.pt')
    assert r.returncode == 2 and 'observations of shape [4.0]' in r.stderr
    assert not (tmp_path / 'x.pt').exists()
