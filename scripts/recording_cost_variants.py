"""Where recording's cost in the lockstep loop comes from: steps/s of sim_node + policy_node
(flow_compensating) alone and beside variants of a recorder, interleaved rounds (the order
reversed every other round), the first episode of each run left out.

  none        no recorder (the baseline)
  rec         recorder_node, every recorded topic
  rec-nice    the same at nice 10 (is it CPU contention?)
  sink        a subscriber of the same topics that drops each message (no bag: is it the
              writing?)
  rec-min     recorder_node of odom, the sensors, cmd_vel/applied and the latched topics
              (what the dataset builder reads; fewer readers per step)
  in-process  recording_sim_node: the simulator writes what it publishes itself

    python scripts/recording_cost_variants.py [--rounds 5] [--variants none rec in-process]
"""
from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile

from gyre_trainer.closed_loop import node_command, run_closed_loop

SINK = r'''
import sys
from gyre_agent.base_node import LATCHED_QOS, READINGS_QOS, GyreNode, spin_node
from gyre_agent.contract import topics


class Sink(GyreNode):
    def __init__(self):
        super().__init__('sink_node')
        drains = [self.polled_subscription(
            t, lambda data: None, LATCHED_QOS if t in topics.latched() else READINGS_QOS)
            for t in topics.recorded()]
        self.steady_timer(0.05, lambda: [d() for d in drains])


sys.exit(spin_node('sink_node', Sink, None))
'''
MINIMAL = ['odom', 'flow/velocity', 'flow/vorticity', 'cmd_vel/applied', 'episode',
           'goal_pose', 'flow/params']
VARIANTS = ('none', 'rec', 'rec-nice', 'sink', 'rec-min', 'in-process')


def loop(variant: str, work: pathlib.Path, episodes: int) -> list[float]:
    recorder = node_command('gyre_trainer.data.recorder_node', ['--out', str(work / 'bag')])
    extra = {'none': [], 'in-process': [], 'rec': [recorder],
             'rec-nice': [['nice', '-n', '10', *recorder]],
             'sink': [[sys.executable, '-E', '-c', SINK]],
             'rec-min': [node_command('gyre_trainer.data.recorder_node',
                                      ['--out', str(work / 'bag'), '--topics', *MINIMAL])]
             }[variant]
    sim = ('gyre_trainer.data.recording_sim_node', ['--record', str(work / 'bag')]) \
        if variant == 'in-process' else ('gyre_sim.sim_node', [])
    rows = run_closed_loop(['--controller', 'flow_compensating'], episodes, 0,
                           sim_params={'wait_subscribers': 1 + len(extra)},
                           workdir=str(work), extra=extra, sim_module=sim[0],
                           sim_args=sim[1])
    return [r['steps'] / r['wall_s'] for r in rows[1:]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rounds', type=int, default=5)
    ap.add_argument('--episodes', type=int, default=4)
    ap.add_argument('--variants', nargs='+', choices=VARIANTS,
                    default=['none', 'rec', 'in-process'])
    args = ap.parse_args()
    if 'none' not in args.variants:
        args.variants.insert(0, 'none')
    rates: dict[str, list[float]] = {v: [] for v in args.variants}
    for r in range(args.rounds):
        for v in args.variants if r % 2 == 0 else args.variants[::-1]:
            rates[v] += loop(v, pathlib.Path(tempfile.mkdtemp(prefix=f'gyre-rec-{v}-')),
                             args.episodes)
            print(f'round {r} {v}: {[round(x) for x in rates[v][-args.episodes + 1:]]}',
                  flush=True)
    base = statistics.median(rates['none'])
    for v, xs in rates.items():
        m = statistics.median(xs)
        print(f'{v:<11} median {m:7,.0f} steps/s over {len(xs)} episodes; slowdown '
              f'{1 - m / base:6.1%}')


if __name__ == '__main__':
    main()
