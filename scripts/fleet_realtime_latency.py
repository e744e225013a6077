"""Command latency of a fleet in real time, per-robot topics against fleet_topic: one fleet
sim_node (mode realtime, 10 Hz) and one fleet policy_node (flow_compensating) for N robots,
one 200-step episode each way, alternated; the latencies are sim_node's summary rows
(readings out -> that stamp's answer in, per robot).

    python scripts/fleet_realtime_latency.py [--robots 100] [--rounds 2]
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import tempfile

import numpy as np

from gyre_trainer.closed_loop import node_command, processes, ros_env


def run(robots: int, fleet_topic: bool) -> str:
    work = pathlib.Path(tempfile.mkdtemp(prefix='gyre-fleet-rt-'))
    cmds = [node_command('gyre_agent.policy_node', ['--controller', 'flow_compensating'],
                         params={'robots': robots, 'fleet_topic': fleet_topic}),
            node_command('gyre_sim.sim_node', params={
                'robots': robots, 'mode': 'realtime', 'episodes': 1, 'horizon': 200,
                'fleet_topic': fleet_topic, 'summary_path': str(work / 'summary.jsonl')})]
    with processes(cmds, ros_env(), work / 'logs') as procs:
        if procs[-1].wait(timeout=180) != 0:
            raise SystemExit(f'sim_node failed: logs in {work / "logs"}')
    rows = [json.loads(line) for line in (work / 'summary.jsonl').read_text().splitlines()]
    p50 = np.median([r['latency_p50_ms'] for r in rows])
    p99 = np.median([r['latency_p99_ms'] for r in rows])
    worst = max(r['latency_p99_ms'] for r in rows)
    return (f'fleet_topic={str(fleet_topic):5}  wall {rows[0]["wall_s"]:.2f} s  p50 {p50:.1f} ms'
            f'  p99 {p99:.1f} ms (medians over robots)  worst robot p99 {worst:.1f} ms')


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--robots', type=int, default=100)
    p.add_argument('--rounds', type=int, default=2)
    args = p.parse_args()
    os.environ.setdefault('RERUN_ANALYTICS', '0')
    for _ in range(args.rounds):
        for fleet_topic in (False, True):
            print(run(args.robots, fleet_topic), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
