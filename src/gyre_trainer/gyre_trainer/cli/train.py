"""`gyre train`, `gyre train-offline`, `gyre loop`: the training commands. Their settings are
the dataclasses of gyre_trainer.configs (TD3Config for all three; RunConfig, OfflineConfig,
LoopConfig), each field a flag and a --config key (cli/flags.py); flags override the file, and
on --resume the run's recorded settings are the defaults."""
from __future__ import annotations

import json
import pathlib

from gyre_trainer.cli.common import CliError, HelpFormatter, command_line, int_at_least
from gyre_trainer.cli.flags import (add_config_flag, add_dataclass_flags,
                                    add_observation_flags, build, observation_spec,
                                    observation_specs)

TRAIN_ONLY = ('bc_alpha',)
"""TD3Config fields that online training does not take (TD3+BC learns from a fixed dataset)."""
AGENT_FLAGS = ('observation', 'memory', 'with_params', 'seeds')


def recorded_run(out: str) -> dict:
    """The settings a run folder recorded (run.json), for --resume."""
    path = pathlib.Path(out) / 'run.json'
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise CliError(f'--resume: {path} does not exist (no run in --out {out}); --restart '
                       'or a new --out starts one') from None
    except (OSError, json.JSONDecodeError) as e:
        raise CliError(f'--resume: {path} is not readable: {e}') from None


def agents_from(args, preset: str, recorded: dict | None) -> list:
    """Every combination of the observation flags and --seeds; on --resume with none of them
    given, the agents the run recorded."""
    from gyre_agent.observations import ObservationSpec
    from gyre_trainer.labels import AgentSpec
    if recorded is not None and all(getattr(args, f) is None for f in AGENT_FLAGS):
        return [AgentSpec(ObservationSpec.from_dict(a['spec']), a['seed'])
                for a in recorded['agents']]
    agents = []
    for spec in observation_specs(args, preset):
        for seed in args.seeds or [1]:
            a = AgentSpec(spec, seed)
            if a not in agents:
                agents.append(a)
    return agents


def cmd_train(args) -> int:
    from gyre_trainer.configs import RunConfig, TD3Config
    recorded = recorded_run(args.out) if args.resume else None
    known_run = {f for f in RunConfig.__dataclass_fields__ if f != 'out'}
    cfg = build(TD3Config, args, defaults=(recorded or {}).get('config'))
    run = build(RunConfig, args, out=args.out, defaults={
        k: v for k, v in ((recorded or {}).get('run') or {}).items() if k in known_run})
    if cfg.warmup_episodes >= cfg.episodes:
        raise CliError(f'--warmup-episodes {cfg.warmup_episodes} >= --episodes '
                       f'{cfg.episodes}: the run would end before its first update')
    try:
        agents = agents_from(args, run.preset, recorded)
        if args.estimate:
            return _print_estimate(agents, cfg, run, args.slice_episodes)
        from gyre_trainer.training.online import Trainer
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


def cmd_train_offline(args) -> int:
    from gyre_trainer.cli.common import output_file
    from gyre_trainer.configs import OfflineConfig, TD3Config
    from gyre_trainer.data.mcap import BagError
    off = build(OfflineConfig, args, out=args.out)
    output_file(off.out, '--out', '.pt')
    bc = {'bc_alpha': 2.5 if off.algo == 'td3bc' else 0.0} if args.bc_alpha is None else {}
    cfg = build(TD3Config, args, **bc)
    if off.algo == 'td3' and cfg.bc_alpha:
        raise CliError(f'--algo td3 with --bc-alpha {cfg.bc_alpha}: TD3+BC is --algo td3bc')
    try:
        from gyre_trainer.training.offline import load_transitions, train_offline
        spec = observation_spec(args, off.preset)
        data, report = load_transitions(args.bags, spec, off.namespace)
    except (BagError, ValueError) as e:
        raise CliError(str(e)) from None
    print(f'# {len(data)} transitions from {report["episodes_complete"]} episodes '
          f'({len(report["skipped"])} skipped); {off.algo}, {off.updates} updates', flush=True)
    try:
        policy = train_offline(data, cfg, off.updates, off.seed, off.preset,
                               {'command': command_line(), 'bags': list(args.bags)},
                               progress=off.progress, device=off.device,
                               cuda_graph=off.cuda_graph)
        policy.save(off.out)
    except ValueError as e:
        raise CliError(str(e)) from None
    print(f'# wrote {off.out}; evaluate with: gyre eval --ckpt {off.out}')
    return 0


