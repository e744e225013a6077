"""`gyre bench bag`: messages/s recorded at the lockstep rate (and whether recorder_node kept
up: every published message in the bag), what recording costs the loop (steps/s with and
without recorder_node, interleaved rounds), the dataset builder's read-back rate, and
whether the recorder keeps up with streams faster than the lockstep loop reaches here
(sim_node in realtime mode at a set step rate, `--rates`)."""
from __future__ import annotations

import collections
import pathlib
import tempfile
import time

import numpy as np

from gyre_agent.contract import topics
from gyre_agent.contract.constants import DT, HORIZON  # real_time_factor = steps/s * DT
from gyre_agent.observations import ObservationSpec
from gyre_trainer.bench.ros import SIM_NODE, loop_rates, print_cost
from gyre_trainer.closed_loop import node_command, run_closed_loop
from gyre_trainer.data.dataset import build_transitions, replay_steps
from gyre_trainer.data.mcap import read_messages, typestore

# sim_node's readings, horizon + 1 per episode; the commands, horizon per episode
PER_STEP = tuple('/' + t.name.lstrip('/') for t in topics.table().values()
                 if t.per_step and t.publisher == 'sim_node' and t.name != topics.CMD_APPLIED
                 and t.recorded and not t.only_with)
"""The per-step topics sim_node publishes that a recording holds (/tf is not recorded)."""
PER_COMMAND = tuple('/' + t for t in (topics.CMD_VEL, topics.CMD_STAMPED, topics.CMD_APPLIED))


def bench_bag(episodes: int = 3, controller: str = 'flow_compensating', rounds: int = 3) -> dict:
    work = pathlib.Path(tempfile.mkdtemp(prefix='gyre-bench-bag-'))
    bag = work / 'bag'
    rows = run_closed_loop(['--controller', controller], episodes, 0,
                           sim_params={'wait_subscribers': 2}, workdir=str(work),
                           extra=[node_command('gyre_trainer.data.recorder_node',
                                               ['--out', str(bag)])])
    wall = sum(r['wall_s'] for r in rows)
    counts = collections.Counter(m.topic for m in read_messages([bag]))
    missing = missing_messages(counts, episodes, PER_COMMAND)
    total = sum(counts.values())
    steps_per_s = sum(r['steps'] for r in rows) / wall
    specs = [ObservationSpec('velocity_history', 10), ObservationSpec('vorticity_history', 10),
             ObservationSpec('naive')]
    typestore()  # built once per process; not part of the read rates
    read = median_time(lambda: collections.deque(read_messages([bag]), 0))
    build = median_time(lambda: build_transitions(read_messages([bag]), specs))
    needs = frozenset().union(*(s.needs for s in specs))
    replay = median_time(lambda: collections.deque(replay_steps(read_messages([bag]), needs),
                                                   0))
    trans, report = build_transitions(read_messages([bag]), specs)
    print(f'{episodes} lockstep episodes recorded: {total} messages in the bag, '
          f'{steps_per_s:,.0f} steps/s -> {total / wall:,.0f} messages/s recorded')
    print('recorder kept up: every published message is in the bag' if not missing
          else f'recorder DROPPED messages: {missing}')
    print(f'read back (median of 5): MCAP parse {total / read:,.0f} messages/s; dataset '
          f'builder, file to transitions of 3 observation kinds at once, {total / build:,.0f} '
          f'messages/s ({report["messages"] / build:,.0f} of them decoded, '
          f'{sum(len(t) for t in trans) / build:,.0f} transitions/s)')
    print(f'step-by-step replay of the same readings (replay_steps, the ReadingAssembler '
          f'path of `gyre viz BAG`): {total / replay:,.0f} messages/s; builder / replay '
          f'{replay / build:.2f}x')
    args = ['--controller', controller]
    # recorder_node, and the simulator writing what it publishes itself (no DDS delivery to
    # a recorder), against the same interleaved baseline
    rates, cpu = loop_rates(args, episodes, rounds, 0, 'recording', {
        'without': lambda w, r: ([], SIM_NODE, []),
        'recorder_node': lambda w, r: ([node_command('gyre_trainer.data.recorder_node',
                                                     ['--out', str(w / f'round{r}')])],
                                       SIM_NODE, []),
        'in-process': lambda w, r: ([], 'gyre_trainer.data.recording_sim_node',
                                    ['--record', str(w / f'bag{r}')])})
    cost = print_cost('recorder_node', args, episodes, rounds, {
        'without recorder_node': rates['without'],
        'with recorder_node': rates['recorder_node']}, cpu)
    in_process = print_cost('in-process recording', args, episodes, rounds, {
        'without in-process recording': rates['without'],
        'with in-process recording': rates['in-process']}, [])
    return {'messages': total, 'recorded_messages_per_s': total / wall, 'dropped': missing,
            'parse_messages_per_s': total / read, 'builder_messages_per_s': total / build,
            'replay_messages_per_s': total / replay, 'recording_cost': cost,
            'in_process_recording_cost': in_process}


def missing_messages(counts: collections.Counter, episodes: int,
                     commands: tuple[str, ...]) -> dict[str, int]:
    """Messages missing from a bag of `episodes` episodes of HORIZON steps: per topic of
    PER_STEP (HORIZON + 1 per episode) and of `commands` (HORIZON), how many fewer than
    published."""
    want = ({t: episodes * (HORIZON + 1) for t in PER_STEP}
            | {t: episodes * HORIZON for t in commands})
    return {t: n - counts.get(t, 0) for t, n in want.items() if counts.get(t, 0) != n}


def recorder_headroom(rates=(1000, 2000), episodes: int = 2,
                      controller: str = 'flow_compensating') -> list[dict]:
    """sim_node in realtime mode at `rate` steps/s (it does not wait for commands, so the
    stream can run faster than the lockstep loop), policy_node answering what it can,
    recorder_node taking everything. Kept up = every message sim_node published is in the
    bag; the commands in the bag are counted against the HORIZON per episode asked for."""
    out = []
    work = pathlib.Path(tempfile.mkdtemp(prefix='gyre-bench-headroom-'))
    for i, rate in enumerate(rates):
        bag = work / f'{i}_rate{rate}' / 'bag'
        rows = run_closed_loop(['--controller', controller], episodes, 0,
                               sim_params={'mode': 'realtime',
                                           'real_time_factor': rate * DT,
                                           'wait_subscribers': 2},
                               workdir=str(bag.parent),
                               extra=[node_command('gyre_trainer.data.recorder_node',
                                                   ['--out', str(bag)])])
        achieved = float(np.median([r['steps'] / r['wall_s'] for r in rows]))
        counts = collections.Counter(m.topic for m in read_messages([bag]))
        sim_topics = PER_STEP + ('/cmd_vel/applied',)  # what sim_node itself publishes
        missing = missing_messages(counts, episodes, ('/cmd_vel/applied',))
        recorded = sum(counts[t] for t in sim_topics)
        answered = counts.get('/cmd_vel/stamped', 0)
        print(f'realtime stream asked {rate:,} steps/s, ran {achieved:,.0f} steps/s: '
              + (f'recorder kept all {recorded:,} sim_node messages'
                 if not missing else f'recorder DROPPED sim_node messages {missing}')
              + f'; commands recorded for {answered:,} of {episodes * HORIZON:,} steps '
              f'({answered / (episodes * HORIZON):.1%}; the policy answers what it can in '
              'realtime)',
              flush=True)
        out.append({'rate': rate, 'achieved_steps_per_s': achieved, 'dropped': missing,
                    'sim_messages': recorded, 'commands_recorded': answered})
    return out


def median_time(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))
