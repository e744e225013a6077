"""Assemble per-stamp readings from the topic streams of the contract (pure; no rclpy).

Messages of one step arrive on several topics in any order. The assembler keeps them by
stamp and releases a step once everything the observation spec needs is there: odom, the
sensors it reads, the goal of the episode, (with_params) flow/params matching the episode,
and (neighbours) the neighbours message. Sensors it does not read are zero in the released
readings. Steps come out in stamp order with their episode and step index, so the policy
node and the bag dataset builder treat episode boundaries the same way.

Every store is bounded whatever stamps arrive: at most `keep` readings per stream (beyond
it the stamps farthest past the newest episode go first, a forged future stamp before a
real one), the 4 episodes and 8 goals and flow parameters received last; what is let go is
counted (`dropped`: can never complete; `evicted`: over the bound). An episode that starts
before the last one does is a new run (a restarted simulator counts from 0 again): what is
kept of the old run is let go.
"""
from __future__ import annotations

import functools
import heapq
from typing import NamedTuple

import numpy as np

from gyre_agent.contract.episode import EpisodeInfo, params_key
from gyre_agent.contract.readings import Readings
from gyre_agent.contract.sensors import SENSORS

NEIGHBOURS = 'neighbours'
"""The need of an observation with neighbours (the neighbours topic, per stamp like a
sensor's)."""


@functools.lru_cache(maxsize=16)
def _no_reading(channels: int) -> np.ndarray:
    """The (1, channels) zeros of a sensor the assembler does not read (shared by every
    step, so read-only)."""
    zeros = np.zeros((1, channels))
    zeros.flags.writeable = False
    return zeros


class Step(NamedTuple):
    stamp_ns: int
    episode: EpisodeInfo
    k: int
    readings: Readings


