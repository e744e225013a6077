"""Statistics of training results with the seed as the unit, and verdicts on claims.

A trained agent is one draw of a random training process; the held-out episodes measure that
draw. So an agent kind's success is the mean over its seeds, with a Student-t interval over
the seeds (n - 1 degrees of freedom; 3 seeds give t = 4.30, wide, and honestly so); each
seed's own value has a Wilson interval over its episodes, and the pooled per-episode interval
of all seeds together is only a secondary figure (it ignores the seed-to-seed spread).

Two kinds compared on the same held-out episodes: per seed pair (seed s of A against seed s
of B) the exact McNemar test on the episodes where exactly one of them succeeded, and the
difference of the seed means with a paired t interval over the seed pairs (pairs share the
seed, hence the training episode draws; the interval is valid whether or not that correlates
them). Seed sets that differ fall back to Welch's interval.

Claims: "A beats B" is confirmed only when the interval of A - B excludes 0 on A's side,
contradicted when it excludes 0 on the other side, else not resolved. "X makes no difference"
(the paper's "does not help" / "comparable") is an equivalence claim: confirmed only when the
whole interval lies inside +-margin, contradicted when it lies wholly outside, else not
resolved. Overlapping intervals never confirm anything.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

EQUIVALENCE_MARGIN = 0.05
"""Success-rate difference inside which two agents count as equivalent."""
LEVEL = 0.95
MIN_SEEDS = 3
"""Seed pairs a study's difference needs before it is judged (the grid's three seeds; a t
interval over two has one degree of freedom and, with validation rates on a 0.005 grid, often
no width)."""

CONFIRMED, CONTRADICTED, UNRESOLVED = 'confirmed', 'contradicted', 'not resolved'


# ----------------------------------------------------------------------------- distributions
def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 400):
        m2 = 2 * m
        for aa in (m * (b - m) * x / ((qam + m2) * (a + m2)),
                   -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + aa * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + aa / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """Regularized incomplete beta function I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    ln = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x)
          + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(ln) * _betacf(a, b, x) / a
    return 1.0 - math.exp(ln) * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """CDF of Student's t distribution with df degrees of freedom."""
    tail = 0.5 * betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


def t_quantile(p: float, df: float) -> float:
    """Quantile of Student's t (bisection on t_cdf; exact to ~1e-12)."""
    if not 0.0 < p < 1.0 or df <= 0:
        raise ValueError(f't_quantile needs 0 < p < 1 and df > 0, got p={p}, df={df}')
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends (no 1e-18)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


# ----------------------------------------------------------------------------- intervals
@dataclasses.dataclass(frozen=True)
class Estimate:
    """A mean with its 95% interval and how the interval was made."""

    mean: float
    lo: float
    hi: float
    n: int
    method: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def text(self, digits: int = 3) -> str:
        if not math.isfinite(self.lo):
            return f'{self.mean:.{digits}f} (n = {self.n}, no interval)'
        return f'{self.mean:.{digits}f} [{self.lo:.{digits}f}, {self.hi:.{digits}f}]'


def t_interval(values: Sequence[float], level: float = LEVEL) -> Estimate:
    """Mean of values with a Student-t interval (n - 1 df); no interval for n < 2."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        raise ValueError('t_interval of no values')
    mean = float(v.mean())
    if v.size < 2:
        return Estimate(mean, math.nan, math.nan, 1, 't over seeds')
    half = t_quantile(0.5 + level / 2, v.size - 1) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return Estimate(mean, mean - half, mean + half, int(v.size), f't over {v.size} seeds')


def welch_interval(a: Sequence[float], b: Sequence[float], level: float = LEVEL) -> Estimate:
    """mean(a) - mean(b) with Welch's interval (unequal variances, Satterthwaite df)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    diff = float(a.mean() - b.mean())
    if a.size < 2 or b.size < 2:
        return Estimate(diff, math.nan, math.nan, int(min(a.size, b.size)), 'welch')
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0.0:
        return Estimate(diff, diff, diff, int(min(a.size, b.size)), 'welch')
    df = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    half = t_quantile(0.5 + level / 2, df) * se
    return Estimate(diff, diff - half, diff + half, int(min(a.size, b.size)),
                    f'welch over {a.size} and {b.size} seeds')


