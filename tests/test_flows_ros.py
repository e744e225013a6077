"""A flow file through the ROS stack: sim_node -p flow:=FILE with policy_node in lockstep
over DDS gives the in-process evaluator's return in the same flow, to 1e-9; the episode
record names the flow; a missing file is refused at start, naming it."""
from __future__ import annotations

import subprocess
import sys

import pytest

from gyre_agent.controllers import make_controller
from gyre_trainer.closed_loop import ros_env, run_closed_loop
from gyre_trainer.evaluation import evaluate, seeded_episodes

pytestmark = pytest.mark.ros
xr = pytest.importorskip('xarray')


@pytest.fixture(scope='module')
def current(tmp_path_factory):
    sys.path.insert(0, str(__import__('pathlib').Path(__file__).parent))
    from test_flows_cli import current_field
    return current_field(tmp_path_factory.mktemp('flow') / 'current.nc')


def test_lockstep_in_a_flow_file_equals_the_evaluator(tmp_path, ros_domain, current):
    domain, _ = ros_domain
    rows = run_closed_loop(['--controller', 'flow_compensating'], 1, 5,
                           sim_params={'flow': current}, workdir=str(tmp_path),
                           domain_id=domain, timeout=240)
    ref = evaluate(make_controller('flow_compensating'), pinned=seeded_episodes('paper', 1, 5),
                   flow=current)
    assert rows[0]['flow'] == 'gridded:current.nc'
    assert 'A' not in rows[0] and rows[0]['hits'] == int(ref.hits[0])  # no parameters
    assert rows[0]['return'] == pytest.approx(float(ref.returns[0]), rel=1e-9, abs=1e-9)


def test_a_missing_flow_file_is_refused_at_start(tmp_path, ros_domain):
    domain, _ = ros_domain
    p = subprocess.run([sys.executable, '-m', 'gyre_sim.sim_node', '--ros-args', '-p',
                        f'flow:={tmp_path}/nope.nc'], env=ros_env(domain), capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and 'nope.nc: no such flow file' in p.stderr + p.stdout
    assert 'Traceback' not in p.stderr
