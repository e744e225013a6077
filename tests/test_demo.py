"""`gyre demo`, the README's main job, end to end, in the ROS domain the user chose; how the
ROS commands pick their domain."""
from __future__ import annotations

import subprocess
import sys

import pytest

from gyre_trainer.cli.common import CliError, use_domain
from gyre_trainer.closed_loop import ros_env


def test_ros_env_uses_the_exported_domain_then_an_explicit_one(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '42')
    assert ros_env()['ROS_DOMAIN_ID'] == '42'
    assert ros_env(7)['ROS_DOMAIN_ID'] == '7'
    assert ros_env()['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    monkeypatch.delenv('ROS_DOMAIN_ID')
    assert 1 <= int(ros_env()['ROS_DOMAIN_ID']) <= 100  # none exported: one of our own


def test_a_bad_exported_domain_is_named(monkeypatch):
    class Args:
        domain_id = None
    monkeypatch.setenv('ROS_DOMAIN_ID', 'abc')
    with pytest.raises(CliError, match="ROS_DOMAIN_ID='abc' is not an integer"):
        use_domain(Args())
    monkeypatch.setenv('ROS_DOMAIN_ID', '300')
    with pytest.raises(CliError, match='ROS_DOMAIN_ID 300: a ROS 2 domain id is 0 to 101'):
        use_domain(Args())


@pytest.mark.ros
def test_demo_runs_its_episodes_in_the_chosen_domain(tmp_path, test_domain, listener_factory):
    domain = 1 + (test_domain + 50) % 100  # not the exported one: --domain-id must win
    listener = listener_factory(domain=domain)
    r = subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', 'demo', '--episodes', '1',
                        '--domain-id', str(domain), '--workdir', str(tmp_path / 'work'),
                        '--rerun', str(tmp_path / 'demo.rrd')],
                       capture_output=True, text=True, env=ros_env(), timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert '/1 episodes succeeded' in r.stdout, r.stdout
    assert (tmp_path / 'demo.rrd').stat().st_size > 10_000
    assert listener.wait_for_odom('', 800, timeout=5) >= 800  # it saw the demo's episode