class ReadingAssembler:
    """needs: the sensors (and 'params', 'neighbours') to wait for (ObservationSpec.needs, or
    a union of them)."""

    def __init__(self, needs: frozenset[str], keep: int = 4096) -> None:
        unknown = set(needs) - set(SENSORS) - {'params', NEIGHBOURS}
        if unknown:
            raise ValueError(f'the assembler knows no sensor {sorted(unknown)}; the sensor '
                             f'table has {sorted(SENSORS)}')
        self.needs = frozenset(needs)
        self.keep = keep
        self.episodes: dict[int, EpisodeInfo] = {}  # start_ns -> info, in order of arrival
        self.goals: dict[int, np.ndarray] = {}  # start_ns -> goal, in order of arrival
        # flow/params values received, newest last (a few: the next episode's can arrive
        # before the last readings of the current one)
        self.params: dict[tuple[float, float, float], None] = {}
        self.odom: dict[int, np.ndarray] = {}
        self._odom_heap: list[int] = []  # the odom stamps, smallest first (lazily pruned)
        self.sensed: dict[str, dict[int, np.ndarray]] = {
            name: {} for name in sorted(self.needs - {'params'})}
        self.newest: dict[str, int] = {name: -1 for name in self.sensed}
        self.dropped = 0
        """Stamps given up because they can never complete (see pop_ready)."""
        self.evicted = 0
        """Readings let go because a store was full (a flood of stamps that never complete)."""
        self.runs = 1
        """Runs seen: an episode starting before the last one began a new run."""

    # ---------------------------------------------------------------- inputs
    def on_episode(self, info: EpisodeInfo) -> bool:
        """A new episode message; True when it begins a new run (it starts before the episode
        received last: a restarted simulator), whose stores then start empty."""
        last = next(reversed(self.episodes.values()), None)
        new_run = last is not None and info.start_ns < last.start_ns
        if new_run:
            self.runs += 1
            self.dropped += len(self.odom)
            self.odom.clear()
            self._odom_heap.clear()
            for store in self.sensed.values():
                store.clear()
            self.newest = dict.fromkeys(self.newest, -1)
            self.episodes.clear()
            self.goals = {k: v for k, v in self.goals.items() if k == info.start_ns}
        self.episodes.pop(info.start_ns, None)
        self.episodes[info.start_ns] = info
        while len(self.episodes) > 4:
            del self.episodes[next(iter(self.episodes))]
        return new_run

    def on_goal(self, stamp_ns: int, goal: np.ndarray) -> None:
        self.goals.pop(stamp_ns, None)
        self.goals[stamp_ns] = goal
        while len(self.goals) > 8:
            del self.goals[next(iter(self.goals))]

    def on_params(self, params: tuple[tuple[str, float], ...]) -> None:
        """A flow/params vector as (name, value) pairs (codec.flow_params), in any order."""
        key = params_key(params)
        self.params.pop(key, None)
        self.params[key] = None
        while len(self.params) > 8:
            del self.params[next(iter(self.params))]

    def on_odom(self, stamp_ns: int, position: np.ndarray) -> None:
        if stamp_ns not in self.odom:
            heapq.heappush(self._odom_heap, stamp_ns)
        self.odom[stamp_ns] = position
        if len(self.odom) > self.keep:
            self._evict(self.odom)

    def on_sensor(self, name: str, stamp_ns: int, value: np.ndarray) -> None:
        """A reading (channels,) of sensor `name`, or the neighbours' offsets (2k,) under
        NEIGHBOURS; ignored when not needed."""
        store = self.sensed.get(name)
        if store is not None:
            store[stamp_ns] = np.atleast_1d(np.asarray(value, dtype=np.float64))
            self.newest[name] = max(self.newest[name], stamp_ns)
            if len(store) > self.keep:
                self._evict(store)

    def _evict(self, store: dict[int, np.ndarray]) -> None:
        """Bring a full store down to half its bound: the stamps beyond the newest episode's
        end first (farthest first: they wait for an episode that may never come), then the
        oldest. Sorting is amortised over keep / 2 arrivals."""
        end = max((i.end_ns for i in self.episodes.values()), default=-1)
        ahead = sorted((ns for ns in store if ns > end), reverse=True)
        behind = sorted(ns for ns in store if ns <= end)
        excess = len(store) - self.keep // 2
        for ns in (ahead + behind)[:excess]:
            del store[ns]
            self.evicted += 1
        if store is self.odom:
            self._odom_heap = sorted(self.odom)

    # ---------------------------------------------------------------- output
    def episode_of(self, stamp_ns: int) -> EpisodeInfo | None:
        best = None
        for start, info in self.episodes.items():
            if start <= stamp_ns and (best is None or start > best.start_ns):
                best = info
        if best is not None and best.step_of(stamp_ns) is None:
            return None
        return best

    def _complete(self, ns: int) -> Step | None:
        info = self.episode_of(ns)
        if info is None:
            return None
        if any(ns not in store for store in self.sensed.values()):
            return None
        if 'params' in self.needs and params_key(info.params) not in self.params:
            return None  # flow/params of this episode not received yet
        k = info.step_of(ns)
        values = {name: (self.sensed[name][ns][None] if name in self.sensed
                         else _no_reading(s.channels)) for name, s in SENSORS.items()}
        near = self.sensed.get(NEIGHBOURS)
        r = Readings(t=np.array([k * info.dt]), position=self.odom[ns][None],
                     goal=self.goal_of(info)[None], sensors=values,
                     params={n: np.array([v]) for n, v in info.params},
                     neighbours=None if near is None else near[ns][None])
        return Step(ns, info, k, r)

    def goal_of(self, info: EpisodeInfo) -> np.ndarray:
        """The episode's goal_pose, or the goal its episode message carries when that
        latched message was lost (a newer one replaced it before it was read)."""
        goal = self.goals.get(info.start_ns)
        return goal if goal is not None else np.array(info.goal, dtype=np.float64)

    def _dead(self, ns: int) -> bool:
        """Whether an incomplete stamp can never complete: its episode message, or its
        episode's flow/params, was replaced by a newer episode's before it was read (latched
        topics keep the last value), or a sensor stream already delivered a later stamp
        without this one (each stream arrives in order). Readings of an episode cut short by
        a reset are such stamps; waiting for them would stall every later step."""
        later = any(start > ns for start in self.episodes)
        info = self.episode_of(ns)
        if info is None:
            before = [i for s, i in self.episodes.items() if s <= ns]
            newest = max(before, key=lambda i: i.start_ns) if before else None
            if newest is not None and ns <= newest.end_ns:
                return True  # inside an episode but off its step grid: no such step
            return later
        if 'params' in self.needs and params_key(info.params) not in self.params:
            return later
        return any(ns not in store and self.newest[name] > ns
                   for name, store in self.sensed.items())

    def pop_ready(self) -> list[Step]:
        """Complete steps in stamp order (each released once). A later step never
        overtakes an incomplete one, unless the incomplete one can never complete (_dead):
        it is dropped and counted in `dropped`."""
        out = []
        heap = self._odom_heap
        while heap:
            ns = heap[0]
            if ns not in self.odom:  # evicted, or a new run cleared it
                heapq.heappop(heap)
                continue
            step = self._complete(ns)
            if step is None:
                if not self._dead(ns):
                    break
                self.dropped += 1
            else:
                out.append(step)
            heapq.heappop(heap)
            del self.odom[ns]
            for store in self.sensed.values():
                store.pop(ns, None)
        self._forget_old()
        return out

    def odom_runs(self, stamps: np.ndarray) -> tuple[int, list[tuple[EpisodeInfo, slice,
                                                                         np.ndarray]]]:
        """pop_ready for many odom stamps at once, for a consumer that needs odom alone (a
        viewer): stamps sorted, each once. Returns how many leading stamps are ready and
        their runs (episode, slice of stamps, step indices k), released by the same rule as
        pop_ready: the episode and its goal are known, and a later stamp never overtakes one
        that is not ready (a stamp past the horizon of the newest known episode waits for
        the next episode message)."""
        if self.needs:
            raise ValueError(f'odom_runs is for an assembler that needs odom alone, not '
                             f'{sorted(self.needs)}')
        runs: list[tuple[EpisodeInfo, slice, np.ndarray]] = []
        starts = np.array(sorted(self.episodes), dtype=np.int64)
        which = np.searchsorted(starts, stamps, 'right') - 1
        i, n = 0, len(stamps)
        while i < n and which[i] >= 0:
            info = self.episodes[int(starts[which[i]])]
            end = i + int(np.searchsorted(which[i:], which[i], 'right'))
            off = stamps[i:end] - info.start_ns
            ks = off // info.dt_ns
            bad = np.flatnonzero((off % info.dt_ns != 0) | (ks > info.horizon))
            stop = i + int(bad[0]) if len(bad) else end
            if stop > i:
                runs.append((info, slice(i, stop), ks[:stop - i]))
            i = stop
            if stop < end:
                break
        self._forget_old()
        return i, runs

    def _forget_old(self) -> None:
        """Sensor readings of stamps that odom passed long ago (their odom was dropped)."""
        for d in self.sensed.values():
            if len(d) > self.keep:
                self._evict(d)
