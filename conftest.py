"""Test-wide settings: one torch thread per test process (the suite runs several processes
at once on a 2-core machine, and oversubscribed OpenMP threads slow everything down), no
rerun telemetry; every test not marked slow or ros is a unit test (`pytest -m unit`); the
tests of a module-scoped fixture share one xdist worker."""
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
        # the tests that share a module-scoped fixture (a trained grid, a recording) run in
        # one pytest-xdist worker (--dist loadgroup), so the fixture is built once
        infos = getattr(item, '_fixtureinfo', None)
        for name in (infos.names_closure if infos else ()):
            defs = infos.name2fixturedefs.get(name)
            if defs and defs[-1].scope == 'module':
                item.add_marker(pytest.mark.xdist_group(f'{item.module.__name__}:{name}'))
