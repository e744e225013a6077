"""Statistics with the seed as the unit and the claim verdicts, on constructed inputs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gyre_trainer.experiments import stats


def bits(rate: float, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
    """n episodes with exactly round(rate n) successes (shuffled when rng is given)."""
    out = np.zeros(n, bool)
    out[:round(rate * n)] = True
    return rng.permutation(out) if rng is not None else out


@pytest.mark.parametrize('df, want', [(1, 12.706205), (2, 4.302653), (4, 2.776445),
                                      (10, 2.228139), (30, 2.042272), (1000, 1.962339)])
def test_t_quantile_matches_the_tables(df, want):
    assert stats.t_quantile(0.975, df) == pytest.approx(want, abs=2e-6)
    assert stats.t_quantile(0.025, df) == pytest.approx(-want, abs=2e-6)


def test_t_cdf_is_a_distribution():
    assert stats.t_cdf(0.0, 3) == pytest.approx(0.5)
    assert stats.t_cdf(-50, 3) < 1e-4 and stats.t_cdf(50, 3) > 1 - 1e-4
    xs = np.linspace(-5, 5, 41)
    assert np.all(np.diff([stats.t_cdf(x, 2.5) for x in xs]) > 0)


def test_wilson_interval():
    lo, hi = stats.wilson_interval(62, 100)
    assert lo == pytest.approx(0.5221, abs=1e-4) and hi == pytest.approx(0.7090, abs=1e-4)
    assert stats.wilson_interval(0, 10)[0] == 0.0 and stats.wilson_interval(10, 10)[1] == 1.0


def test_interval_over_seeds_is_wide_where_seeds_disagree():
    # the review's case: naive seeds 0.18 / 0.31 / 0.35 on the same 1000 episodes
    s = stats.seed_summary([1, 5, 10], [bits(0.18, 1000), bits(0.31, 1000), bits(0.35, 1000)])
    m = s['mean']
    assert m['mean'] == pytest.approx(0.28)
    # sd 0.0889 over 3 seeds, t(2) = 4.303: 0.28 +- 0.221
    assert m['lo'] == pytest.approx(0.0592, abs=1e-4) and m['hi'] == pytest.approx(0.5008,
                                                                                     abs=1e-4)
    lo, hi = s['pooled_wilson95']
    assert hi - lo < 0.04  # the pooled interval (secondary) hides the spread
    assert [p['seed'] for p in s['per_seed']] == [1, 5, 10]
    assert s['per_seed'][0]['wilson95'][0] < 0.18 < s['per_seed'][0]['wilson95'][1]


def test_one_seed_has_no_interval_and_resolves_nothing():
    s = stats.seed_summary([1], [bits(0.5, 100)])
    assert math.isnan(s['mean']['lo'])
    cmp = stats.compare([1], [bits(0.9, 100)], [1], [bits(0.1, 100)])
    assert stats.superiority(cmp['difference']) == stats.UNRESOLVED
    assert stats.equivalence(cmp['difference']) == stats.UNRESOLVED


def test_mcnemar_counts_the_discordant_episodes():
    a = np.array([1, 1, 1, 0, 0, 1, 0, 1], bool)
    b = np.array([1, 0, 0, 0, 1, 1, 0, 0], bool)
    r = stats.mcnemar(a, b)
    assert (r['only_a'], r['only_b']) == (3, 1)
    assert r['p'] == pytest.approx(2 * (1 + 4) / 16)  # exact binomial, two-sided
    assert stats.mcnemar(a, a)['p'] == 1.0
    big = stats.mcnemar(bits(0.8, 5000), bits(0.7, 5000))
    assert big['p'] < 1e-100 and big['z'] > 20
    # close agents on 5,000 episodes: thousands of discordant episodes on both sides
    rng = np.random.default_rng(3)
    close = stats.mcnemar(bits(0.60, 5000, rng), bits(0.59, 5000, rng))
    assert min(close['only_a'], close['only_b']) > 1000
    normal = math.erfc(abs(close['z']) / math.sqrt(2))  # two-sided normal p
    assert 0.0 < close['p'] <= 1.0 and close['p'] == pytest.approx(normal, abs=0.03)
    with pytest.raises(ValueError, match='same episodes'):
        stats.mcnemar(a, b[:4])


def test_compare_pairs_seeds_and_falls_back_to_welch():
    rng = np.random.default_rng(0)
    a = [bits(r, 1000, rng) for r in (0.70, 0.72, 0.71)]
    b = [bits(r, 1000, rng) for r in (0.50, 0.52, 0.49)]
    cmp = stats.compare([1, 5, 10], a, [1, 5, 10], b)
    d = cmp['difference']
    assert d['mean'] == pytest.approx(0.2067, abs=1e-3) and 'paired t' in d['method']
    assert d['lo'] > 0 and stats.superiority(d) == stats.CONFIRMED
    assert stats.superiority(stats.compare([1, 5, 10], b, [1, 5, 10], a)['difference']) == \
        stats.CONTRADICTED
    assert [p['seed'] for p in cmp['pairs']] == [1, 5, 10] and cmp['pairs'][0]['p'] < 1e-10
    welch = stats.compare([1, 5, 10], a, [2, 3, 4, 6], b + [bits(0.5, 1000)])['difference']
    assert 'welch' in welch['method'] and welch['lo'] > 0


def test_a_drop_from_028_to_007_is_never_judged_no_difference():
    # 'global parameters do not hurt naive': blind 0.28, with parameters 0.07
    blind = [bits(r, 1000) for r in (0.18, 0.31, 0.35)]
    params = [bits(r, 1000) for r in (0.06, 0.07, 0.08)]
    d = stats.compare([1, 5, 10], params, [1, 5, 10], blind)['difference']
    assert stats.equivalence(d) != stats.CONFIRMED
    # seeds that agree make the drop significant: the claim is then contradicted
    blind = [bits(r, 1000) for r in (0.27, 0.28, 0.29)]
    d = stats.compare([1, 5, 10], params, [1, 5, 10], blind)['difference']
    assert stats.equivalence(d) == stats.CONTRADICTED
    assert stats.superiority(d) == stats.CONTRADICTED  # and parameters clearly hurt


def test_equivalence_needs_the_whole_interval_inside_the_margin():
    est = stats.Estimate
    assert stats.equivalence(est(0.0, -0.03, 0.04, 3, 't')) == stats.CONFIRMED
    assert stats.equivalence(est(0.0, -0.06, 0.04, 3, 't')) == stats.UNRESOLVED  # overlapping
    assert stats.equivalence(est(0.1, 0.06, 0.14, 3, 't')) == stats.CONTRADICTED
    assert stats.equivalence(est(-0.1, -0.14, -0.06, 3, 't')) == stats.CONTRADICTED
    assert stats.equivalence(est(0.0, -0.2, 0.2, 3, 't')) == stats.UNRESOLVED  # ignorance
    assert stats.equivalence(est(0.0, -0.08, 0.08, 3, 't'), margin=0.1) == stats.CONFIRMED


def test_superiority_of_a_cost_is_lower_is_better():
    est = stats.Estimate(-20.0, -30.0, -10.0, 3, 't')  # A's control cost minus B's
    assert stats.superiority(est, higher_is_better=False) == stats.CONFIRMED
    assert stats.superiority(est) == stats.CONTRADICTED


def test_difference_of_means_and_episodes_to_reach():
    d = stats.difference_of_means([1, 5, 10], [400, 600, 800], [1, 5, 10], [1400, 1600, 1700])
    assert d.mean == pytest.approx(-966.67, abs=0.01) and d.hi < 0
    evals = [{'train_episodes': e, 'success_rate': r}
             for e, r in ((200, 0.1), (400, 0.55), (600, 0.45), (800, 0.72))]
    assert stats.episodes_to_reach(evals, 0.5) == 400
    assert stats.episodes_to_reach(evals, 0.7) == 800
    assert stats.episodes_to_reach(evals, 0.9) is None


def test_episodes_difference_bounds_a_censored_side_and_gives_no_interval():
    seeds, budget = [1, 5, 10], [8000, 8000, 8000]
    full = stats.episodes_difference(seeds, [400, 600, 800], budget,
                                     seeds, [1400, 1600, 1700], budget)
    assert full['mean'] == pytest.approx(-966.67, abs=0.01) and full['hi'] < 0
    # B's seeds 1 and 10 never reached it in 8,000 episodes: A - B is at most the bound
    d = stats.episodes_difference(seeds, [400, 600, 800], budget,
                                  seeds, [None, 1600, None], budget)
    assert d['censored'] and d['bound'] == 'at most' and 'lo' not in d
    assert d['mean'] == pytest.approx(600 - (8000 + 1600 + 8000) / 3)
    assert d['never_reached_a'] == [] and d['never_reached_b'] == [1, 10]
    a = stats.episodes_difference(seeds, [None, 600, 800], budget, seeds, [400, 500, 600],
                                  budget)
    assert a['bound'] == 'at least' and a['mean'] > 0
    both = stats.episodes_difference(seeds, [None, 600, 800], budget, seeds, [400, None, 600],
                                     budget)
    assert both['censored'] and both['bound'] is None and both['mean'] is None
