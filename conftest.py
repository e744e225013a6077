"""Test-wide settings: one torch thread per test process (the suite runs several processes
at once on a 2-core machine, and oversubscribed OpenMP threads slow everything down), no
rerun telemetry; every test not marked slow or ros is a unit test (`pytest -m unit`); the
longest files first."""
import os
import pathlib
import sys

import pytest

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('RERUN_TELEMETRY_ENABLED', 'false')
os.environ.setdefault('TELEMETRY_ENABLED', 'false')

import torch  # noqa: E402

torch.set_num_threads(1)

# test-only helpers (tests/rrd_reader.py) for the unit tests beside the packages too
sys.path.insert(0, str(pathlib.Path(__file__).parent / 'tests'))


LONGEST_FIRST = ('tests/test_experiment.py', 'tests/test_cluster.py', 'tests/test_faults.py',
                 'tests/test_faults_round2.py', 'src/gyre_trainer/test/test_train.py',
                 'tests/test_recording.py', 'tests/test_ros_nodes.py', 'tests/test_flows_cli.py',
                 'tests/test_rerun_views.py')
"""Files that take 80-220 s in the suite (docs/performance.md, Test suite): pytest-xdist
hands out files in collection order (--dist loadfile), so these start first and the short
ones fill the gaps, instead of one of these starting last while the other workers idle."""


def pytest_collection_modifyitems(items):
    for item in items:
        if not any(item.get_closest_marker(m) for m in ('slow', 'ros')):
            item.add_marker(pytest.mark.unit)
    rank = {f: i for i, f in enumerate(LONGEST_FIRST)}
    # a stable sort: tests keep their order within a file
    items.sort(key=lambda item: rank.get(item.nodeid.split('::')[0], len(rank)))


@pytest.fixture
def cli(capsys):
    """`gyre ARGS` in this test's process, as a subprocess.CompletedProcess (returncode,
    stdout, stderr): no interpreter and torch to start per call (2 s each here). For commands
    that need no process of their own: refusals, short runs; not signals or ROS nodes. What
    main() sets process-wide (the SIGTERM handler, torch threads) is put back after."""
    import signal
    import subprocess

    from gyre_trainer.cli import main

    def run(*args) -> subprocess.CompletedProcess:
        argv = [str(a) for a in args]
        handler, threads = signal.getsignal(signal.SIGTERM), torch.get_num_threads()
        capsys.readouterr()
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse's refusals
            rc = e.code
        finally:
            signal.signal(signal.SIGTERM, handler)
            torch.set_num_threads(threads)
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(['gyre', *argv], rc, out, err)
    return run
