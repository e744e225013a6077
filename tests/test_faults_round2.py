"""Faults of the second round (issue 36): well-formed messages with extreme values, peers that
restart, forged future stamps, two writers of one folder, inputs that ask for huge allocations,
a full disk and values outside their physical range. Each test fails on the code before it."""
from __future__ import annotations

import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from std_msgs.msg import String

from gyre_agent.base_node import LATCHED_QOS
from gyre_agent.contract import codec
from gyre_agent.contract.episode import EpisodeInfo
from gyre_agent.policy import CheckpointError, Policy
from gyre_trainer.closed_loop import node_command, processes, stop

ROOT = pathlib.Path(__file__).resolve().parents[1]
DG = (('A', 0.1), ('eps', 0.2), ('omega', 1.0))
"""The double gyre's parameter vector of the episodes these tests build."""


def gyre(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def summaries(path: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def wait_rows(path: pathlib.Path, n: int, timeout: float) -> list[dict]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rows = summaries(path)
        if len(rows) >= n:
            return rows
        time.sleep(0.2)
    return summaries(path)


def good_episode(**change) -> dict:
    info = EpisodeInfo(0, 0, 100_000_000, 800, (0.3, 0.4), (1.0, 0.5), DG,
                       'paper', 3)
    return {**json.loads(info.to_json()), **change}


# ----------------------------------------------------------------------------- messages
@pytest.mark.ros
def test_a_latched_episode_with_infinity_neither_kills_nor_stays_deadly(tmp_path, ros_domain,
                                                                       listener_factory):
    """The probe of the issue: index Infinity (valid for Python's json, not JSON), latched, so
    every node that starts later receives it too."""
    listener = listener_factory()
    pub = listener.node.create_publisher(String, 'episode', LATCHED_QOS)
    text = json.dumps(good_episode()).replace('"index": 0', '"index": Infinity')
    pub.publish(String(data=text))
    pol = node_command('gyre_agent.policy_node', ['--controller', 'straight'])
    viz = node_command('gyre_sim.viz_node', params={'sink': 'save',
                                                    'target': str(tmp_path / 'v.rrd')})

    def readers(n: int) -> None:
        """n nodes subscribed, besides the listener's own subscription to episode (counting
        it, readers(3) could pass before the late node had subscribed, and stop() reached it
        while it was still starting)."""
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() < 1 + n:
            assert time.monotonic() < deadline, f'{n} nodes never subscribed to episode'
            time.sleep(0.1)
        time.sleep(2.0)  # the latched message reaches them

    with processes([pol, viz], ros_domain[1], tmp_path / 'logs') as procs:
        readers(2)
        assert [p.poll() for p in procs] == [None, None], 'a node died of the message'
        late_log = tmp_path / 'logs' / 'late_policy_node.log'
        with open(late_log, 'w') as out:  # stop() SIGABRTs a hung node: its stacks land here
            late = subprocess.Popen(pol, env=ros_domain[1], stdout=out,
                                    stderr=subprocess.STDOUT)
        readers(3)
        assert late.poll() is None, 'a restarted policy_node died of the latched message'
        codes = [stop(p) for p in (*procs, late)]
    assert codes == [0, 0, 0], (codes, late_log.read_text()[-4000:])
    logs = ''.join(p.read_text() for p in (tmp_path / 'logs').glob('*.log'))
    assert 'Traceback' not in logs and 'episode: dropped a message' in logs


def test_a_bag_holding_a_bad_episode_message_is_refused_by_name(tmp_path):
    from gyre_agent.observations import ObservationSpec
    from gyre_trainer.data.dataset import build_transitions
    from gyre_trainer.data.mcap import BagError, BagMessage, typestore
    ts = typestore()
    text = json.dumps(good_episode()).replace('"horizon": 800', '"horizon": 1e400')
    data = ts.serialize_cdr(ts.types['std_msgs/msg/String'](data=text), 'std_msgs/msg/String')
    msgs = [BagMessage('/episode', 1, 'std_msgs/msg/String', bytes(data))]
    with pytest.raises(BagError, match=r'/episode at log time 1: .*horizon'):
        build_transitions(iter(msgs), [ObservationSpec('velocity')])


# ----------------------------------------------------------------------------- peers restart
@pytest.mark.ros
def test_a_restarted_simulator_is_followed(tmp_path, ros_domain):
    """A new simulator counts its stamps from 0 again: the policy answers it (before: it took
    them for resends of what it had answered and stayed silent for good)."""
    env = ros_domain[1]
    summary = tmp_path / 'summary.jsonl'
    pol = node_command('gyre_agent.policy_node', ['--controller', 'straight'])
    sim = node_command('gyre_sim.sim_node', params={
        'episodes': 1, 'horizon': 300, 'summary_path': str(summary),
        'lockstep_timeout': 20.0})
    with processes([pol], env, tmp_path / 'logs') as procs:
        first = subprocess.Popen(node_command('gyre_sim.sim_node', params={
            'episodes': 0, 'horizon': 100000}), env=env, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        time.sleep(8.0)  # the policy answers a few thousand steps of the first one
        first.send_signal(signal.SIGKILL)
        first.wait()
        second = subprocess.run(sim, env=env, capture_output=True, text=True, timeout=120)
        assert second.returncode == 0, second.stderr[-2000:]
        assert procs[0].poll() is None
    (row,) = summaries(summary)
    assert row['steps'] == 300 and 'aborted' not in row, row


@pytest.mark.ros
def test_a_killed_policy_is_replaced_without_a_ghost_warning(tmp_path, ros_domain):
    env = ros_domain[1]
    summary = tmp_path / 'summary.jsonl'
    pol = node_command('gyre_agent.policy_node', ['--controller', 'straight'])
    sim = node_command('gyre_sim.sim_node', params={
        'episodes': 2, 'horizon': 400, 'summary_path': str(summary), 'lockstep_timeout': 30.0})
    with processes([sim], env, tmp_path / 'logs') as procs:
        first = subprocess.Popen(pol, env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while not summaries(summary) and time.monotonic() < deadline:
            time.sleep(0.05)
        first.send_signal(signal.SIGKILL)  # in the second episode
        first.wait()
        second = subprocess.Popen(pol, env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
        try:
            assert procs[0].wait(timeout=90) == 0
        finally:
            stop(second)
    rows = summaries(summary)
    assert len(rows) == 2 and not any('aborted' in r for r in rows), rows
    log = next((tmp_path / 'logs').glob('*sim_node*.log')).read_text()
    assert 'more than one node answers' not in log  # the killed one's ghost does not count


# ----------------------------------------------------------------------------- stamps
@pytest.mark.ros
def test_forged_future_readings_do_not_stall_the_lockstep_loop(tmp_path, ros_domain,
                                                               listener_factory):
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    listener = listener_factory()
    odom = listener.publisher(Odometry, 'odom')
    flow = listener.publisher(Vector3Stamped, 'flow/velocity')
    summary = tmp_path / 'summary.jsonl'
    pol = node_command('gyre_agent.policy_node', ['--controller', 'flow_compensating'])
    sim = node_command('gyre_sim.sim_node', params={
        'episodes': 1, 'horizon': 600, 'summary_path': str(summary), 'lockstep_timeout': 5.0,
        'wait_subscribers': 2})
    with processes([pol, sim], ros_domain[1], tmp_path / 'logs') as procs:
        assert not listener.wait_for_readers([odom, flow], 20)
        assert listener.wait_for_odom('', 50, timeout=60) >= 50
        for ahead in (10, 100, 200):  # future steps of the running episode
            with listener.lock:
                now = listener.odom[''][-1][0]
            ns = now + ahead * 100_000_000
            odom.publish(codec.odom_msg(ns, np.array([1.0, 0.5]), np.zeros(2)))
            flow.publish(codec.sensor_msg(codec.sensor_table.SENSORS['velocity'], ns,
                                          np.zeros(2)))
            time.sleep(0.3)
        assert procs[1].wait(timeout=120) == 0
    (row,) = summaries(summary)
    assert row['steps'] == 600 and 'aborted' not in row, row


def test_the_assembler_stays_bounded_under_a_stream_of_future_stamps():
    from gyre_agent.contract.assembler import ReadingAssembler
    asm = ReadingAssembler(frozenset({'velocity'}), keep=1000)
    info = EpisodeInfo(0, 0, 100_000_000, 800, (0.3, 0.4), (1.0, 0.5), DG,
                       'paper', 3)
    asm.on_episode(info)
    asm.on_goal(0, np.array([1.0, 0.5]))
    rng = np.random.default_rng(0)
    for i in range(100_000):  # forged stamps far past the episode, odom and sensor alike
        ns = int(rng.integers(10**12, 10**18))
        asm.on_odom(ns, np.zeros(2))
        asm.on_sensor('velocity', ns + 1, np.zeros(2))
    assert len(asm.odom) <= 1000 and len(asm.sensed['velocity']) <= 1000
    assert asm.evicted >= 198_000
    t0 = time.perf_counter()
    for k in range(200):  # the real steps still come out, at the usual cost
        ns = k * 100_000_000
        asm.on_odom(ns, np.array([0.3, 0.4]))
        asm.on_sensor('velocity', ns, np.zeros(2))
        assert [s.k for s in asm.pop_ready()] == [k]
    assert (time.perf_counter() - t0) / 200 < 0.01  # no sort of all kept entries per step


def test_an_earlier_episode_begins_a_new_run():
    from gyre_agent.contract.assembler import ReadingAssembler
    asm = ReadingAssembler(frozenset())
    late = EpisodeInfo(7, 10**12, 100_000_000, 800, (0.3, 0.4), (1.0, 0.5), DG,
                       'paper', 3)
    assert not asm.on_episode(late)
    asm.on_odom(10**12 + 5 * 100_000_000, np.zeros(2))
    again = EpisodeInfo(0, 0, 100_000_000, 800, (0.3, 0.4), (1.0, 0.5), DG,
                        'paper', 3)
    assert asm.on_episode(again) and asm.runs == 2 and not asm.odom
    asm.on_odom(0, np.array([0.3, 0.4]))
    assert [s.k for s in asm.pop_ready()] == [0]


# ----------------------------------------------------------------------------- two writers
@pytest.mark.slow
def test_two_writers_of_one_run_folder_are_refused(tmp_path):
    out = tmp_path / 'run'
    args = ['train', '--observation', 'naive', '--seeds', '3', '--episodes', '48',
            '--warmup-episodes', '8', '--hidden', '16', '--batch-size', '32', '--eval-every',
            '0', '--no-progress', '--threads', '1', '--out', out]
    first = subprocess.Popen([sys.executable, '-m', 'gyre_trainer.cli', *map(str, args)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while not (out / 'run.json').exists():
        assert first.poll() is None, first.communicate()
        time.sleep(0.1)
    second = gyre('train', '--out', out, '--resume', '--episodes', '64')
    assert second.returncode == 2 and 'is being written by process' in second.stderr
    assert first.wait(timeout=300) == 0
    episodes = [json.loads(x)['episode'] for x in
                (out / 'naive_s3' / 'metrics.jsonl').read_text().splitlines()]
    assert episodes == list(range(48))  # nothing duplicated


@pytest.mark.ros
def test_two_recorders_of_one_bag_are_refused(tmp_path, ros_domain):
    cmd = node_command('gyre_trainer.data.recorder_node', ['--out', str(tmp_path / 'bag')])
    with processes([cmd], ros_domain[1], tmp_path / 'logs') as procs:
        deadline = time.monotonic() + 30
        while not (tmp_path / 'bag').exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        r = subprocess.run(cmd, env=ros_domain[1], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and 'is being written by process' in r.stderr, r.stderr
        assert 'Traceback' not in r.stderr
        assert stop(procs[0]) == 0
    assert (tmp_path / 'bag' / 'metadata.yaml').exists()


# ----------------------------------------------------------------------------- allocations
LIMITED = '''
import resource, sys, time
resource.setrlimit(resource.RLIMIT_AS, (1536 * 2**20, 1536 * 2**20))
t0 = time.perf_counter()
{body}
print(f'refused in {{time.perf_counter() - t0:.2f}} s')
'''


def run_limited(body: str) -> subprocess.CompletedProcess:
    """body in a fresh interpreter whose address space is capped at 1.5 GiB."""
    return subprocess.run([sys.executable, '-c', LIMITED.format(body=body)],
                          capture_output=True, text=True, timeout=120)


def test_a_checkpoint_declaring_a_huge_actor_is_refused_before_allocating(tmp_path):
    ckpt = Policy.load('velhist.pt').to_checkpoint()
    ckpt['architecture']['hidden'] = [65536, 65536]
    torch.save(ckpt, tmp_path / 'bomb.pt')
    r = run_limited(f'''
from gyre_agent.policy import CheckpointError, Policy
try:
    Policy.load({str(tmp_path / "bomb.pt")!r})
except CheckpointError as e:
    print(e)''')
    assert r.returncode == 0, r.stderr[-1500:]
    assert 'hidden [65536, 65536]: at most 8 layers of 1 to 4096 units' in r.stdout
    ckpt['architecture']['hidden'] = [256, 256, 256]  # within bounds, not what the weights are
    torch.save(ckpt, tmp_path / 'liar.pt')
    with pytest.raises(CheckpointError, match='the declared architecture'):
        Policy.load(tmp_path / 'liar.pt')


def test_a_chunk_that_inflates_past_its_header_is_refused_under_a_memory_limit(tmp_path):
    from backports import zstd
    from gyre_trainer.data.mcap import BagError, _decompress
    bomb = zstd.compress(bytes(512 * 2**20))  # 16 KB that inflate to 512 MiB
    with pytest.raises(BagError, match='inflates to more than 101 bytes, its header says 100'):
        _decompress('zstd', bomb, 100, 'bomb.mcap', 0)
    with pytest.raises(BagError, match='declares 1073741824 bytes uncompressed'):
        _decompress('zstd', bomb, 2**30, 'bomb.mcap', 0)
    (tmp_path / 'bomb.zst').write_bytes(bomb)
    r = run_limited(f'''
from gyre_trainer.data.mcap import BagError, _decompress

try:
    _decompress('zstd', open({str(tmp_path / "bomb.zst")!r}, 'rb').read(), 100, 'b', 0)
except BagError as e:
    print(e)''')
    assert r.returncode == 0 and 'inflates to more than' in r.stdout, r.stderr[-1500:]


def test_a_replay_larger_than_memory_is_refused_by_flag(tmp_path):
    r = gyre('train', '--seeds', 1, 2, 3, '--buffer-size', 100_000_000, '--episodes', 200_000,
             '--out', tmp_path / 'x')
    assert r.returncode == 2 and 'lower --buffer-size' in r.stderr and 'GiB' in r.stderr
    assert not (tmp_path / 'x').exists()


# ----------------------------------------------------------------------------- full disk
def mount_tmpfs(where: pathlib.Path, size: str) -> bool:
    where.mkdir()
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(where)],
                       capture_output=True)
    return r.returncode == 0


@pytest.mark.ros
def test_a_full_disk_stops_the_recorder_with_its_reason(tmp_path, ros_domain):
    disk = tmp_path / 'disk'
    if os.geteuid() != 0 or not mount_tmpfs(disk, '2m'):
        pytest.skip('no small tmpfs can be mounted here (needs root)')
    try:
        cmds = [node_command('gyre_trainer.data.recorder_node', ['--out', str(disk / 'bag')]),
                node_command('gyre_agent.policy_node', ['--controller', 'straight']),
                node_command('gyre_sim.sim_node', params={'episodes': 3,
                                                          'wait_subscribers': 2})]
        with processes(cmds, ros_domain[1], tmp_path / 'logs') as procs:
            assert procs[2].wait(timeout=180) == 0
            assert procs[0].wait(timeout=30) == 1
        log = next((tmp_path / 'logs').glob('*recorder*.log')).read_text()
        assert 'No space left on device' in log and 'gyre bag repair' in log
        assert 'Traceback' not in log
        r = gyre('bag', 'repair', disk / 'bag', '--out', tmp_path / 'repaired')
        assert r.returncode == 0 and 'a complete rosbag2 directory' in r.stdout
    finally:
        subprocess.run(['umount', str(disk)], capture_output=True)


# ----------------------------------------------------------------------------- ranges
def test_physical_ranges_of_the_simulator(tmp_path):
    from gyre_sim.sim_node import TABLE, config_from
    values = {p.name: p.default for p in TABLE}
    for name, value, said in (('A', 1e308, 'outside [0.0, 10.0]'),
                              ('A', float('inf'), 'must be finite'),
                              ('ranges.A', [0.1, 1e308], 'A must lie in [0, 10]'),
                              ('omega', -1.0, 'outside'),
                              ('summary_path', str(tmp_path), 'is a directory')):
        with pytest.raises(ValueError, match=re.escape(said)):
            config_from({**values, name: value})


def test_bad_train_states_are_refused_by_name(tmp_path, cli):
    run = tmp_path / 'run'
    args = ['train', '--observation', 'naive', '--seeds', '3', '--episodes', '16',
            '--warmup-episodes', '8', '--hidden', '16', '--batch-size', '32', '--eval-every',
            '0', '--no-progress', '--threads', '1', '--out', run]
    assert cli(*args).returncode == 0
    good = torch.load(run / 'train_state.pt', weights_only=True)
    lines = (run / 'naive_s3' / 'metrics.jsonl').read_text()
    for change, said in ((lambda s: s.update(round=-5), 'round = -5 is not a count'),
                         (lambda s: s.pop('envs'), "KeyError: 'envs'"),
                         (lambda s: s['td3']['actor'][0].__setitem__((0, 0), float('nan')),
                          'non-finite values in'),
                         (lambda s: s['td3']['actor'].__setitem__(0, torch.zeros(3, 3)),
                          'RuntimeError'),
                         (lambda s: s.update(torch_rng=torch.zeros(3)), 'RNG state')):
        state = {**good, 'td3': {**good['td3'], 'actor': [p.clone() for p in
                                                          good['td3']['actor']]}}
        change(state)
        torch.save(state, run / 'train_state.pt')
        r = cli('train', '--out', run, '--resume', '--episodes', 24, '--no-progress')
        assert r.returncode == 2 and 'train_state.pt: not a usable train state' in r.stderr
        assert said in r.stderr and 'Traceback' not in r.stderr, r.stderr
        assert (run / 'naive_s3' / 'metrics.jsonl').read_text() == lines  # unchanged
