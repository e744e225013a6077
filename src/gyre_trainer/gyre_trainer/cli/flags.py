"""One way from a settings dataclass to flags, help text and a config file.

Every field of a dataclass (gyre_trainer.configs) becomes `--field-name` with the field's type,
its default and its docstring (the string literal under the field) as help; bools become
`--x / --no-x`; a field's metadata may give `choices` (a sequence or a function returning one)
and a `metavar`. A flag's argparse default is None, "not given", so that a `--config` file
(YAML or TOML, keys are field names) can fill it and a resumed run can take its recorded
value; `build` then makes the dataclass, whose __post_init__ checks every range, and names the
flag or the file key of a value it refuses. The observation flags (kind, memory, parameters)
of every command come from `add_observation_flags`.

Chosen over tyro (which CleanRL uses): tyro would generate the whole command from the
dataclasses, but gyre's commands are argparse subcommands with positional arguments, repeated
flags and hand-written checks, and tyro adds three dependencies; this module is about 200 lines
and keeps one parser, one error format (`gyre: error: ...`, exit 2) and `--help` without torch.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import pathlib
import textwrap
import tomllib
from typing import Any, Iterable, Sequence

from gyre_trainer.cli.common import CliError, int_between


@functools.lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """Docstrings of a dataclass's fields (the string literal after each field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and \
                isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) and \
                isinstance(after.value.value, str):
            docs[node.target.id] = ' '.join(after.value.value.split())
    return docs


def flag(name: str) -> str:
    return '--' + name.replace('_', '-')


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _parse_bool(text: str) -> bool:
    if text.lower() in ('true', '1', 'yes'):
        return True
    if text.lower() in ('false', '0', 'no'):
        return False
    raise argparse.ArgumentTypeError(f'{text!r} is not true or false')


def _parse_number(kind: type):
    def parse(text: str):
        try:
            return kind(text)
        except ValueError:
            what = 'an integer' if kind is int else 'a number'
            raise argparse.ArgumentTypeError(f'{text!r} is not {what}') from None
    parse.__name__ = kind.__name__
    return parse


def add_dataclass_flags(parser: argparse.ArgumentParser, cls: type,
                        skip: Iterable[str] = (), aliases: dict[str, str] | None = None,
                        title: str | None = None, required: Iterable[str] = ()) -> list[str]:
    """One flag per field of cls (default None: 'not given'); returns the field names added.
    Fields in `required` are required flags (a run folder, an output file)."""
    group = parser.add_argument_group(title or f'{cls.__name__} (defaults from the dataclass)')
    docs = field_docs(cls)
    aliases = aliases or {}
    required = set(required)
    added = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        names = [flag(f.name)] + ([aliases[f.name]] if f.name in aliases else [])
        default = _default(f)
        shown = '' if f.name in required else f' (default: {default!r})'
        # the dataclass default, not argparse's None ('not given'); '%(default).0s' prints
        # nothing and keeps ArgumentDefaultsHelpFormatter from adding '(default: None)'
        help_text = f'{docs.get(f.name, "")}{shown}%(default).0s'
        kind = str(f.type)
        extra: dict[str, Any] = {}
        choices = f.metadata.get('choices')
        if choices is not None:
            extra['choices'] = tuple(choices() if callable(choices) else choices)
        if kind == 'bool':
            group.add_argument(*names, dest=f.name, default=None,
                               action=argparse.BooleanOptionalAction, help=help_text)
        else:
            if kind.startswith('tuple['):
                extra['nargs'] = '+'
            parse = {'int': _parse_number(int), 'float': _parse_number(float)}.get(
                kind, str)
            if 'choices' not in extra:
                extra['metavar'] = f.metadata.get('metavar', f.name.upper())
            group.add_argument(*names, dest=f.name, type=parse, default=None,
                               required=f.name in required, help=help_text, **extra)
        added.append(f.name)
    return added