def mcnemar(success_a: np.ndarray, success_b: np.ndarray) -> dict:
    """Exact McNemar test of two policies' successes on the same episodes: b = episodes only
    A succeeded in, c = only B; two-sided p of b against Binomial(b + c, 1/2); z the normal
    statistic (b - c) / sqrt(b + c) for reference."""
    a, b_ = np.asarray(success_a, bool), np.asarray(success_b, bool)
    if a.shape != b_.shape:
        raise ValueError(f'McNemar needs the same episodes, got {a.shape} and {b_.shape}')
    b = int(np.sum(a & ~b_))
    c = int(np.sum(~a & b_))
    n = b + c
    if n == 0:
        p = 1.0
    else:
        k = min(b, c)
        tail = sum(math.comb(n, i) for i in range(k + 1))
        # int / int: exact big-integer division rounded once (a float operand overflows
        # past about 1,000 discordant episodes)
        p = min(1.0, (2 * tail) / 2 ** n)
    z = (b - c) / math.sqrt(n) if n else 0.0
    return {'only_a': b, 'only_b': c, 'episodes': int(a.size),
            'difference': (b - c) / a.size if a.size else 0.0, 'p': p, 'z': z}


# ----------------------------------------------------------------------------- agents
def seed_summary(seeds: Sequence[int], successes: Sequence[np.ndarray]) -> dict:
    """Held-out success of one agent kind over its seeds: mean with a t interval over seeds,
    each seed with its Wilson interval, and the pooled per-episode Wilson interval
    (secondary: it treats all seeds' episodes as one sample)."""
    rates, per_seed = [], []
    for s, succ in zip(seeds, successes):
        succ = np.asarray(succ, bool)
        k, n = int(succ.sum()), int(succ.size)
        rates.append(k / n)
        per_seed.append({'seed': int(s), 'success': k / n, 'episodes': n,
                         'wilson95': list(wilson_interval(k, n))})
    k = sum(int(np.sum(s)) for s in successes)
    n = sum(int(np.size(s)) for s in successes)
    return {'mean': t_interval(rates).to_dict(), 'per_seed': per_seed,
            'pooled_wilson95': list(wilson_interval(k, n))}


def compare(seeds_a: Sequence[int], successes_a: Sequence[np.ndarray], seeds_b: Sequence[int],
            successes_b: Sequence[np.ndarray]) -> dict:
    """A against B on the same held-out episodes: per seed pair McNemar, and the difference
    of the seed means (paired t over seed pairs when both have the same seeds, else
    Welch)."""
    rate = (lambda s: float(np.mean(np.asarray(s, bool))))
    ra = {int(s): x for s, x in zip(seeds_a, successes_a)}
    rb = {int(s): x for s, x in zip(seeds_b, successes_b)}
    pairs = [{'seed': s, 'a': rate(ra[s]), 'b': rate(rb[s]), **mcnemar(ra[s], rb[s])}
             for s in sorted(set(ra) & set(rb))]
    if sorted(ra) == sorted(rb):
        diff = t_interval([p['a'] - p['b'] for p in pairs])
        diff = dataclasses.replace(diff, method=f'paired t over {diff.n} seed pairs')
    else:
        diff = welch_interval([rate(x) for x in successes_a], [rate(x) for x in successes_b])
    return {'difference': diff.to_dict(), 'pairs': pairs}


