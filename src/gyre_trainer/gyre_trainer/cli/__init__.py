"""The `gyre` command: one module per command family (evaluate, train, experiment, data,
convert, bench, demo); this module assembles the parser and runs a command."""
from __future__ import annotations

import argparse
import os
import signal
import sys

from gyre_trainer.cli.common import CliError, distinct_labels  # noqa: F401 - public names
from gyre_trainer.closed_loop import ClosedLoopError


def version() -> str:
    from importlib.metadata import PackageNotFoundError  # noqa: PLC0415
    from importlib.metadata import version as dist_version  # noqa: PLC0415
    try:
        return dist_version('gyre_trainer')
    except PackageNotFoundError:
        return 'unknown (not installed)'


def build_parser() -> argparse.ArgumentParser:
    from gyre_agent.observations import kinds
    from gyre_sim.episodes import PRESETS
    from gyre_trainer.cli import (bench, convert, data, demo, evaluate, experiment, flow,
                                  train)
    presets = sorted(PRESETS)
    p = argparse.ArgumentParser(prog='gyre', description='Flow-aware navigation in a double '
                                'gyre or any flow: train, evaluate, benchmark, demo.')
    p.add_argument('--version', action='version', version=f'gyre {version()}')
    sub = p.add_subparsers(dest='cmd', required=True)
    evaluate.add_parsers(sub, presets)
    train.add_parsers(sub, presets, list(kinds()))
    experiment.add_parsers(sub, presets)
    data.add_parsers(sub)
    convert.add_parsers(sub, presets, list(kinds()))
    bench.add_parsers(sub)
    flow.add_parsers(sub)
    demo.add_parsers(sub, presets)
    return p


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse; a --config file fills the flags it names, flags given override it."""
    from gyre_trainer.cli.flags import parse_with_config
    return parse_with_config(build_parser(), argv)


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
    except BrokenPipeError:  # `gyre eval ... | head`: the reader of the output went away
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error at exit
        print(f'gyre {args.cmd}: its output was closed (broken pipe)', file=sys.stderr)
        return 128 + signal.SIGPIPE
