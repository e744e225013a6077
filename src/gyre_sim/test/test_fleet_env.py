"""Fleets in the vector env: one flow per fleet, the nearest fleet-mates as an observation
block, the separation term of the reward."""
from __future__ import annotations

import numpy as np
import pytest

from gyre_agent.observations import ObservationSpec, normalisation
from gyre_sim.env import DoubleGyreNavVectorEnv, Separation


def brute_neighbours(pos: np.ndarray, fleet: int, k: int) -> np.ndarray:
    out = []
    for i, p in enumerate(pos):
        mates = [j for j in range(len(pos)) if j // fleet == i // fleet and j != i]
        mates.sort(key=lambda j: (np.hypot(*(pos[j] - p)), j))
        out.append(np.concatenate([pos[j] - p for j in mates[:k]]))
    return np.array(out)


def test_neighbours_are_the_nearest_fleet_mates_nearest_first():
    spec = ObservationSpec('velocity', neighbours=2)
    assert spec.dim == 4 + 4 and spec.needs == {'velocity', 'neighbours'}
    assert spec.feature_names()[-4:] == ['n1_dx', 'n1_dy', 'n2_dx', 'n2_dy']
    loc, scale = normalisation(spec, 0.1)
    assert list(loc[-4:]) == [0.0] * 4 and list(scale[-4:]) == [1.0] * 4
    env = DoubleGyreNavVectorEnv(8, spec, fleet=4)
    obs, info = env.reset(seed=3)
    for step in range(5):
        pos = env.core.position
        np.testing.assert_allclose(obs[:, 4:], brute_neighbours(pos, 4, 2), rtol=1e-6,
                                   atol=1e-7)
        obs, *_ = env.step(np.full((8, 2), 0.1))
    # one flow per fleet: the fleet's first robot's draw; the two fleets draw apart
    p = env.core.episodes.params.reshape(2, 4, 3)
    assert (p == p[:, :1]).all() and not np.array_equal(p[0, 0], p[1, 0])
    assert env.single_observation_space.shape == (8,)


def test_the_separation_term_costs_only_closer_than_its_radius():
    env = DoubleGyreNavVectorEnv(2, 'naive', fleet=2, separation=Separation(0.2, 5.0))
    env.reset(seed=0, options={'start': np.array([[1.0, 0.5], [1.05, 0.5]])})
    _, reward, _, _, info = env.step(np.zeros((2, 2)))
    d = info['nearest_neighbour']
    assert d[0] == d[1] and d[0] < 0.2
    want = 5.0 * (1 - d[0] / 0.2) ** 2
    np.testing.assert_allclose(info['separation_cost'], [want, want], rtol=1e-12)
    far = DoubleGyreNavVectorEnv(2, 'naive', fleet=2, separation=Separation(0.2, 5.0))
    far.reset(seed=0, options={'start': np.array([[0.3, 0.5], [1.7, 0.5]])})
    assert (far.step(np.zeros((2, 2)))[4]['separation_cost'] == 0).all()
    plain = DoubleGyreNavVectorEnv(2, 'naive', fleet=2)
    plain.reset(seed=0, options={'start': np.array([[1.0, 0.5], [1.05, 0.5]])})
    _, r_plain, *_ = plain.step(np.zeros((2, 2)))
    np.testing.assert_allclose(reward, r_plain - want, rtol=1e-6)


@pytest.mark.parametrize('kw, match', [
    ({'fleet': 3}, 'divides the 4 episodes'),
    ({'fleet': 2, 'observation': ObservationSpec('naive', neighbours=2)},
     'need fleets of at least 3 robots'),
    ({'separation': 'close'}, None),
    ({'separation': Separation(0.1, 1.0)}, 'needs fleets'),
])
def test_bad_fleet_settings_are_refused_by_name(kw, match):
    kw = {'observation': 'naive', **kw}
    if match is None:
        with pytest.raises(TypeError, match=r"separation must be a Separation.*'close'"):
            DoubleGyreNavVectorEnv(4, **kw)
        return
    with pytest.raises(ValueError, match=match):
        DoubleGyreNavVectorEnv(4, **kw)
    with pytest.raises(ValueError, match='neighbours must be an integer in'):
        ObservationSpec('naive', neighbours=-1)
    with pytest.raises(ValueError, match=r'radius must be > 0 m'):
        Separation(0.0, 1.0)