def difference_of_means(seeds_a: Sequence[int], values_a: Sequence[float],
                        seeds_b: Sequence[int], values_b: Sequence[float]) -> Estimate:
    """mean(A) - mean(B) of a per-seed quantity (a cost, episodes to a threshold): paired t
    over the common seeds when the seed sets are equal, else Welch."""
    if sorted(seeds_a) == sorted(seeds_b):
        b = dict(zip(seeds_b, values_b))
        est = t_interval([v - b[s] for s, v in zip(seeds_a, values_a)])
        return dataclasses.replace(est, method=f'paired t over {est.n} seed pairs')
    return welch_interval(values_a, values_b)


def episodes_difference(seeds_a: Sequence[int], reach_a: Sequence[int | None],
                        trained_a: Sequence[int], seeds_b: Sequence[int],
                        reach_b: Sequence[int | None], trained_b: Sequence[int]) -> dict:
    """Episodes to a validation level, mean(A) - mean(B), where a seed that never reached the
    level (None) is censored: it would have needed more than the episodes it trained.

    Nothing censored: difference_of_means, an interval that a verdict can rest on. Censored
    on one side only, the seeds' training budgets in place of their unknown counts bound the
    difference of the means on one side (B censored: A - B is at most that figure; A
    censored: at least); the bound is reported (`censored`, `bound`, `mean`, who never
    reached it) with no interval, so it judges nothing. Censored on both sides: no bound."""
    never_a = [s for s, r in zip(seeds_a, reach_a) if r is None]
    never_b = [s for s, r in zip(seeds_b, reach_b) if r is None]
    if not never_a and not never_b:
        return difference_of_means(seeds_a, reach_a, seeds_b, reach_b).to_dict()
    out: dict = {'censored': True, 'never_reached_a': never_a, 'never_reached_b': never_b,
                 'budget_a': max((n for r, n in zip(reach_a, trained_a) if r is None),
                                 default=None),
                 'budget_b': max((n for r, n in zip(reach_b, trained_b) if r is None),
                                 default=None),
                 'bound': None, 'mean': None}
    if never_a and never_b:
        return out
    at_least_a = [n if r is None else r for r, n in zip(reach_a, trained_a)]
    at_least_b = [n if r is None else r for r, n in zip(reach_b, trained_b)]
    out['mean'] = float(np.mean(at_least_a) - np.mean(at_least_b))
    out['bound'] = 'at most' if never_b else 'at least'
    return out


# ----------------------------------------------------------------------------- verdicts
def superiority(diff: Estimate | dict, higher_is_better: bool = True) -> str:
    """Verdict on "A beats B" from the interval of A - B."""
    lo, hi = _bounds(diff)
    if not higher_is_better:
        lo, hi = -hi, -lo
    if lo > 0:
        return CONFIRMED
    if hi < 0:
        return CONTRADICTED
    return UNRESOLVED


def equivalence(diff: Estimate | dict, margin: float = EQUIVALENCE_MARGIN) -> str:
    """Verdict on "A and B do not differ (by more than margin)" from the interval of A - B:
    confirmed only when the whole interval lies inside +-margin."""
    lo, hi = _bounds(diff)
    if -margin <= lo and hi <= margin:
        return CONFIRMED
    if lo > margin or hi < -margin:
        return CONTRADICTED
    return UNRESOLVED


def _bounds(diff: Estimate | dict) -> tuple[float, float]:
    d = diff.to_dict() if isinstance(diff, Estimate) else diff
    lo, hi = float(d['lo']), float(d['hi'])
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -math.inf, math.inf  # one seed: no interval, nothing can be resolved
    return lo, hi


def episodes_to_reach(evals: Sequence[dict], threshold: float) -> int | None:
    """First training-episode count at which validation success reached threshold, or None
    if it never did (evals: evals.jsonl records with train_episodes and success_rate)."""
    for e in sorted(evals, key=lambda e: e['train_episodes']):
        if e['success_rate'] >= threshold:
            return int(e['train_episodes'])
    return None
