"""`gyre experiment {paper,blind}`: the paper's agent grid, baselines, robustness, report."""
from __future__ import annotations

import time

from gyre_trainer.cli.common import (FLOW_HELP, CliError, HelpFormatter, add_device_flags,
                                     command_line, int_at_least, load_flow_arg)


def cmd_experiment(args) -> int:
    from gyre_agent.policy import CheckpointError
    from gyre_trainer.experiments.estimate import estimate_wall_time
    from gyre_trainer.experiments.grid import Experiment
    if args.estimate:
        import json
        from gyre_trainer.algo.device import resolve_device
        from gyre_trainer.cli.common import output_file
        if args.json:
            output_file(args.json, '--json')
        try:
            devices = None if args.device == 'auto' else [str(resolve_device(args.device))]
        except ValueError as e:
            raise CliError(str(e)) from None
        est = estimate_wall_time(args.budget, args.preset, threads=args.threads, grid=args.grid,
                                 devices=devices, workers=args.workers,
                                 slice_episodes=args.slice_episodes)
        if args.json:
            with open(args.json, 'w') as f:
                json.dump(est, f, indent=2)
        print(format_estimate(est))
        return 0
    if args.out is None:
        raise CliError('--out is required (the results folder, e.g. results/cpu-paper)')
    load_flow_arg(args.flow)  # a bad file named by the flag, before any stage
    try:
        exp = Experiment(args.budget, args.out, args.preset, command_line(), args.threads,
                         grid=args.grid, train_from=args.train_from, device=args.device,
                         ray=args.ray, group_by=args.group_by,
                         cpus_per_task=args.cpus_per_task, ray_cpus=args.ray_cpus,
                         flow=args.flow)
        t0 = time.perf_counter()
        results = exp.run(baselines_only=args.baselines_only, report_only=args.report_only)
    except (CheckpointError, FileNotFoundError, ValueError) as e:
        raise CliError(str(e)) from None
    finally:
        if args.ray is not None:
            from gyre_trainer.experiments import cluster
            cluster.shutdown()
    if results is None:
        print(format_baselines(exp.out))
        print(f'# baselines only; wall {time.perf_counter() - t0:.0f} s; the full run (without '
              '--baselines-only) takes them as done')
        return 0
    from gyre_trainer.experiments.report import results_table
    print(results_table(results))
    print(f'# {len(exp.agents)} agents; wall {time.perf_counter() - t0:.0f} s; report: '
          f'{exp.out / "report.md"}')
    return 0


def format_baselines(out) -> str:
    """The success of each baseline file in OUT/baselines, one line each."""
    import json
    lines = []
    for path in sorted((out / 'baselines').glob('*.json')):
        r = json.loads(path.read_text())
        lo, hi = r['success_ci95']
        lines.append(f"{path.stem}: success {r['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] on "
                     f"{r['episodes']} test episodes ({r['wall_s']:.0f} s)")
    return '\n'.join(lines)


def _span(hours: float) -> str:
    return f'{hours:.1f} h' if hours >= 1 else f'{60 * hours:.1f} min'


def format_estimate(e: dict) -> str:
    lines = [f"# {e['grid']} grid, budget {e['budget']}: {e['agents']} agents; measured on this "
             f"machine ({e['threads']} torch threads)"]
    for device, d in e['devices'].items():
        lines.append(f"{device}: one batch: {d['ms_per_batched_update']:.1f} ms per batched "
                     f"update ({d['ms_per_agent_update']:.2f} ms per agent), "
                     f"{d['ms_per_env_step_all_agents']:.1f} ms per env step of all agents -> "
                     f"about {_span(d['training_hours'])} of training")
        if 'slice' in d:
            sl = d['slice']
            lines.append(f"{device}: a {sl['episodes']}-episode slice of the grid trained for "
                         f"real in {sl['wall_s']:.0f} s: {sl['s_per_warmup_round']:.2f} s per "
                         f"warm-up round, {sl['s_per_training_round']:.2f} s per training round "
                         "-> "
                         f"about {_span(sl['training_hours'])} of training")
        for by, r in e['ray'].get(device, {}).items():
            hours = sorted(r['group_hours'].values())
            spans = ', '.join(f'{n} worker{"s" if n > 1 else ""} {_span(h)}'
                              for n, h in r['workers'].items())
            lines.append(f"{device}: Ray, {r['groups']} groups by {by} ({_span(hours[0])} to "
                         f"{_span(hours[-1])} each): {spans}")
    if e['validation_hours']:
        lines.append(f"validation every {e['budget_eval_every']} episodes (CPU): about "
                     f"{_span(e['validation_hours'])} on top")
    if not any(d.startswith('cuda') for d in e['devices']):
        lines.append('cuda: not measured (--device cpu)' if e['cuda_available'] else
                     'cuda: not measured (torch sees no CUDA device here); run '
                     'scripts/gpu_check.sh on a GPU machine')
    return '\n'.join(lines)


