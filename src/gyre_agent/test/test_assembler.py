"""ReadingAssembler: steps come out whole, in stamp order, whatever order the topics arrive in."""
from __future__ import annotations

import numpy as np

from gyre_agent.contract.assembler import ReadingAssembler
from gyre_agent.contract.episode import EpisodeInfo


def _episode(index: int, start_ns: int, A: float) -> EpisodeInfo:
    return EpisodeInfo(index=index, start_ns=start_ns, dt_ns=100_000_000, horizon=3,
                       start=(0.3, 0.4), goal=(1.5, 0.5),
                       params=(('A', A), ('eps', 0.2), ('omega', 1.0)),
                       preset='paper', seed=index)


def test_next_episodes_params_before_the_last_readings_of_this_one():
    """A recorder taking topics in batches (or DDS) can deliver episode 1's flow/params and
    episode message before episode 0's last odom: episode 0 still completes."""
    asm = ReadingAssembler(frozenset({'params', 'velocity'}))
    e0, e1 = _episode(0, 0, 0.1), _episode(1, 400_000_000, 0.15)
    for e in (e0, e1):
        asm.on_episode(e)
        asm.on_goal(e.start_ns, np.array(e.goal))
    asm.on_params(e0.params)
    asm.on_params(e1.params[::-1])  # before any reading of episode 0; names in any order
    steps = []
    for ns in range(0, 800_000_000, 100_000_000):
        asm.on_sensor('velocity', ns, np.zeros(2))
        asm.on_odom(ns, np.array([ns * 1e-9, 0.5]))
        steps += asm.pop_ready()
    assert [(s.episode.index, s.k) for s in steps] == [(0, k) for k in range(4)] + \
        [(1, k) for k in range(4)]
    assert [float(s.readings.params['A'][0]) for s in steps] == [0.1] * 4 + [0.15] * 4


def _first_odom(needs: set[str]) -> tuple[ReadingAssembler, EpisodeInfo]:
    """An assembler of `needs` that has episode 0, its goal and the odom of its step 0."""
    asm = ReadingAssembler(frozenset(needs))
    e0 = _episode(0, 0, 0.1)
    asm.on_episode(e0)
    asm.on_goal(0, np.array(e0.goal))
    asm.on_odom(0, np.array([0.3, 0.4]))
    return asm, e0


def test_a_step_waits_for_its_episodes_params():
    asm, e0 = _first_odom({'params'})
    assert asm.pop_ready() == []
    asm.on_params((('A', 0.2),) + e0.params[1:])  # another episode's
    assert asm.pop_ready() == []
    asm.on_params(e0.params)
    assert [s.k for s in asm.pop_ready()] == [0]


def test_a_step_waits_for_its_neighbours_and_carries_them():
    asm, _ = _first_odom({'neighbours'})
    assert asm.pop_ready() == []
    asm.on_sensor('neighbours', 0, np.array([0.1, -0.2, 0.5, 0.0]))
    (step,) = asm.pop_ready()
    assert step.readings.neighbours.tolist() == [[0.1, -0.2, 0.5, 0.0]]
    plain, _ = _first_odom(set())  # without the need: none awaited, none carried
    (step,) = plain.pop_ready()
    assert step.readings.neighbours is None


def test_odom_runs_releases_what_pop_ready_releases():
    """The batch form for a viewer: same steps, same order; a stamp past the newest known
    episode waits for that episode's message, and a later stamp never overtakes it."""
    import pytest
    e0, e1 = _episode(0, 0, 0.1), _episode(1, 400_000_000, 0.15)
    stamps = np.arange(0, 800_000_000, 100_000_000, dtype=np.int64)
    batch, single = ReadingAssembler(frozenset()), ReadingAssembler(frozenset())
    for asm in (batch, single):
        asm.on_episode(e0)
        asm.on_goal(0, np.array(e0.goal))
    ready, runs = batch.odom_runs(stamps)
    assert ready == 4 and [(i.index, s, k.tolist()) for i, s, k in runs] == \
        [(0, slice(0, 4), [0, 1, 2, 3])]
    for ns in stamps:
        single.on_odom(int(ns), np.zeros(2))
    assert [(s.episode.index, s.k) for s in single.pop_ready()] == [(0, k) for k in range(4)]
    for asm in (batch, single):  # episode 1 announced: the rest comes out
        asm.on_episode(e1)
        asm.on_goal(e1.start_ns, np.array(e1.goal))
    ready, runs = batch.odom_runs(stamps[4:])
    assert ready == 4 and [(i.index, k.tolist()) for i, _, k in runs] == [(1, [0, 1, 2, 3])]
    assert [(s.episode.index, s.k) for s in single.pop_ready()] == [(1, k) for k in range(4)]
    assert batch.odom_runs(stamps[:0]) == (0, [])
    with pytest.raises(ValueError, match='needs odom alone'):
        ReadingAssembler(frozenset({'velocity'})).odom_runs(stamps)