def given(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The fields of cls that the command line or a config file set (not None)."""
    out = {}
    for f in dataclasses.fields(cls):
        value = getattr(args, f.name, None)
        if value is not None:
            out[f.name] = tuple(value) if isinstance(value, list) else value
    return out


def source_of(args: argparse.Namespace, name: str) -> str:
    """How to name setting `name` in an error: the flag, or the config file's key."""
    if name in getattr(args, 'from_config', ()):
        return f'config file {args.config}: {name}'
    return flag(name)


def build(cls: type, args: argparse.Namespace, defaults: dict[str, Any] | None = None,
          **fixed: Any) -> Any:
    """cls from the flags and config file given, over `defaults` (e.g. a resumed run's
    recorded settings), with `fixed` values; a refused value names its flag or key."""
    from gyre_trainer.configs import ConfigError  # noqa: PLC0415
    values = {**(defaults or {}), **given(args, cls), **fixed}
    try:
        return cls(**values)
    except ConfigError as e:
        where = source_of(args, e.name) if e.name not in fixed else f'{e.owner}.{e.name}'
        raise CliError(f'{where} {e.value!r}: {e.why}') from None


def add_config_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--config', metavar='FILE', help='YAML or TOML file of settings (the '
                        'flags\' names, with _ or -; sections allowed); flags given on the '
                        'command line override it')
    parser.set_defaults(config_parser=parser)


def load_config_file(path: str) -> dict[str, Any]:
    """Field values from a YAML (.yaml, .yml) or TOML (.toml) file: a flat mapping, or one
    with sections (td3:, run:) whose entries are merged. Keys use field names (learning_rate)
    or flag names (learning-rate)."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise ValueError(f'config file {path}: no such file')
    text = p.read_text()
    try:
        if p.suffix == '.toml':
            data = tomllib.loads(text)
        elif p.suffix in ('.yaml', '.yml'):
            import yaml  # noqa: PLC0415 - only for config files
            data = yaml.safe_load(text) or {}
        else:
            raise ValueError(f'config file {path}: use .yaml, .yml or .toml')
    except (tomllib.TOMLDecodeError, ValueError) as e:
        raise ValueError(f'config file {path}: {e}') from None
    except Exception as e:  # noqa: BLE001 - yaml's own errors
        raise ValueError(f'config file {path}: {type(e).__name__}: {e}') from None
    if not isinstance(data, dict):
        raise ValueError(f'config file {path}: expected a mapping of settings')
    flat: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict):
            flat.update(v)
        else:
            flat[k] = v
    return {str(k).replace('-', '_'): v for k, v in flat.items()}


NOT_FROM_FILE = {'help', 'config', 'resume', 'restart', 'estimate'}


def file_values(path: str, parser: argparse.ArgumentParser) -> dict[str, Any]:
    """A config file's settings for `parser`'s flags, each checked as its flag would be (type,
    range, choices): an unknown key or a bad value names the file and the key."""
    values = load_config_file(path)
    actions = {a.dest: a for a in parser._actions if a.dest not in NOT_FROM_FILE}
    unknown = sorted(set(values) - set(actions))
    if unknown:
        raise ValueError(f'config file {path}: unknown settings {unknown}')
    out = {}
    for key, value in values.items():
        action = actions[key]
        try:
            out[key] = _checked(action, value)
        except (argparse.ArgumentTypeError, ValueError, TypeError) as e:
            raise ValueError(f'config file {path}: {key}: {e}') from None
    return out


def _checked(action: argparse.Action, value: Any) -> Any:
    """value (from YAML or TOML: already a bool, number, string or list) through the flag's
    own parser, so a file meets the flag's checks."""
    if action.nargs == 0:  # --x / --no-x, store_true
        if not isinstance(value, bool):
            raise ValueError(f'{value!r} is not true or false')
        return value
    many = action.nargs in ('+', '*')
    if isinstance(value, list) and not many:
        raise ValueError(f'{value!r}: one value expected')
    items = value if isinstance(value, list) else [value]
    if any(isinstance(x, (dict, list)) for x in items):
        raise ValueError(f'{value!r} is not a plain value')
    parse = action.type or str
    parsed = [parse(str(x)) for x in items]
    if action.choices is not None:
        bad = [x for x in parsed if x not in action.choices]
        if bad:
            raise ValueError(f'{bad[0]!r} is not one of {list(action.choices)}')
    return parsed if many else parsed[0]


# ----------------------------------------------------------------------------- observations


def add_observation_flags(parser: argparse.ArgumentParser, many: bool,
                          default_kind: str = 'velocity_history') -> None:
    """--observation, --memory, --with-params: one observation spec, or with many=True every
    combination of several (gyre train). Defaults are None ('not given'); observation_specs
    fills them."""
    from gyre_agent.contract.constants import MAX_MEMORY  # noqa: PLC0415
    from gyre_agent.observations import MAX_NEIGHBOURS, kinds  # noqa: PLC0415 - numpy only
    g = parser.add_argument_group('observation')
    g.add_argument('--observation', nargs='+' if many else None, choices=list(kinds()),
                   default=None, help=f'observation kind{"s" if many else ""} (default: '
                   f'{default_kind})')
    g.add_argument('--memory', nargs='+' if many else None, type=int_between(1, MAX_MEMORY),
                   default=None, help='memory M of the history kinds, in readings (default: 10)')
    g.add_argument('--neighbours', type=int_between(0, MAX_NEIGHBOURS), default=None,
                   metavar='K', help='in fleets (--fleet): also observe the K nearest '
                   'fleet-mates relative to the robot (default: 0)')
    if many:
        g.add_argument('--with-params', nargs='?', const='yes', default=None,
                       choices=['yes', 'no', 'both'], help='append the global flow parameters '
                       '(both: each agent with and without them; default: no)')
    else:
        g.add_argument('--with-params', action='store_true', default=None,
                       help='append the global flow parameters')
    parser.set_defaults(default_observation=default_kind)


def observation_choices(args: argparse.Namespace) -> tuple[list[str], list[int], list[bool]]:
    """The kinds, memories and with-params values the flags ask for (defaults filled)."""
    kinds = args.observation or [args.default_observation]
    memories = args.memory if args.memory is not None else [10]
    kinds = kinds if isinstance(kinds, list) else [kinds]
    memories = memories if isinstance(memories, list) else [memories]
    params = args.with_params
    flags = {None: [False], False: [False], True: [True], 'no': [False], 'yes': [True],
             'both': [False, True]}[params]
    return kinds, memories, flags


def observation_specs(args: argparse.Namespace, preset: str) -> list:
    """Every ObservationSpec the observation flags combine, under `preset`."""
    from gyre_agent.observations import ObservationSpec  # noqa: PLC0415
    from gyre_sim.episodes import get_preset  # noqa: PLC0415
    observed = get_preset(preset).observed
    kinds, memories, params = observation_choices(args)
    specs = []
    for kind in kinds:
        for memory in memories:
            for with_params in params:
                spec = ObservationSpec(kind, memory, with_params,
                                       observed if with_params else (),
                                       getattr(args, 'neighbours', None) or 0)
                if spec not in specs:
                    specs.append(spec)
    if args.memory is not None and not any(spec.is_history for spec in specs):
        # a memoryless kind takes M = 1 whatever is asked: say so rather than train it
        raise ValueError(f'--memory {" ".join(map(str, memories))}: --observation '
                         f'{" ".join(kinds)} has no memory (only velocity_history and '
                         'vorticity_history keep one)')
    return specs


def observation_spec(args: argparse.Namespace, preset: str):
    """The one ObservationSpec of single-valued observation flags."""
    specs = observation_specs(args, preset)
    return specs[0]


def parse_with_config(parser: argparse.ArgumentParser,
                      argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse; a --config file sets the defaults of the flags it names (each value checked as
    its flag), and the command line is parsed again over them, so flags override the file.
    args.from_config: the settings that came from the file."""
    args = parser.parse_args(argv)
    sub = getattr(args, 'config_parser', None)
    if sub is None or not getattr(args, 'config', None):
        return args
    try:
        values = file_values(args.config, sub)
    except ValueError as e:
        parser.exit(2, f'gyre: error: {e}\n')
    on_line = {k for k, v in vars(args).items() if v is not None}
    sub.set_defaults(**values)
    args = parser.parse_args(argv)
    args.from_config = set(values) - on_line
    return args
