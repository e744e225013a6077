"""Assemble per-stamp readings from the topic streams of the contract (pure; no rclpy).

Messages of one step arrive on several topics in any order. The assembler keeps them by
stamp and releases a step once everything the observation spec needs is there: odom, the flow
readings it senses, the goal of the episode, and (with_params) flow/params matching the
episode. Steps come out in stamp order with their episode and step index, so the policy node
and the bag dataset builder treat episode boundaries the same way.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from gyre_agent.conversions import EpisodeInfo
from gyre_agent.observations import Readings


class Step(NamedTuple):
    stamp_ns: int
    episode: EpisodeInfo
    k: int
    readings: Readings


class ReadingAssembler:
    """needs: the sensor streams to wait for (ObservationSpec.needs, or a union of them)."""

    def __init__(self, needs: frozenset[str], keep: int = 10000) -> None:
        self.needs = frozenset(needs)
        self.keep = keep
        self.episodes: dict[int, EpisodeInfo] = {}  # start_ns -> info
        self.goals: dict[int, np.ndarray] = {}  # start_ns -> goal
        # flow/params values received, newest last (a few: the next episode's can arrive
        # before the last readings of the current one)
        self.params: dict[tuple[float, float, float], None] = {}
        self.odom: dict[int, np.ndarray] = {}
        self.velocity: dict[int, np.ndarray] = {}
        self.vorticity: dict[int, float] = {}

    # ---------------------------------------------------------------- inputs
    def on_episode(self, info: EpisodeInfo) -> None:
        self.episodes[info.start_ns] = info

    def on_goal(self, stamp_ns: int, goal: np.ndarray) -> None:
        self.goals[stamp_ns] = goal

    def on_params(self, A: float, eps: float, omega: float) -> None:
        self.params.pop((A, eps, omega), None)
        self.params[(A, eps, omega)] = None
        while len(self.params) > 8:
            del self.params[next(iter(self.params))]

    def on_odom(self, stamp_ns: int, position: np.ndarray) -> None:
        self.odom[stamp_ns] = position

    def on_velocity(self, stamp_ns: int, velocity: np.ndarray) -> None:
        if 'velocity' in self.needs:
            self.velocity[stamp_ns] = velocity

    def on_vorticity(self, stamp_ns: int, vorticity: float) -> None:
        if 'vorticity' in self.needs:
            self.vorticity[stamp_ns] = vorticity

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
        if info is None or info.start_ns not in self.goals:
            return None
        needs = self.needs
        if 'velocity' in needs and ns not in self.velocity:
            return None
        if 'vorticity' in needs and ns not in self.vorticity:
            return None
        A, eps, omega = info.A, info.eps, info.omega
        if 'params' in needs:
            if (A, eps, omega) not in self.params:
                return None  # flow/params of this episode not received yet
        k = info.step_of(ns)
        zero2 = np.zeros(2)
        r = Readings(t=np.array([k * info.dt]), position=self.odom[ns][None],
                     goal=self.goals[info.start_ns][None],
                     velocity=self.velocity.get(ns, zero2)[None],
                     vorticity=np.array([self.vorticity.get(ns, 0.0)]), A=np.array([A]),
                     eps=np.array([eps]), omega=np.array([omega]))
        return Step(ns, info, k, r)

    def pop_ready(self) -> list[Step]:
        """Complete steps in stamp order (each released once)."""
        if not self.odom:  # the common case between two odom messages: nothing to release
            self._forget_old()
            return []
        out = []
        for ns in sorted(self.odom):
            step = self._complete(ns)
            if step is None:
                break  # keep stamp order: a later step never overtakes an incomplete one
            out.append(step)
            del self.odom[ns]
            self.velocity.pop(ns, None)
            self.vorticity.pop(ns, None)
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
            if info.start_ns not in self.goals:
                break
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
        if len(self.episodes) > 4:
            for start in sorted(self.episodes)[:-4]:
                del self.episodes[start]
                self.goals.pop(start, None)
        for d in (self.velocity, self.vorticity):
            if len(d) > self.keep:
                for ns in sorted(d)[:len(d) - self.keep]:
                    del d[ns]
