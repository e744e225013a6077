import numpy as np
import pytest
import torch

from gyre_agent.observations import ObservationSpec
from gyre_agent.policy import ActorMLP, CheckpointError, Policy


def make_policy(seed: int = 0) -> Policy:
    torch.manual_seed(seed)
    spec = ObservationSpec('velocity_history', 10)
    actor = ActorMLP(spec.dim)
    with torch.no_grad():
        actor.obs_loc.normal_()
        actor.obs_scale.uniform_(0.5, 2.0)
    return Policy(spec, actor, {}, (256, 256))


def torch_act(policy: Policy, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return policy.actor(torch.from_numpy(obs)).double().numpy()


def test_one_observation_in_numpy_matches_the_module():
    policy = make_policy()
    rng = np.random.default_rng(0)
    for _ in range(200):
        obs = rng.normal(0, 2, (1, policy.spec.dim)).astype(np.float32)
        u = policy.act(obs)
        assert u.shape == (1, 2) and u.dtype == np.float64
        np.testing.assert_allclose(u, torch_act(policy, obs), rtol=0, atol=1e-7)
    # a batch goes through torch and agrees row by row
    batch = rng.normal(0, 2, (64, policy.spec.dim)).astype(np.float32)
    rows = np.concatenate([policy.act(row[None]) for row in batch])
    np.testing.assert_allclose(policy.act(batch), rows, rtol=0, atol=1e-7)
    assert np.all(np.abs(policy.act(batch[:1] * 1e4)) <= 0.2)  # inside the saturation box


def test_numpy_path_sees_the_modules_weights_not_a_copy():
    policy = make_policy(1)
    obs = np.random.default_rng(1).normal(size=(1, policy.spec.dim)).astype(np.float32)
    before = policy.act(obs)
    with torch.no_grad():
        policy.actor.net[4].bias.add_(0.3)  # in place, as load_state_dict does
    after = policy.act(obs)
    assert not np.allclose(before, after)
    np.testing.assert_allclose(after, torch_act(policy, obs), rtol=0, atol=1e-7)


def test_policy_load_takes_a_shipped_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no velhist.pt here: the shipped one is found
    policy = Policy.load('velhist.pt')
    assert policy.spec.kind == 'velocity_history' and policy.spec.memory == 10
    with pytest.raises(CheckpointError, match='nope.pt.*no such file'):
        Policy.load('nope.pt')
