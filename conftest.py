"""Test-wide settings: one torch thread per test process (the suite runs several processes
at once on a 2-core machine, and oversubscribed OpenMP threads slow everything down), no
rerun telemetry."""
import os

os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('RERUN_TELEMETRY_ENABLED', 'false')
os.environ.setdefault('TELEMETRY_ENABLED', 'false')

import torch  # noqa: E402

torch.set_num_threads(1)
