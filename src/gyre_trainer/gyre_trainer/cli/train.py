"""`gyre train`, `gyre train-offline`, `gyre loop`: the training commands. Every TD3Config
hyperparameter is a flag (generated from the dataclass, with its default and docstring), a
--config file (YAML or TOML) can give them, and flags override the file."""
from __future__ import annotations

import argparse
import dataclasses

from gyre_trainer.cli.common import (CliError, add_device_flags, command_line, float_at_least,
                                     int_at_least)
from gyre_trainer.cli.flags import add_dataclass_flags

TRAIN_ONLY = ('bc_alpha',)


def _agents_from(args) -> list:
    from gyre_agent.observations import ObservationSpec
    from gyre_sim.episodes import get_preset
    from gyre_trainer.training.agents import AgentSpec
    varied = get_preset(args.preset).varied
    agents = []
    for kind in args.observation:
        for memory in args.memory:
            for with_params in ([False, True] if args.with_params == 'both'
                                else [args.with_params == 'yes']):
                spec = ObservationSpec(kind, memory, with_params, varied)
                for seed in args.seeds:
                    a = AgentSpec(spec, seed)
                    if a not in agents:
                        agents.append(a)
    return agents


def td3_config(args):
    """TD3Config from the flags (a flag not given and not in the --config file keeps the
    dataclass default)."""
    from gyre_trainer.algo.td3 import TD3Config
    return TD3Config(**{f.name: getattr(args, f.name) for f in dataclasses.fields(TD3Config)
                        if f.name not in TRAIN_ONLY and getattr(args, f.name) is not None})


def cmd_train(args) -> int:
    from gyre_trainer.training.online import RunConfig, Trainer
    try:
        agents = _agents_from(args)
        cfg = td3_config(args)
        if cfg.warmup_episodes >= cfg.episodes:
            raise CliError(f'--warmup-episodes {cfg.warmup_episodes} >= --episodes '
                           f'{cfg.episodes}: the run would end before its first update')
        run = RunConfig(out=args.out, preset=args.preset, eval_every=args.eval_every,
                        eval_episodes=args.eval_episodes,
                        checkpoint_minutes=args.checkpoint_minutes,
                        save_buffer=not args.no_buffer_in_state, threads=args.threads,
                        progress=not args.no_progress, tensorboard=args.tensorboard or '',
                        device=args.device, cuda_graph=not args.no_cuda_graph)
        if args.estimate:
            return _print_estimate(agents, cfg, run, args.slice_episodes)
        trainer = Trainer(agents, cfg, run, command_line())
    except ValueError as e:
        raise CliError(str(e)) from None
    print(f'# training {len(agents)} agents: {", ".join(a.label for a in agents)}', flush=True)
    try:
        trainer.train(resume=args.resume, restart=args.restart)
    except (OSError, ValueError) as e:  # a bad state or flag, a full disk: named
        raise CliError(str(e)) from None
    print(f'# done: {trainer.round * cfg.envs_per_agent} episodes per agent in {args.out}')
    return 0


def _print_estimate(agents, cfg, run, slice_episodes: int) -> int:
    from gyre_trainer.experiments.estimate import estimate_run
    e = estimate_run(agents, cfg, run, slice_episodes=slice_episodes)
    print(f"# {len(agents)} agents x {cfg.episodes} episodes, UTD {cfg.updates_per_step:g}, "
          f"{e['threads']} torch threads on {e['device']}: "
          f"{e['ms_per_batched_update']:.1f} ms per batched update, "
          f"{e['ms_per_env_step_all_agents']:.1f} ms per env step of all agents")
    print(f"training about {e['training_hours']:.2f} h (from timed updates and steps)")
    if 'slice' in e:
        sl = e['slice']
        print(f"training about {sl['training_hours']:.2f} h (from a {sl['episodes']}-episode "
              f"slice trained in {sl['wall_s']:.0f} s: {sl['s_per_training_round']:.1f} s per "
              'training round)')
    print(f"validation about {e['validation_hours']:.2f} h; total about "
          f"{e['total_hours']:.2f} h")
    return 0


