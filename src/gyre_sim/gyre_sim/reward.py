"""The paper's per-step reward (docs/design.md, Physics); one implementation for env and datasets.

r_k = -|x_{k+1} - g|^2 - alpha |a_k|^2 + [|x_{k+1} - g| < delta]
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gyre_agent.contract.constants import SUCCESS_HITS

ALPHA = 10.0
"""Weight of the control cost."""
DELTA = 0.055
"""Radius of the target circle (m): steps that end inside it earn the bonus."""


class RewardTerms(NamedTuple):
    reward: np.ndarray
    distance_cost: np.ndarray
    control_cost: np.ndarray
    bonus: np.ndarray


def reward_terms(next_position: np.ndarray, goal: np.ndarray, action: np.ndarray,
                 alpha: float = ALPHA, delta: float = DELTA) -> RewardTerms:
    """Reward of the step that applied `action` (saturated, m/s) and reached `next_position`.

    Arrays are (N, 2); the results (N,) float64. bonus is 1.0 on a hit, else 0.0.
    """
    dx = next_position[..., 0] - goal[..., 0]
    dy = next_position[..., 1] - goal[..., 1]
    dist2 = dx * dx + dy * dy
    control = alpha * (action[..., 0] * action[..., 0] + action[..., 1] * action[..., 1])
    bonus = (dist2 < delta * delta).astype(np.float64)
    return RewardTerms(bonus - dist2 - control, dist2, control, bonus)


def is_success(hits) -> np.ndarray:
    """An episode succeeds when more than SUCCESS_HITS (100) of its steps earned the bonus."""
    return np.asarray(hits) > SUCCESS_HITS
