"""`gyre bench {env,td3,ros,bag}`: benchmarks that print ratios against a baseline run in the
same process (docs/performance.md)."""
from __future__ import annotations

import os

from gyre_trainer.algo.device import DEVICES
from gyre_trainer.cli.common import (CliError, HelpFormatter, add_domain_flag, float_at_least,
                                     int_at_least, load_flow_arg, use_domain)


def cmd_bench(args) -> int:
    use_domain(args)
    if args.what == 'env':
        from gyre_trainer.bench.env import bench_agent_envs, bench_env, bench_flow
        if args.flow:
            load_flow_arg(args.flow)
            bench_flow(args.flow, args.n or (1024, 8192), seconds=args.seconds,
                       rounds=args.rounds or 3)
        elif args.env_agents:
            bench_agent_envs(args.env_agents, seconds=args.seconds, rounds=args.rounds or 5)
        else:
            bench_env(args.n or (1, 64, 1024, 8192), seconds=args.seconds)
    elif args.what == 'td3':
        from gyre_trainer.bench.td3 import bench_td3
        try:
            bench_td3(seconds=args.seconds, rounds=args.rounds or 5,
                      agents=tuple(args.agents), device=args.device,
                      precisions=tuple(args.precision))
        except ValueError as e:
            raise CliError(str(e)) from None
    elif args.what == 'ros':
        from gyre_agent.policy import resolve_checkpoint
        from gyre_trainer.bench.ros import bench_fleet, bench_ros, bench_viz
        ckpt = None if args.controller else resolve_checkpoint(args.ckpt)
        if ckpt is not None and not os.path.exists(ckpt):
            raise CliError(f'--ckpt {args.ckpt}: no such checkpoint')
        rounds = args.rounds or (8 if args.viz else 1 if args.robots else 2)
        if args.robots:
            bench_fleet(ckpt, args.controller, tuple(args.robots), args.episodes, rounds)
        elif args.viz:
            bench_viz(ckpt, args.controller, args.episodes, rounds)
        else:
            bench_ros(ckpt, args.controller, args.episodes, rounds=rounds)
    else:
        from gyre_trainer.bench.bag import bench_bag, recorder_headroom
        if not args.rates:
            bench_bag(args.episodes, rounds=args.rounds or 3)
        recorder_headroom(args.rates or (1000, 2000), episodes=min(args.episodes, 2))
    return 0


def add_parsers(sub) -> None:
    b = sub.add_parser('bench', help='benchmarks (ratios against a baseline in the same run)',
                       formatter_class=HelpFormatter)
    b.add_argument('what', choices=['env', 'td3', 'ros', 'bag'])
    b.add_argument('--ckpt', default='velhist.pt', help='policy (bench ros)')
    b.add_argument('--controller', help='controller instead of --ckpt (bench ros)')
    b.add_argument('--episodes', type=int_at_least(1), default=3, help='episodes (bench ros)')
    b.add_argument('--viz', action='store_true',
                   help='bench ros: lockstep rate with and without a live viz_node')
    b.add_argument('--robots', type=int_at_least(1), nargs='+', metavar='N',
                   help='bench ros: robot-steps/s of a fleet of N robots (one sim_node, one '
                   'policy_node) against N separate sim_node + policy_node pairs')
    b.add_argument('--rounds', type=int_at_least(1), help='interleaved rounds (bench td3: 5, '
                   'bench ros: 2, with --viz: 8, with --robots: 1; bench bag: 3)')
    b.add_argument('--n', type=int_at_least(1), nargs='+', help='env counts (bench env)')
    b.add_argument('--env-agents', type=int_at_least(1), metavar='K',
                   help='bench env: the trainer\'s envs of K agents x 8 as one physics batch '
                   'against K separate vector envs')
    b.add_argument('--flow', metavar='FILE',
                   help='bench env: the vector env in this flow file beside the closed form '
                   '(N = 1024 8192 unless --n)')
    b.add_argument('--agents', type=int_at_least(1), nargs='+', default=[1, 8], metavar='K',
                   help='bench td3: batch sizes K of the batched TD3')
    b.add_argument('--device', choices=DEVICES, default='cpu',
                   help='bench td3: cuda adds every batched row on the GPU (CUDA graph and '
                   'eager) against the same row on the CPU; auto: cuda when there is one')
    b.add_argument('--precision', choices=['fp32', 'bf16'], nargs='+',
                   default=['fp32', 'bf16'], help='bench td3: precisions of the batched rows')
    b.add_argument('--rates', type=float_at_least(0, strict=True), nargs='+',
                   help='bench bag: only the realtime streams at these steps/s (default: the '
                   'whole benchmark, then 1000 and 2000)')
    b.add_argument('--seconds', type=float_at_least(0, strict=True), default=1.0,
                   help='length of each timed window')
    add_domain_flag(b)
    b.set_defaults(func=cmd_bench)
