"""The `gyre` command: one module per command family (evaluate, train, experiment, data,
convert, bench, demo); this module assembles the parser and runs a command."""
from __future__ import annotations

import argparse
import os
import signal
import sys

from gyre_trainer.cli.common import CliError, distinct_labels  # noqa: F401 - public
from gyre_trainer.closed_loop import ClosedLoopError


def build_parser() -> argparse.ArgumentParser:
    from gyre_agent.observations import kinds
    from gyre_sim.episodes import PRESETS
    from gyre_trainer.cli import bench, convert, data, demo, evaluate, experiment, train
    presets = sorted(PRESETS)
    p = argparse.ArgumentParser(prog='gyre', description='Flow-aware navigation in a double '
                                'gyre: train, evaluate, benchmark, demo.')
    sub = p.add_subparsers(dest='cmd', required=True)
    evaluate.add_parsers(sub, presets)
    train.add_parsers(sub, presets, list(kinds()))
    experiment.add_parsers(sub, presets)
    data.add_parsers(sub)
    convert.add_parsers(sub, presets, list(kinds()))
    bench.add_parsers(sub)
    demo.add_parsers(sub, presets)
    return p


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse; a --config file (gyre train) sets the defaults of the flags it names, and the
    command line is parsed again over them, so flags override the file."""
    from gyre_trainer.cli.flags import load_config_file
    parser = build_parser()
    args = parser.parse_args(argv)
    sub = getattr(args, 'config_parser', None)
    if sub is not None and args.config:
        try:
            values = load_config_file(args.config)
        except ValueError as e:
            parser.exit(2, f'gyre: error: {e}\n')
        dests = {a.dest for a in sub._actions} - {'help', 'config', 'out', 'resume'}
        unknown = sorted(set(values) - dests)
        if unknown:
            parser.exit(2, f'gyre: error: config file {args.config}: unknown settings '
                        f'{unknown}\n')
        sub.set_defaults(**values)
        args = parser.parse_args(argv)
    return args


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would raise KeyboardInterrupt."""


def _raise_terminated(signum: int, frame) -> None:
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault('RERUN_TELEMETRY_ENABLED', 'false')  # as gyre_sim.viz.disable_analytics
    os.environ.setdefault('TELEMETRY_ENABLED', 'false')
    args = parse(argv)
    # kill, docker stop and timeout send SIGTERM: stop as Ctrl-C does (logs flushed, child
    # nodes stopped) rather than die mid-write. A background job of a script ignores SIGINT
    # (POSIX), so SIGTERM is how such a run is stopped.
    try:
        signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread (main() called from a test's thread)
        pass
    try:
        return args.func(args)
    except CliError as e:
        print(f'gyre: error: {e}', file=sys.stderr)
        return 2
    except Terminated:
        print(f'gyre {args.cmd}: terminated (SIGTERM)', file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:  # Ctrl-C: what was written stays (train, experiment resume)
        print(f'gyre {args.cmd}: interrupted', file=sys.stderr)
        return 130
    except ClosedLoopError as e:  # a node of demo, loop or a ROS benchmark failed
        print(f'gyre {args.cmd}: {e}', file=sys.stderr)
        return 1