def add_parsers(sub, presets: list[str]) -> None:
    from gyre_trainer.experiments.budgets import BUDGETS, GRIDS, GROUP_BY
    x = sub.add_parser('experiment', help="the paper's agent grid, baselines, robustness, "
                       'report (resumable)',
                       formatter_class=HelpFormatter)
    x.add_argument('grid', choices=GRIDS,
                   help='paper: the whole study (42 agents at 3 seeds); blind: its five blind '
                   'kinds (15)')
    x.add_argument('--budget', choices=sorted(BUDGETS), default='cpu')
    x.add_argument('--preset', choices=presets, default='paper')
    x.add_argument('--flow', default='double_gyre',
                   help=FLOW_HELP + '; in a flow without parameters only the blind grid, '
                   'without the other preset and the A and omega robustness conditions')
    x.add_argument('--out', help='results folder, e.g. results/cpu-paper (not needed with '
                   '--estimate)')
    x.add_argument('--threads', type=int_at_least(0), default=0,
                   help='torch threads of every stage (0: torch default)')
    x.add_argument('--train-from', metavar='RUN_DIR',
                   help='take the trained agents from this gyre train folder instead of '
                   'training (copied into OUT/train)')
    x.add_argument('--estimate', action='store_true',
                   help='only measure a few updates and env steps and project the training '
                   'wall time: in one process on each device here, and as Ray groups')
    x.add_argument('--baselines-only', action='store_true',
                   help='run only the stages that need no agent: straight, flow_compensating '
                   'and the oracle on the test set under both presets, and the controllers\' '
                   'robustness (e.g. while the grid still trains); the full run reuses them')
    x.add_argument('--report-only', action='store_true',
                   help='train and evaluate nothing: render results.json, results.md, report.md '
                   'and the figures again from the records in --out (a committed results '
                   'folder keeps its evaluated actors in policies/ only)')
    add_device_flags(x, graph=False)
    ray = x.add_argument_group('Ray (gyre_trainer.experiments.cluster; docs/training.md)')
    ray.add_argument('--ray', nargs='?', const='local', metavar='ADDRESS',
                     help="train the groups and run the evaluation stages as Ray tasks: "
                     "'local' (the default with a bare --ray) starts an instance on this "
                     'machine bound to 127.0.0.1; else a cluster address (host:port, or auto '
                     'for RAY_ADDRESS). OUT must be storage every node sees')
    ray.add_argument('--group-by', choices=GROUP_BY, default='kind',
                     help='--ray: one training task per agent kind (its seeds) or per seed')
    ray.add_argument('--cpus-per-task', type=int_at_least(1), default=1,
                     help='--ray: CPUs (and torch threads) of each training task')
    ray.add_argument('--ray-cpus', type=int_at_least(1), metavar='N',
                     help='--ray local: CPUs of the local instance (default: all of them)')
    x.add_argument('--slice-episodes', type=int_at_least(0), default=0, metavar='N',
                   help='--estimate: also train the whole grid for N episodes (half warm-up) '
                   'for real and project from its rounds')
    x.add_argument('--json', metavar='FILE', help='--estimate: also write the figures as JSON')
    ray.add_argument('--workers', type=int_at_least(1), nargs='+', metavar='N',
                     help='--estimate: project for Ray clusters of N workers (default: 1, 4 '
                     'and one per group)')
    x.set_defaults(func=cmd_experiment)
