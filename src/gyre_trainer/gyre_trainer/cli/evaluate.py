"""`gyre eval` and `gyre plot`."""
from __future__ import annotations

import json

from gyre_trainer.cli.common import (FLOW_HELP, CliError, HelpFormatter, add_device_flags,
                                     command_line, distinct_labels, int_at_least,
                                     load_flow_arg, output_file)


def _load_actors(args) -> list:
    from gyre_agent.controllers import make_controller
    from gyre_agent.policy import CheckpointError, Policy, resolve_checkpoint
    actors = []
    try:
        for path, label in zip(args.ckpt or [], distinct_labels(args.ckpt or [])):
            policy = Policy.load(resolve_checkpoint(path))
            policy.name = label
            actors.append(policy)
        for name in args.controller or []:
            actors.append(make_controller(name))
    except (CheckpointError, ValueError) as e:
        raise CliError(str(e)) from None
    if not actors:
        raise CliError('eval needs --ckpt PATH or --controller NAME')
    return actors


def cmd_eval(args) -> int:
    from gyre_trainer.evaluation import evaluate, format_table
    if args.json:
        output_file(args.json, '--json')
    if args.rerun:
        output_file(args.rerun, '--rerun', '.rrd')
    if args.seed is not None and args.set != 'test':
        raise CliError(f'--seed draws seeded episodes, --set {args.set} a held-out set: give '
                       'one of them')
    if args.store and (args.seed is not None or args.set != 'test'):
        raise CliError('--store records results on the held-out test set only (leave out '
                       '--seed and --set)')
    flow = load_flow_arg(args.flow)
    if flow.name != 'double_gyre' and (args.store or args.rerun):
        raise CliError(f'--store and --rerun are for the double gyre (the shipped figures, its '
                       f'field drawn); not with --flow {args.flow}')
    actors = _load_actors(args)
    from gyre_trainer.algo.device import resolve_device
    try:
        device = resolve_device(args.device)
    except ValueError as e:
        raise CliError(str(e)) from None
    for actor in actors:
        _check_preset(actor, args.preset)
        if hasattr(actor, 'to'):
            actor.to(device)
    from gyre_sim.episodes import heldout_episodes
    pinned = heldout_episodes(args.episodes, args.preset, name=args.set) \
        if args.seed is None else None
    where = f'held-out set `{args.set}`' if args.seed is None else \
        f'episodes seeded {args.seed}..'
    print(f'# {len(actors)} policies, {args.episodes} episodes of the {where}, '
          f'preset {args.preset}, flow {flow.flow_id}', flush=True)
    summaries, results = [], []
    if args.episodes % args.fleet:
        raise CliError(f'--episodes {args.episodes}: not a multiple of --fleet {args.fleet}')
    for actor in actors:
        try:
            res = evaluate(actor, args.preset, args.episodes, args.seed,
                           name=getattr(actor, 'name', 'policy'), keep_trace=bool(args.rerun),
                           pinned=pinned, progress=not args.no_progress, flow=flow,
                           fleet=args.fleet)
        except ValueError as e:  # e.g. an actor of neighbours outside fleets
            raise CliError(f'{getattr(actor, "name", "policy")}: {e}') from None
        summaries.append(res.summary())
        results.append(res)
    for s in summaries:
        s['preset'] = args.preset
        s['flow'], s['flow_hash'] = flow.flow_id, flow.content_hash
        s['set'] = f'heldout:{args.set}' if args.seed is None else f'seed:{args.seed}'
    print(format_table(summaries))
    if args.store:
        from gyre_agent.policy import Policy, resolve_checkpoint
        for path, s in zip(args.ckpt or [], summaries):
            path = resolve_checkpoint(path)
            policy = Policy.load(path)
            policy.metadata['evaluation'] = {'heldout_test': s, 'command': command_line()}
            policy.save(path)
            print(f'# stored the held-out result in {path}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(summaries, f, indent=2)
            f.write('\n')
        print(f'# wrote {args.json}')
    if args.rerun:
        from gyre_sim.viz import open_recording
        from gyre_trainer.experiments.rerun_export import log_evaluations
        rec = open_recording('gyre_eval', 'save', args.rerun)
        names = log_evaluations(rec, results, args.preset, args.rerun_episodes)
        rec.flush()
        rec.disconnect()
        print(f'# wrote {args.rerun}: {min(args.rerun_episodes, args.episodes)} episodes x '
              f'{", ".join(names)}; open it with: rerun {args.rerun}')
    return 0


def _check_preset(actor, preset: str) -> None:
    """A policy that observes the flow parameters of one preset reads another preset's
    parameter in their place: refuse it by name."""
    from gyre_sim.episodes import get_preset
    spec = actor.spec
    observed = get_preset(preset).observed
    if spec.with_params and spec.params != observed:
        raise CliError(f'{getattr(actor, "name", "policy")} observes the flow parameters '
                       f'{list(spec.params)} (trained under a preset that draws them); preset '
                       f'{preset} makes agents observe {list(observed)}')


def cmd_plot(args) -> int:
    from gyre_agent.policy import CheckpointError
    from gyre_trainer.experiments import plots
    output_file(args.out, '--out', '.png')
    try:
        if args.figure == 'trajectory':
            from gyre_trainer.evaluation import evaluate
            actors = _load_actors(args)
            results = [evaluate(a, args.preset, args.episode + 1, args.seed,
                                name=getattr(a, 'name', 'policy'), keep_trace=True)
                       for a in actors]
            plots.plot_trajectories(args.out, results, args.episode, args.time)
        else:
            if not args.runs:
                raise CliError('plot curves needs run folders or metrics files')
            plots.plot_training_curves(args.out, plots.metrics_files(args.runs), args.window,
                                       bands=args.seed_bands)
    except (CheckpointError, FileNotFoundError, ValueError) as e:
        raise CliError(str(e)) from None
    print(f'# wrote {args.out}')
    return 0


def add_parsers(sub, presets: list[str]) -> None:
    fmt = HelpFormatter
    e = sub.add_parser('eval', help='evaluate checkpoints and controllers on fixed episodes',
                       formatter_class=fmt)
    e.add_argument('--ckpt', action='append',
                   help='policy checkpoint, a path or a shipped name such as velhist.pt '
                   '(repeatable)')
    e.add_argument('--controller', action='append',
                   help='straight | flow_compensating | oracle | random (repeatable)')
    e.add_argument('--episodes', type=int_at_least(1), default=1000)
    e.add_argument('--seed', type=int_at_least(0), default=None,
                   help='evaluate on episodes of envs seeded seed+i instead of the held-out set')
    e.add_argument('--set', choices=['test', 'validation'], default='test',
                   help='held-out set: test (report figures) or validation (the set training '
                   'validates on with --eval-every: choose checkpoints on it, never on test)')
    e.add_argument('--preset', choices=presets, default='paper')
    e.add_argument('--flow', default='double_gyre', help=FLOW_HELP)
    e.add_argument('--fleet', type=int_at_least(1), default=1, metavar='R',
                   help='episodes in fleets of R robots in one flow (each robot its own '
                   'episode; the summary adds the mean smallest separation)')
    e.add_argument('--json', help='also write the summaries as JSON to this file')
    e.add_argument('--store', action='store_true',
                   help="write each checkpoint's held-out result into its metadata")
    e.add_argument('--rerun', metavar='OUT.rrd',
                   help='log the first episodes of every policy side by side to this file')
    e.add_argument('--rerun-episodes', type=int_at_least(1), default=4,
                   help='episodes to log (--rerun)')
    e.add_argument('--no-progress', action='store_true', help='no progress bar')
    add_device_flags(e, graph=False, default='cpu',
                     what='the policies\' batched forward (cpu by default: the same numbers '
                     'on every machine)')
    e.set_defaults(func=cmd_eval)

    pl = sub.add_parser('plot', help='PNG figures: a trajectory over the vorticity field, '
                        'training curves', formatter_class=fmt)
    pl.add_argument('figure', choices=['trajectory', 'curves'])
    pl.add_argument('runs', nargs='*', help='curves: run folders, agent folders or metrics files')
    pl.add_argument('--ckpt', action='append', help='trajectory: policy checkpoint (repeatable)')
    pl.add_argument('--controller', action='append', help='trajectory: controller (repeatable)')
    pl.add_argument('--episode', type=int_at_least(0), default=0,
                    help='trajectory: held-out episode index')
    pl.add_argument('--seed', type=int_at_least(0), default=None,
                    help='trajectory: seeded episodes instead')
    pl.add_argument('--preset', choices=presets, default='paper')
    pl.add_argument('--time', type=float, default=None,
                    help='trajectory: field snapshot time in s (default: the episode end)')
    pl.add_argument('--window', type=int_at_least(1), default=200,
                    help='curves: smoothing window')
    pl.add_argument('--seed-bands', action='store_true',
                    help='curves: one line per agent kind (agents <kind>_s<seed>), the mean '
                    'over its seeds, with a band from the lowest to the highest seed')
    pl.add_argument('--out', required=True, help='the .png file to write')
    pl.set_defaults(func=cmd_plot)
