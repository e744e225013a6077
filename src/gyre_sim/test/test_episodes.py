import numpy as np
import pytest

from gyre_sim.episodes import PRESETS, Preset, draw_episode, get_preset, heldout_episodes


def test_draws_are_reproducible_and_in_range():
    for name, preset in PRESETS.items():
        a = [draw_episode(np.random.default_rng(7), preset) for _ in range(2)]
        for fa, fb in zip(*a):
            np.testing.assert_array_equal(fa, fb)
        rng = np.random.default_rng(0)
        eps = [draw_episode(rng, preset) for _ in range(2000)]
        start = np.concatenate([e.start for e in eps])
        A, e_, om = np.concatenate([e.params for e in eps]).T
        assert start[:, 0].min() >= 0.1 and start[:, 0].max() <= 1.9
        assert start[:, 1].min() >= 0.1 and start[:, 1].max() <= 0.9
        assert om.min() >= 0.5 and om.max() <= 2 * np.pi / 3
        if name == 'paper':
            assert np.all(A == 0.1) and e_.min() < 0.01 and e_.max() > 0.49
        else:
            assert np.all(e_ == 0.1) and A.min() < 0.01 and A.max() > 0.49


def test_pinning_does_not_shift_other_draws():
    p = get_preset('paper')
    free = draw_episode(np.random.default_rng(3), p)
    pinned = draw_episode(np.random.default_rng(3), p, {'start': (1.0, 0.5), 'A': 0.2})
    np.testing.assert_array_equal(pinned.start, [[1.0, 0.5]])
    assert pinned.params[0, 0] == 0.2  # A
    np.testing.assert_array_equal(pinned.goal, free.goal)
    np.testing.assert_array_equal(pinned.params[:, 1:], free.params[:, 1:])  # eps, omega


def test_heldout_sets_are_fixed_and_distinct_from_training():
    a = heldout_episodes(50)
    b = heldout_episodes(80)
    np.testing.assert_array_equal(a.goal, b.goal[:50])
    other = heldout_episodes(50, name='validation')
    assert not np.allclose(a.goal, other.goal)
    train = np.concatenate([draw_episode(np.random.default_rng(s), get_preset('paper')).goal
                            for s in range(2000)])
    # no training draw of seeds 0..1999 coincides with a held-out episode
    assert not np.any(np.all(np.isclose(train[:, None], a.goal[None]), axis=-1))


@pytest.mark.parametrize('ranges, match', [
    ({'A': (0.3, 0.1)}, 'empty'),
    ({'start_x': (0.1, 2.5)}, 'leaves the domain'),
    ({'goal_y': (-0.1, 0.5)}, 'leaves the domain'),
    ({'eps': (0.0, 0.9)}, 'eps must lie'),
    ({'A': (-1.0, 0.1)}, r'A must lie in \[0, 10\]'),
    ({'omega': (0.5, float('nan'))}, 'not finite'),
])
def test_bad_ranges_rejected(ranges, match):
    with pytest.raises(ValueError, match=match):
        get_preset('paper').with_ranges(**ranges)


def test_bad_pins_and_presets_rejected():
    p = get_preset('paper')
    with pytest.raises(ValueError, match='outside the domain'):
        draw_episode(np.random.default_rng(0), p, {'goal': (2.5, 0.5)})
    with pytest.raises(ValueError, match='unknown reset option'):
        draw_episode(np.random.default_rng(0), p, {'target': (1, 1)})
    with pytest.raises(ValueError, match="unknown preset 'papr'"):
        get_preset('papr')
    assert isinstance(get_preset(p), Preset)