def cmd_loop(args) -> int:
    from gyre_trainer.configs import LoopConfig, TD3Config
    from gyre_trainer.training.loop import run_loop
    cfg = build(LoopConfig, args, out=args.out)
    td3 = build(TD3Config, args)
    try:
        spec = observation_spec(args, cfg.preset)
    except ValueError as e:
        raise CliError(str(e)) from None
    run_loop(cfg, spec, td3)
    print(f'# per-iteration results in {args.out}/loop.json')
    return 0


TD3_TITLE = 'TD3 hyperparameters (TD3Config; paper values by default)'


def add_parsers(sub, presets: list[str], kinds: list[str]) -> None:
    from gyre_trainer.configs import LoopConfig, OfflineConfig, RunConfig, TD3Config
    fmt = HelpFormatter
    t = sub.add_parser('train', help='train TD3 agents (all given combinations, one batch)',
                       formatter_class=fmt,
                       description='Train TD3 agents online, every combination of '
                       '--observation, --memory, --with-params and --seeds as one batch. On '
                       '--resume the run\'s recorded settings are the defaults: give only what '
                       'changes (more --episodes).')
    add_observation_flags(t, many=True)
    t.add_argument('--seeds', nargs='+', type=int_at_least(0), default=None,
                   help='one agent per seed (default: 1)')
    add_config_flag(t)
    again = t.add_mutually_exclusive_group()
    again.add_argument('--resume', action='store_true', help='continue the run in --out with '
                       'its recorded settings (more --episodes extend it; other changed '
                       'settings are refused by name)')
    again.add_argument('--restart', action='store_true', help='start the run in --out again '
                       'from scratch, deleting what it holds')
    t.add_argument('--estimate', action='store_true', help='train nothing: time a few updates '
                   'and env steps of this batch and print the projected wall time')
    t.add_argument('--slice-episodes', type=int_at_least(0), default=0, metavar='N',
                   help='--estimate: also train the batch for N episodes (half warm-up) in a '
                   'scratch folder and project from its rounds')
    add_dataclass_flags(t, RunConfig, required=('out',),
                        title='run (RunConfig: folder, preset, validation, state, devices)')
    add_dataclass_flags(t, TD3Config, skip=TRAIN_ONLY, aliases={'updates_per_step': '--utd'},
                        title=TD3_TITLE)
    t.set_defaults(func=cmd_train)

    o = sub.add_parser('train-offline', help='TD3 / TD3+BC from recorded bags',
                       formatter_class=fmt)
    o.add_argument('--bags', nargs='+', required=True, help='bag dirs or .mcap files')
    add_observation_flags(o, many=False)
    add_config_flag(o)
    add_dataclass_flags(o, OfflineConfig, required=('out',),
                        title='offline training (OfflineConfig)')
    add_dataclass_flags(o, TD3Config, aliases={'updates_per_step': '--utd'}, title=TD3_TITLE)
    o.set_defaults(func=cmd_train_offline)

    lp = sub.add_parser('loop', help='collect (ROS) -> train on recordings -> redeploy',
                        formatter_class=fmt)
    add_observation_flags(lp, many=False)
    add_config_flag(lp)
    add_dataclass_flags(lp, LoopConfig, required=('out',),
                        title='the loop (LoopConfig)')
    add_dataclass_flags(lp, TD3Config, aliases={'updates_per_step': '--utd'}, title=TD3_TITLE)
    lp.set_defaults(func=cmd_loop)
