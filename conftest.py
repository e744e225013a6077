"""Test-wide settings: one torch thread per test process (the suite runs several processes
at once on a 2-core machine, and oversubscribed OpenMP threads slow everything down), no
rerun telemetry; every test not marked slow or ros is a unit test (`pytest -m unit`)."""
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


def pytest_collection_modifyitems(items):
    for item in items:
        if not any(item.get_closest_marker(m) for m in ('slow', 'ros')):
            item.add_marker(pytest.mark.unit)
