import numpy as np
import pytest

from gyre_agent.contract.readings import Readings
from gyre_agent.observations import (KINDS, ObservationBuilder, ObservationSpec,
                                    episode_observations)


def readings(n, k, rng=None):
    """Deterministic fake readings whose flow values encode the step k."""
    rng = rng or np.random.default_rng(k)
    return Readings(t=np.full(n, 0.1 * k), position=rng.uniform(0, 1, (n, 2)),
                    goal=rng.uniform(0, 1, (n, 2)),
                    sensors={'velocity': np.stack([np.full(n, 100.0 + k),
                                                   np.full(n, 200.0 + k)], 1),
                             'vorticity': np.full((n, 1), 300.0 + k)},
                    params={'A': np.full(n, 0.3), 'eps': np.full(n, 0.25),
                            'omega': np.full(n, 1.5)})


EXPECTED_DIM = {'naive': lambda m: 3, 'velocity': lambda m: 4, 'vorticity': lambda m: 3,
                'velocity_history': lambda m: 2 * m + 2, 'vorticity_history': lambda m: m + 2}


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('memory', [1, 5, 10, 15])
@pytest.mark.parametrize('with_params', [False, True])
@pytest.mark.parametrize('varied', ['eps', 'A'])
def test_layout_and_padding(kind, memory, with_params, varied):
    spec = ObservationSpec(kind, memory, with_params, (varied, 'omega'))
    m = memory if kind.endswith('history') else 1
    assert spec.dim == EXPECTED_DIM[kind](m) + (2 if with_params else 0)
    assert len(spec.feature_names()) == spec.dim
    n = 3
    b = ObservationBuilder(spec, n)
    r0 = readings(n, 0)
    obs = b.reset(r0)
    for k in range(0, 20):
        r = r0 if k == 0 else readings(n, k)
        if k:
            obs = b.push(r)
        assert obs.shape == (n, spec.dim)
        d = r.position - r.goal
        col = 0
        if kind == 'naive':
            np.testing.assert_array_equal(obs[:, 0], r.t)
            col = 1
        np.testing.assert_array_equal(obs[:, col:col + 2], d)
        col += 2
        lags = [max(k - j, 0) for j in range(m)]  # padded with the first reading
        if kind in ('velocity', 'velocity_history'):
            want = np.array([[100.0 + lag, 200.0 + lag] for lag in lags]).reshape(-1)
            np.testing.assert_array_equal(obs[:, col:col + 2 * m], np.tile(want, (n, 1)))
            col += 2 * m
        elif kind in ('vorticity', 'vorticity_history'):
            want = np.array([300.0 + lag for lag in lags])
            np.testing.assert_array_equal(obs[:, col:col + m], np.tile(want, (n, 1)))
            col += m
        if with_params:
            np.testing.assert_array_equal(obs[:, col], 0.3 if varied == 'A' else 0.25)
            np.testing.assert_array_equal(obs[:, col + 1], 1.5)
            col += 2
        assert col == spec.dim


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('memory', [1, 10, 15])
@pytest.mark.parametrize('with_params', [False, True])
def test_episode_observations_equal_the_incremental_builder(kind, memory, with_params):
    """The bag builder's one-pass observations are the env's, bit for bit."""
    spec = ObservationSpec(kind, memory, with_params, ('A', 'omega'))
    rng = np.random.default_rng(3)
    steps = [Readings(t=np.array([0.1 * k]), position=rng.normal(size=(1, 2)),
                      goal=np.array([[0.5, 0.25]]),
                      sensors={'velocity': rng.normal(size=(1, 2)),
                               'vorticity': rng.normal(size=(1, 1))},
                      params={'A': np.array([0.3]), 'eps': np.array([0.2]),
                              'omega': np.array([1.1])})
             for k in range(25)]
    b = ObservationBuilder(spec, 1)
    want = np.concatenate([b.reset(r) if k == 0 else b.push(r) for k, r in enumerate(steps)])
    got = episode_observations(spec, Readings.stack(steps))
    np.testing.assert_array_equal(got, want)


def test_partial_reset_pads_only_masked_robots():
    spec = ObservationSpec('vorticity_history', 3)
    b = ObservationBuilder(spec, 2)
    b.reset(readings(2, 0))
    b.push(readings(2, 1))
    obs = b.reset(readings(2, 7), mask=np.array([False, True]))
    np.testing.assert_array_equal(obs[0, 2:], [301.0, 300.0, 300.0])  # robot 0 keeps memory
    np.testing.assert_array_equal(obs[1, 2:], [307.0, 307.0, 307.0])


def test_spec_validation():
    with pytest.raises(ValueError, match="unknown observation kind 'sonar'"):
        ObservationSpec('sonar')
    with pytest.raises(ValueError, match=r'M must be in \[1, 800\].*got 0'):
        ObservationSpec('velocity_history', 0)
    with pytest.raises(ValueError, match='integer'):
        ObservationSpec('velocity_history', 2.5)
    assert ObservationSpec('velocity', 7) == ObservationSpec('velocity', 1)
    spec = ObservationSpec('vorticity_history', 5, True, ('A', 'omega'))
    assert ObservationSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(RuntimeError):
        ObservationBuilder(spec, 1).push(readings(1, 0))
