"""`gyre import sb3`: a Stable-Baselines3 TD3 or SAC model trained on the gyre env as a gyre
checkpoint (policy_node and gyre eval then run it)."""
from __future__ import annotations


from gyre_trainer.cli.common import (CliError, HelpFormatter, command_line, int_at_least,
                                     output_file)


def cmd_import(args) -> int:
    from gyre_agent.observations import ObservationSpec
    from gyre_agent.policy import CheckpointError
    from gyre_sim.episodes import get_preset
    from gyre_trainer.interop import import_sb3
    output_file(args.out, '--out', '.pt')
    try:
        observed = get_preset(args.preset).observed if args.with_params else ()
        spec = ObservationSpec(args.observation, args.memory, args.with_params, observed)
        policy = import_sb3(args.model, spec, args.preset, args.normalized, command_line())
        policy.save(args.out)
    except (CheckpointError, ValueError, OSError) as e:
        raise CliError(str(e)) from None
    src = policy.metadata['source']
    print(f"# wrote {args.out}: the {src['algo'].upper()} actor of {args.model} (SB3 "
          f"{src['version']}), {spec.kind} M={spec.memory} with_params={spec.with_params}, "
          f"hidden {list(policy.hidden)}; evaluate with: gyre eval --ckpt {args.out}")
    return 0


def add_parsers(sub, presets: list[str], kinds: list[str]) -> None:
    i = sub.add_parser('import', help='a Stable-Baselines3 TD3 / SAC model as a gyre checkpoint',
                       formatter_class=HelpFormatter)
    i.add_argument('source', choices=['sb3'])
    i.add_argument('model', help='the SB3 model .zip (model.save())')
    i.add_argument('--observation', choices=kinds, default='velocity_history',
                   help='the observation kind of the env it was trained on')
    i.add_argument('--memory', type=int_at_least(1), default=10)
    i.add_argument('--with-params', action='store_true')
    i.add_argument('--preset', choices=presets, default='paper')
    i.add_argument('--normalized', action='store_true',
                   help='the env was made with normalize=True')
    i.add_argument('--out', required=True, help='the checkpoint to write (.pt)')
    i.set_defaults(func=cmd_import)