def _spec_of(args):
    """The one observation spec of --observation/--memory/--with-params under --preset."""
    from gyre_agent.observations import ObservationSpec
    from gyre_sim.episodes import get_preset
    return ObservationSpec(args.observation, args.memory, args.with_params,
                           get_preset(args.preset).varied)


def cmd_train_offline(args) -> int:
    from gyre_trainer.algo.td3 import TD3Config
    from gyre_trainer.cli.common import output_file
    from gyre_trainer.data.mcap import BagError
    from gyre_trainer.training.offline import load_transitions, train_offline
    output_file(args.out, '--out', '.pt')
    try:
        spec = _spec_of(args)
        cfg = TD3Config(hidden=args.hidden, batch_size=args.batch_size,
                        bc_alpha=2.5 if args.algo == 'td3bc' else 0.0)
        data, report = load_transitions(args.bags, spec, args.namespace)
    except (BagError, ValueError) as e:
        raise CliError(str(e)) from None
    print(f'# {len(data)} transitions from {report["episodes_complete"]} episodes '
          f'({len(report["skipped"])} skipped); {args.algo}, {args.updates} updates', flush=True)
    try:
        policy = train_offline(data, cfg, args.updates, args.seed, args.preset,
                               {'command': command_line(), 'bags': list(args.bags)},
                               progress=not args.no_progress, device=args.device,
                               cuda_graph=not args.no_cuda_graph)
        policy.save(args.out)
    except ValueError as e:
        raise CliError(str(e)) from None
    print(f'# wrote {args.out}; evaluate with: gyre eval --ckpt {args.out}')
    return 0


def cmd_loop(args) -> int:
    from gyre_trainer.algo.td3 import TD3Config
    from gyre_trainer.training.loop import LoopConfig, run_loop
    try:
        spec = _spec_of(args)
        cfg = LoopConfig(args.out, args.iterations, args.episodes_per_iteration, spec,
                         args.updates, args.noise_std, args.eval_episodes, args.seed,
                         args.preset)
    except ValueError as e:
        raise CliError(str(e)) from None
    run_loop(cfg, TD3Config(hidden=args.hidden, batch_size=args.batch_size))
    print(f'# per-iteration results in {args.out}/loop.json')
    return 0


