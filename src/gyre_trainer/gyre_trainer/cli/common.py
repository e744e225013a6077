"""What the command families share: errors, value checks, output paths, labels."""
from __future__ import annotations

import argparse
import os
import shlex
import sys


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in the help, except where there is none to show (None: not given; False: a
    switch) or the help text gives it itself."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or action.default is False or \
                '%(default)' in (action.help or '') or \
                action.default is argparse.SUPPRESS:
            return action.help or ''
        return super()._get_help_string(action)


class CliError(Exception):
    """A bad command-line value or input file: printed as `gyre: error: ...`, exit 2."""


FLOW_HELP = ("the flow: double_gyre, or a CF NetCDF / Zarr file of u, v over (time, y, x) "
             "(gyre flow check FILE tells whether gyre can read it)")


def load_flow_arg(spec: str, flag: str = '--flow'):
    """The Flow of a --flow value; a bad file is a CliError naming it."""
    from gyre_sim.flows import load_flow  # noqa: PLC0415 - numpy (and xarray for files)
    try:
        return load_flow(spec)
    except (ValueError, OSError, ImportError) as e:
        raise CliError(f'{flag} {spec}: {e}') from None


def command_line() -> str:
    return 'gyre ' + ' '.join(shlex.quote(a) for a in sys.argv[1:])


def int_at_least(low: int):
    """argparse type: an integer >= low (the message names the bound)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if value < low:
            raise argparse.ArgumentTypeError(f'{value} must be >= {low}')
        return value
    parse.__name__ = f'integer >= {low}'
    return parse


def int_between(low: int, high: int):
    def parse(text: str) -> int:
        value = int_at_least(low)(text)
        if value > high:
            raise argparse.ArgumentTypeError(f'{value} must be <= {high}')
        return value
    parse.__name__ = f'integer in [{low}, {high}]'
    return parse


def float_at_least(low: float, strict: bool = False):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        if not (value > low if strict else value >= low) or value != value:
            raise argparse.ArgumentTypeError(f'{value} must be {">" if strict else ">="} {low}')
        return value
    parse.__name__ = f'number {">" if strict else ">="} {low}'
    return parse


def output_file(path: str, option: str, suffix: str | None = None) -> str:
    """Check, before any work, that an output file can be written: its folder exists and
    its name ends in suffix."""
    if suffix and not path.endswith(suffix):
        raise CliError(f'{option} {path}: the file name must end in {suffix}')
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise CliError(f'{option} {path}: directory {parent} does not exist')
    if not os.access(parent, os.W_OK):
        raise CliError(f'{option} {path}: directory {parent} is not writable')
    return path


def distinct_labels(paths: list[str]) -> list[str]:
    """The shortest trailing parts of the paths that tell them apart: run/a/best.pt and
    run/b/best.pt -> a/best.pt, b/best.pt (the same path twice keeps its full form)."""
    parts = [os.path.normpath(p).split(os.sep) for p in paths]
    for n in range(1, max((len(q) for q in parts), default=1) + 1):
        labels = [os.path.join(*q[-n:]) for q in parts]
        if len(set(labels)) == len(labels):
            return labels
    return [os.path.normpath(p) for p in paths]


def add_device_flags(parser, graph: bool = True, default: str = 'auto',
                     what: str = 'the networks, replay rings and updates') -> None:
    """--device (and --no-cuda-graph) of the commands that run networks."""
    parser.add_argument('--device', default=default, metavar='{auto,cpu,cuda[:N]}',
                        help=f'torch device of {what}; auto: the GPU when torch sees one, '
                        'else the CPU. The envs step in numpy on the CPU')
    if graph:
        parser.add_argument('--no-cuda-graph', action='store_true',
                            help='on CUDA, run the update eagerly instead of replaying it as a '
                            'CUDA graph')


def add_domain_flag(parser) -> None:
    parser.add_argument('--domain-id', type=int_between(0, 101), metavar='N',
                        help='ROS_DOMAIN_ID of the nodes it starts (default: the exported '
                        'ROS_DOMAIN_ID, else one picked by process id); discovery stays on '
                        'this machine either way')


def use_domain(args) -> None:
    """--domain-id for every node the command starts (exported, so ros_env takes it); an
    exported ROS_DOMAIN_ID that ROS would refuse is named here, not deep in a node."""
    from gyre_trainer.closed_loop import domain_from_environment  # noqa: PLC0415
    if getattr(args, 'domain_id', None) is not None:
        os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    try:
        domain_from_environment()
    except ValueError as e:
        raise CliError(str(e)) from None
