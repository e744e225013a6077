"""`gyre demo`: the main job, the ROS 2 closed loop of sim_node, policy_node and viz_node."""
from __future__ import annotations

import os
import time

from gyre_trainer.cli.common import (CliError, HelpFormatter, add_domain_flag, int_at_least,
                                     output_file, use_domain)

DEMO_CKPT = 'velhist.pt'


def cmd_demo(args) -> int:
    """sim_node + policy_node + viz_node as separate processes over DDS (lockstep), a few
    seeded episodes, per-episode results and a rerun recording; then the nodes are shut
    down with SIGINT."""
    from gyre_agent.policy import resolve_checkpoint
    from gyre_trainer.closed_loop import node_command, run_closed_loop
    use_domain(args)
    if args.controller:
        policy_args, what = ['--controller', args.controller], args.controller
    else:
        ckpt = resolve_checkpoint(args.ckpt)
        if not os.path.exists(ckpt):
            raise CliError(f'checkpoint {args.ckpt}: no such file, and no shipped checkpoint '
                           'of that name')
        policy_args, what = ['--ckpt', str(ckpt)], str(ckpt)
    rrd = os.path.abspath(args.rerun)
    os.makedirs(os.path.dirname(rrd), exist_ok=True)
    output_file(rrd, '--rerun', '.rrd')
    if os.path.exists(rrd):
        os.unlink(rrd)  # the demo's own output of an earlier run
    print(f'# ROS 2 closed loop: sim_node (lockstep, preset {args.preset}, seed {args.seed}) '
          f'+ policy_node ({what}) + viz_node (rerun), {args.episodes} episodes', flush=True)
    viz = node_command('gyre_sim.viz_node', params={'sink': 'save', 'target': rrd})
    t0 = time.perf_counter()
    rows = run_closed_loop(policy_args, args.episodes, args.seed,
                           sim_params={'preset': args.preset, 'wait_subscribers': 2},
                           workdir=args.workdir, extra=[viz])
    wall = time.perf_counter() - t0
    print(f"{'episode':>8}{'success':>9}{'hits':>6}{'return':>10}{'dist cost':>11}"
          f"{'ctrl cost':>11}")
    for r in rows:
        print(f"{r['episode']:>8}{str(r['success']):>9}{r['hits']:>6}{r['return']:>10.1f}"
              f"{r['distance_cost']:>11.1f}{r['control_cost']:>11.1f}")
    ok = sum(r['success'] for r in rows)
    steps = sum(r['steps'] for r in rows)
    print(f'# {ok}/{len(rows)} episodes succeeded; {steps} lockstep steps in '
          f'{wall:.1f} s including node start-up')
    if not os.path.exists(rrd):
        raise CliError(f'viz_node did not write {rrd} (logs in {args.workdir or "the temp dir"})')
    print(f'# rerun recording of these episodes: {rrd}\n#   open it with: rerun {rrd}  '
          f'(or: python -m rerun {rrd})')
    return 0


def add_parsers(sub, presets: list[str]) -> None:
    d = sub.add_parser('demo', help='the main job: ROS 2 closed loop of sim_node and '
                       'policy_node over DDS',
                       formatter_class=HelpFormatter)
    d.add_argument('--ckpt', default=DEMO_CKPT,
                   help='policy checkpoint: a path, or the name of a shipped checkpoint')
    d.add_argument('--controller', help='run a controller instead of --ckpt')
    d.add_argument('--episodes', type=int_at_least(1), default=3)
    d.add_argument('--seed', type=int_at_least(0), default=0)
    d.add_argument('--preset', choices=presets, default='paper')
    d.add_argument('--workdir', help='folder for the episode summary and node logs')
    d.add_argument('--rerun', default='runs/demo.rrd', help='rerun recording to write')
    add_domain_flag(d)
    d.set_defaults(func=cmd_demo)