def add_parsers(sub, presets: list[str], kinds: list[str]) -> None:
    from gyre_trainer.algo.td3 import TD3Config
    from gyre_trainer.training.online import RunConfig
    fmt = argparse.ArgumentDefaultsHelpFormatter
    run = {f.name: f.default for f in dataclasses.fields(RunConfig)}
    t = sub.add_parser('train', help='train TD3 agents (all given combinations, one batch)',
                       formatter_class=fmt,
                       description='Train TD3 agents online, every combination of '
                       '--observation, --memory, --with-params and --seeds as one batch.')
    t.add_argument('--observation', nargs='+', choices=kinds, default=['velocity_history'])
    t.add_argument('--memory', nargs='+', type=int_at_least(1), default=[10],
                   help='memory M of the history kinds')
    t.add_argument('--with-params', nargs='?', const='yes', default='no',
                   choices=['yes', 'no', 'both'], help='append the global flow parameters')
    t.add_argument('--seeds', nargs='+', type=int_at_least(0), default=[1])
    t.add_argument('--preset', choices=presets, default=run['preset'])
    t.add_argument('--config', metavar='FILE', help='YAML or TOML file of settings (field '
                   'names of TD3Config and of the run options); flags override it')
    t.add_argument('--eval-every', type=int_at_least(0), default=run['eval_every'],
                   help='validation every this many episodes per agent (0: never)')
    t.add_argument('--eval-episodes', type=int_at_least(1), default=run['eval_episodes'],
                   help='episodes of the validation set')
    t.add_argument('--checkpoint-minutes', type=float_at_least(0), default=run[
        'checkpoint_minutes'], help='save train_state.pt at the first round boundary this long '
                   'after the last save (0: every round); always at the end')
    t.add_argument('--no-buffer-in-state', action='store_true',
                   help='leave the replay buffer out of train_state.pt (smaller, inexact resume)')
    t.add_argument('--threads', type=int_at_least(0), default=run['threads'],
                   help='torch intra-op threads (0: torch default)')
    t.add_argument('--no-progress', action='store_true', help='no progress bar or lines')
    add_device_flags(t)
    t.add_argument('--tensorboard', metavar='DIR', help='TensorBoard scalars under DIR, one run '
                   'per agent: training return, success and its moving average, validation, '
                   'critic and actor losses, Q estimates, updates/s')
    again = t.add_mutually_exclusive_group()
    again.add_argument('--resume', action='store_true', help='continue the run in --out '
                       '(more --episodes extend it; other changed settings are refused)')
    again.add_argument('--restart', action='store_true', help='start the run in --out again '
                       'from scratch, deleting what it holds')
    t.add_argument('--out', required=True, help='run folder')
    t.add_argument('--estimate', action='store_true', help='train nothing: time a few updates '
                   'and env steps of this batch and print the projected wall time')
    t.add_argument('--slice-episodes', type=int_at_least(0), default=0, metavar='N',
                   help='--estimate: also train the batch for N episodes (half warm-up) in a '
                   'scratch folder and project from its rounds')
    add_dataclass_flags(t, TD3Config, skip=TRAIN_ONLY, aliases={'updates_per_step': '--utd'},
                        title='TD3 hyperparameters (TD3Config; paper values by default)')
    t.set_defaults(func=cmd_train, config_parser=t)

    o = sub.add_parser('train-offline', help='TD3 / TD3+BC from recorded bags',
                       formatter_class=fmt)
    o.add_argument('--bags', nargs='+', required=True, help='bag dirs or .mcap files')
    o.add_argument('--observation', choices=kinds, default='velocity_history')
    o.add_argument('--memory', type=int_at_least(1), default=10)
    o.add_argument('--with-params', action='store_true')
    o.add_argument('--algo', choices=['td3', 'td3bc'], default='td3bc')
    o.add_argument('--updates', type=int_at_least(1), default=50000)
    o.add_argument('--hidden', type=int_at_least(1), default=TD3Config.hidden)
    o.add_argument('--batch-size', type=int_at_least(1), default=TD3Config.batch_size)
    o.add_argument('--seed', type=int_at_least(0), default=0)
    o.add_argument('--namespace', default='', help='robot namespace inside the bags')
    o.add_argument('--preset', choices=presets, default='paper')
    o.add_argument('--no-progress', action='store_true', help='no progress bar or lines')
    add_device_flags(o)
    o.add_argument('--out', required=True, help='checkpoint to write (.pt)')
    o.set_defaults(func=cmd_train_offline)

    lp = sub.add_parser('loop', help='collect (ROS) -> train on recordings -> redeploy',
                        formatter_class=fmt)
    lp.add_argument('--iterations', type=int_at_least(1), default=3)
    lp.add_argument('--episodes-per-iteration', type=int_at_least(1), default=10)
    lp.add_argument('--observation', choices=kinds, default='velocity_history')
    lp.add_argument('--memory', type=int_at_least(1), default=10)
    lp.add_argument('--with-params', action='store_true')
    lp.add_argument('--updates', type=int_at_least(1), default=20000,
                    help='offline updates per iteration')
    lp.add_argument('--noise-std', type=float_at_least(0), default=0.04,
                    help='exploration noise, m/s')
    lp.add_argument('--eval-episodes', type=int_at_least(1), default=200)
    lp.add_argument('--hidden', type=int_at_least(1), default=TD3Config.hidden)
    lp.add_argument('--batch-size', type=int_at_least(1), default=TD3Config.batch_size)
    lp.add_argument('--seed', type=int_at_least(0), default=0)
    lp.add_argument('--preset', choices=presets, default='paper')
    lp.add_argument('--out', required=True)
    lp.set_defaults(func=cmd_loop)
