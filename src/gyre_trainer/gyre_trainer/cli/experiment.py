"""`gyre experiment {paper,blind}`: the paper's agent grid, baselines, robustness, report."""
from __future__ import annotations

import argparse
import time

from gyre_trainer.cli.common import CliError, command_line, int_at_least


def cmd_experiment(args) -> int:
    from gyre_agent.policy import CheckpointError
    from gyre_trainer.experiments.grid import Experiment, estimate_wall_time
    if args.estimate:
        e = estimate_wall_time(args.budget, args.preset, threads=args.threads, grid=args.grid)
        print(f"# budget {args.budget}: {e['agents']} agents; "
              f"{e['ms_per_batched_update']:.1f} ms per batched update "
              f"({e['ms_per_agent_update']:.2f} ms per agent), "
              f"{e['ms_per_env_step_all_agents']:.1f} ms per env step of all agents -> "
              f"about {e['training_hours']:.1f} h of training on this machine")
        return 0
    if args.out is None:
        raise CliError('--out is required (the results folder, e.g. results/cpu-paper)')
    try:
        exp = Experiment(args.budget, args.out, args.preset, command_line(), args.threads,
                         grid=args.grid, train_from=args.train_from)
        t0 = time.perf_counter()
        results = exp.run()
    except (CheckpointError, FileNotFoundError, ValueError) as e:
        raise CliError(str(e)) from None
    from gyre_trainer.experiments.report import results_table
    print(results_table(results))
    print(f'# {len(exp.agents)} agents; wall {time.perf_counter() - t0:.0f} s; report: '
          f'{exp.out / "report.md"}')
    return 0


def add_parsers(sub, presets: list[str]) -> None:
    from gyre_trainer.experiments.grid import BUDGETS, GRIDS
    x = sub.add_parser('experiment', help="the paper's agent grid, baselines, robustness, "
                       'report (resumable)',
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    x.add_argument('grid', choices=GRIDS,
                   help='paper: the whole study (42 agents at 3 seeds); blind: its five blind '
                   'kinds (15)')
    x.add_argument('--budget', choices=sorted(BUDGETS), default='cpu')
    x.add_argument('--preset', choices=presets, default='paper')
    x.add_argument('--out', help='results folder, e.g. results/cpu-paper (not needed with '
                   '--estimate)')
    x.add_argument('--threads', type=int_at_least(0), default=0,
                   help='torch threads (0: default)')
    x.add_argument('--train-from', metavar='RUN_DIR',
                   help='take the trained agents from this gyre train folder instead of '
                   'training (copied into OUT/train)')
    x.add_argument('--estimate', action='store_true',
                   help='only measure a few updates and project the training wall time')
    x.set_defaults(func=cmd_experiment)
