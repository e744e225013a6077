"""Faults of peers and inputs, against the real executables: garbage bytes on every
subscribed topic, reset storms, a silent or NaN or second policy, a killed recording and its
repair, corrupt and NaN recordings, incompatible resumes, bad checkpoints. No node stalls or
dies; bad data never reaches a transition or a checkpoint; every refusal names its cause."""
from __future__ import annotations

import json
import math
import os
import pickle
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import torch
from geometry_msgs.msg import TwistStamped
from rclpy.serialization import serialize_message

from gyre_agent.base_node import LATCHED_QOS, READINGS_QOS, topic_class
from gyre_agent.contract import codec, topics
from gyre_agent.observations import ObservationSpec
from gyre_agent.policy import CheckpointError, Policy
from gyre_sim.simulator import SimConfig, Simulator
from gyre_trainer.closed_loop import node_command, processes
from gyre_trainer.data.dataset import build_transitions
from gyre_trainer.data.mcap import BagError, read_messages

pytestmark = pytest.mark.ros


def gyre(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=timeout)


def summaries(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def wait_exit(proc, timeout: float) -> int | None:
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        return None


POLICY_TOPICS = ('odom', 'flow/velocity', 'goal_pose', 'episode')


def test_garbage_on_every_subscribed_topic(tmp_path, ros_domain, listener_factory):
    """Random bytes on cmd_vel/stamped (read by sim_node) and on odom, flow/velocity,
    goal_pose and episode (read by policy_node), all through the run: both nodes live, the
    episodes complete, the drops are counted."""
    _, env = ros_domain
    listener = listener_factory(namespaces=())  # its one odom subscription is the gate below
    summary = tmp_path / 'summary.jsonl'
    # wait_subscribers 2: the policy and the gate. Each topic is discovered on its own, and the
    # two short episodes (0.3 s on an idle machine) can end before a garbage publisher is
    # matched, so the gate opens only once every garbage publisher has its reader.
    sim = node_command('gyre_sim.sim_node', params={'episodes': 2, 'horizon': 150, 'seed': 3,
                                                    'wait_subscribers': 2,
                                                    'summary_path': str(summary)})
    pol = node_command('gyre_agent.policy_node', ['--controller', 'flow_compensating'])
    names = [topics.CMD_STAMPED, topics.ODOM, 'flow/velocity', topics.GOAL, topics.EPISODE]
    pubs = [listener.node.create_publisher(topic_class(n), n, LATCHED_QOS if n in (
        topics.GOAL, topics.EPISODE) else READINGS_QOS) for n in names]
    rng = np.random.default_rng(0)
    stop_flag = threading.Event()

    def inject():
        while not stop_flag.is_set():
            for pub in pubs:
                pub.publish(rng.bytes(int(rng.integers(0, 200))))
            time.sleep(0.005)

    with processes([pol, sim], env, tmp_path / 'logs') as procs:
        thread = threading.Thread(target=inject, daemon=True)
        thread.start()
        unmatched = listener.wait_for_readers(pubs, 60)
        assert not unmatched, f'no reader discovered for {unmatched}'
        # a matched reader may still get its first garbage after the two short episodes
        # ended (seen under a loaded 4-worker run): the gate opens once policy_node has
        # logged a drop on every topic it reads
        policy_log = tmp_path / 'logs' / '0_gyre_agent.policy_node.log'
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not all(
                f'{t}: dropped a message' in policy_log.read_text() for t in POLICY_TOPICS):
            time.sleep(0.05)
        # raw: the gate also receives the garbage on odom and must not deserialise it
        listener.node.create_subscription(topic_class(topics.ODOM), topics.ODOM,
                                          lambda m: None, READINGS_QOS, raw=True)
        rc = wait_exit(procs[1], 120)
        stop_flag.set()
        thread.join(2)
        assert rc == 0, (tmp_path / 'logs' / '1_gyre_sim.sim_node.log').read_text()[-3000:]
        assert procs[0].poll() is None  # policy_node still alive
    rows = summaries(summary)
    assert len(rows) == 2 and all('aborted' not in r for r in rows)
    assert sum(r['undecodable'].get('cmd_vel/stamped', 0) for r in rows) > 0
    logs = ''.join(p.read_text() for p in (tmp_path / 'logs').glob('*.log'))
    assert 'Traceback' not in logs
    policy = (tmp_path / 'logs' / '0_gyre_agent.policy_node.log').read_text()
    for topic in POLICY_TOPICS:
        assert f'{topic}: dropped a message' in policy, topic


def test_reset_storm_at_horizon_3(tmp_path, ros_domain, listener_factory):
    """60 resets as fast as the service answers, with 3-step episodes: the loop still
    finishes its episodes (readings of episodes cut short are dropped, never waited for)."""
    from std_srvs.srv import Trigger
    _, env = ros_domain
    listener = listener_factory()
    summary = tmp_path / 'summary.jsonl'
    episodes = 1000
    sim = node_command('gyre_sim.sim_node', params={'episodes': episodes, 'horizon': 3,
                                                    'lockstep_resend': 0.3,
                                                    'summary_path': str(summary)})
    pol = node_command('gyre_agent.policy_node', ['--controller', 'straight'])
    client = listener.node.create_client(Trigger, '/reset')
    resets = 0
    with processes([pol, sim], env, tmp_path / 'logs') as procs:
        assert client.wait_for_service(timeout_sec=30)
        deadline = time.monotonic() + 60
        while resets < 60 and time.monotonic() < deadline and procs[1].poll() is None:
            fut = client.call_async(Trigger.Request())
            end = time.monotonic() + 5
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.0005)
            resets += bool(fut.done() and fut.result().success)
        rc = wait_exit(procs[1], 120)
        assert rc == 0, (tmp_path / 'logs' / '1_gyre_sim.sim_node.log').read_text()[-3000:]
    assert resets >= 50
    rows = summaries(summary)
    complete = [r for r in rows if 'aborted' not in r]
    assert len(complete) == episodes and all(r['steps'] == 3 for r in complete)
    assert sum(r.get('aborted') == 'reset service' for r in rows) == resets


def test_a_silent_policy_is_reported_and_times_out(tmp_path, ros_domain, listener_factory):
    _, env = ros_domain
    listener = listener_factory()
    listener.node.create_publisher(TwistStamped, topics.CMD_STAMPED, READINGS_QOS)  # mute
    summary = tmp_path / 'summary.jsonl'
    sim = node_command('gyre_sim.sim_node', params={
        'episodes': 1, 'horizon': 50, 'lockstep_resend': 0.5, 'lockstep_timeout': 3.0,
        'summary_path': str(summary)})
    with processes([sim], env, tmp_path / 'logs') as procs:
        assert wait_exit(procs[0], 60) == 0
    (row,) = summaries(summary)
    assert 'no valid answer on cmd_vel/stamped' in row['aborted'] and row['steps'] == 0
    log = (tmp_path / 'logs' / '0_gyre_sim.sim_node.log').read_text()
    assert 'waiting' in log and 'for the answer on cmd_vel/stamped to stamp' in log


def test_a_nan_policy_is_rejected_counted_and_times_out(tmp_path, ros_domain, listener_factory):
    _, env = ros_domain
    listener = listener_factory()
    pub = listener.node.create_publisher(TwistStamped, topics.CMD_STAMPED, READINGS_QOS)
    enc = codec.Encoder()
    answered = set()

    def answer_nan():
        while not stop_flag.is_set():
            with listener.lock:
                stamps = [s for s, _, _ in listener.odom['']]
            for ns in stamps:
                if ns not in answered:
                    answered.add(ns)
                    pub.publish(enc.twist_stamped(ns, np.array([math.nan, 0.0])))
            time.sleep(0.01)

    stop_flag = threading.Event()
    summary = tmp_path / 'summary.jsonl'
    sim = node_command('gyre_sim.sim_node', params={
        'episodes': 1, 'horizon': 50, 'lockstep_resend': 0.5, 'lockstep_timeout': 3.0,
        'wait_subscribers': 1, 'summary_path': str(summary)})
    thread = threading.Thread(target=answer_nan, daemon=True)
    thread.start()
    try:
        with processes([sim], env, tmp_path / 'logs') as procs:
            assert wait_exit(procs[0], 60) == 0
    finally:
        stop_flag.set()
    (row,) = summaries(summary)
    assert row['rejected_nonfinite'] >= 1 and 'aborted' in row and row['steps'] == 0


def test_two_answering_policies_are_named(tmp_path, ros_domain):
    """policy_2 is stalled in bursts (SIGSTOP / SIGCONT), so its answers come many steps late,
    as a second policy starved of CPU does: they are still duplicates, and both are named."""
    _, env = ros_domain
    summary = tmp_path / 'summary.jsonl'
    pols = [node_command('gyre_agent.policy_node', ['--controller', 'straight'],
                         ros_args=['-r', f'__node:=policy_{i}']) for i in (1, 2)]
    sim = node_command('gyre_sim.sim_node', params={
        'episodes': 1, 'horizon': 200, 'wait_subscribers': 2, 'summary_path': str(summary)})
    with processes([*pols, sim], env, tmp_path / 'logs') as procs:
        deadline = time.monotonic() + 90
        while procs[2].poll() is None and time.monotonic() < deadline:
            procs[1].send_signal(signal.SIGSTOP)
            time.sleep(0.05)
            procs[1].send_signal(signal.SIGCONT)
            time.sleep(0.02)
        assert wait_exit(procs[2], 30) == 0
    (row,) = summaries(summary)
    assert row['command_publishers'] == ['/policy_1', '/policy_2']
    assert row['duplicate'] > 0
    log = (tmp_path / 'logs' / '2_gyre_sim.sim_node.log').read_text()
    assert 'more than one node answers' in log and '/policy_1' in log and '/policy_2' in log


def test_a_killed_recording_is_repaired_into_a_standard_bag(tmp_path, ros_domain):
    from rosbags.rosbag2 import Reader
    _, env = ros_domain
    bag = tmp_path / 'bag'
    sim = node_command('gyre_sim.sim_node', params={'episodes': 3, 'horizon': 200,
                                                    'wait_subscribers': 2})
    pol = node_command('gyre_agent.policy_node', ['--controller', 'straight'])
    rec = node_command('gyre_trainer.data.recorder_node', ['--out', str(bag)])
    with processes([rec, pol, sim], env, tmp_path / 'logs') as procs:
        assert wait_exit(procs[2], 120) == 0
        time.sleep(1.0)
        procs[0].send_signal(signal.SIGKILL)
        procs[0].wait(10)
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(Exception):
        with Reader(bag) as r:
            list(r.messages())
    r = gyre('bag', 'repair', bag, '--out', tmp_path / 'fixed', env=env)
    assert r.returncode == 0, r.stderr
    with Reader(tmp_path / 'fixed') as reader:
        counts = {}
        for conn, _, _ in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts['/odom'] == 3 * 201 and counts['/cmd_vel/applied'] == 3 * 200
    again = gyre('bag', 'repair', bag, '--out', tmp_path / 'fixed', env=env)
    assert again.returncode == 2 and 'exists' in again.stderr


def _record(tmp_path, nan_at: int | None = None, episodes: int = 2, horizon: int = 40):
    """A recording of the simulator's own messages written by the recorder's BagSink, with
    a NaN written into one odom message's x when asked."""
    from gyre_trainer.data.recorder_node import BagSink
    sim = Simulator(SimConfig(seed=5, horizon=horizon, episodes=episodes))
    enc = codec.Encoder()
    sink = BagSink(tmp_path / 'bag')
    t, step = [0], 0

    def write(name, data):
        t[0] += 1
        sink.write('/' + name.lstrip('/'), topics.topic(name).msg_type, t[0], data)

    def readings():
        nonlocal step
        for name, data in sim.reading_messages(enc):
            if name == topics.ODOM and step == nan_at:
                pos = sim.readings().position[0].copy()
                pos[0] = math.nan
                data = enc.odom(sim.stamp_ns, pos, sim.ground_velocity())
            write(name, data)
        step += 1

    for _ in range(episodes):
        sim.begin_episode()
        for name, msg in sim.episode_messages():
            write(name, bytes(serialize_message(msg)))
        readings()
        for _ in range(horizon):
            ns = sim.stamp_ns
            res = sim.step(np.array([0.1, -0.05]))
            write(topics.CMD_APPLIED, enc.twist_stamped(ns, res.applied))
            readings()
        sink.flush()
    sink.close()
    return tmp_path / 'bag'


def test_a_nan_in_a_recording_skips_its_episode_and_never_reaches_a_checkpoint(tmp_path):
    bag = _record(tmp_path, nan_at=7)
    spec = ObservationSpec('velocity_history', 3)
    with pytest.warns(UserWarning, match='non-finite odom at stamp'):
        (trans,), report = build_transitions(read_messages([bag]), [spec])
    assert report['episodes_complete'] == 1 and 'non-finite odom' in \
        report['skipped'][0]['reason']
    assert np.isfinite(trans.obs).all() and len(trans) == 40
    out = tmp_path / 'p.pt'
    r = gyre('train-offline', '--bags', bag, '--observation', 'velocity_history', '--memory',
             3, '--updates', 50, '--hidden', 16, '--batch-size', 16, '--no-progress',
             '--out', out)
    assert r.returncode == 0, r.stderr
    assert '(1 skipped)' in r.stdout
    Policy.load(out)  # finite by construction: load validates it


def test_corrupt_chunks_and_records_are_refused_by_name(tmp_path):
    bag = _record(tmp_path)
    mcap = next(bag.glob('*.mcap'))
    data = bytearray(mcap.read_bytes())
    for i in range(2000, 2400):  # 400 flipped bytes inside the first chunk
        data[i] ^= 0x5A
    flipped = tmp_path / 'flipped.mcap'
    flipped.write_bytes(bytes(data))
    with pytest.raises(BagError, match='fails its CRC check'):
        list(read_messages([flipped]))
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'\x89MCAP0\r\n' + np.random.default_rng(0).bytes(5000))
    with pytest.raises(BagError, match='junk.mcap'):
        list(read_messages([junk]))


def _tiny_run(cli, tmp_path, *extra, episodes=8):
    return cli('train', '--observation', 'naive', '--episodes', episodes,
               '--warmup-episodes', 4, '--envs-per-agent', 4, '--hidden', 8, '--batch-size', 8,
               '--eval-every', 0, '--checkpoint-minutes', 0, '--no-progress', '--out',
               tmp_path / 'run', *extra)


def test_incompatible_resumes_are_refused_and_more_episodes_allowed(tmp_path, cli):
    assert _tiny_run(cli, tmp_path).returncode == 0
    r = _tiny_run(cli, tmp_path, '--resume', '--preset', 'paper-literal')
    assert r.returncode == 2 and "--preset 'paper-literal' (the run has 'paper')" in r.stderr
    r = _tiny_run(cli, tmp_path, '--resume', '--hidden', 16)
    assert r.returncode == 2 and '--hidden 16 (the run has 8)' in r.stderr
    r = _tiny_run(cli, tmp_path, '--resume', '--utd', 0.5)
    assert r.returncode == 2 and '--updates-per-step 0.5 (the run has 0.25)' in r.stderr
    r = _tiny_run(cli, tmp_path, '--resume', episodes=12)
    assert r.returncode == 0 and 'extending the run from 8 to 12 episodes' in r.stderr
    lines = (tmp_path / 'run' / 'naive_s1' / 'metrics.jsonl').read_text().splitlines()
    assert [json.loads(x)['episode'] for x in lines] == list(range(12))
    assert 'Traceback' not in r.stderr


def test_a_run_stopped_before_its_first_save_can_be_restarted(tmp_path, cli):
    (tmp_path / 'run' / 'naive_s1').mkdir(parents=True)
    (tmp_path / 'run' / 'run.json').write_text('{}')
    r = _tiny_run(cli, tmp_path, '--resume')
    assert r.returncode == 2 and '--restart' in r.stderr
    r = _tiny_run(cli, tmp_path)
    assert r.returncode == 2 and '--restart' in r.stderr and '--resume' in r.stderr
    r = _tiny_run(cli, tmp_path, '--restart')
    assert r.returncode == 0, r.stderr


class Boom:
    def __reduce__(self):
        return (os.system, ('echo pwned > /dev/null',))


def test_bad_checkpoints_and_train_states_are_refused_by_name(tmp_path, ros_domain, cli):
    _, env = ros_domain
    empty = tmp_path / 'empty.pt'
    empty.write_bytes(b'')
    with pytest.raises(CheckpointError, match='empty.pt: the file is empty'):
        Policy.load(empty)
    r = cli('eval', '--ckpt', empty, '--episodes', 2)
    assert r.returncode == 2 and 'the file is empty' in r.stderr
    evil = tmp_path / 'evil.pt'
    torch.save({'format': 'gyre.policy/1', 'x': Boom()}, evil)
    with pytest.raises(CheckpointError, match='unsupported GLOBAL posix.system'):
        Policy.load(evil)
    good = Policy.load('checkpoints/velhist.pt').to_checkpoint()
    good['actor_state_dict']['net.0.weight'][0, 0] = float('nan')
    nan = tmp_path / 'nan.pt'
    torch.save(good, nan)
    with pytest.raises(CheckpointError, match='net.0.weight holds 1 non-finite'):
        Policy.load(nan)
    good = Policy.load('checkpoints/velhist.pt').to_checkpoint()
    good['obs_scale'][0] = 0.0
    zero = tmp_path / 'zero.pt'
    torch.save(good, zero)
    with pytest.raises(CheckpointError, match='obs_scale must be positive'):
        Policy.load(zero)
    good = Policy.load('checkpoints/velhist.pt').to_checkpoint()
    good['action_limit'] = 5.0
    fast = tmp_path / 'fast.pt'
    torch.save(good, fast)
    with pytest.raises(CheckpointError, match="action limit 5.0 m/s is not the contract"):
        Policy.load(fast)
    r = subprocess.run(node_command('gyre_agent.policy_node', ['--ckpt', str(empty)]),
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'the file is empty' in r.stderr
    assert _tiny_run(cli, tmp_path).returncode == 0
    torch.save({'state': Boom()}, tmp_path / 'run' / 'train_state.pt')
    r = _tiny_run(cli, tmp_path, '--resume')
    assert r.returncode == 2 and 'train_state.pt' in r.stderr and 'posix.system' in r.stderr
    assert 'Traceback' not in r.stderr
    (tmp_path / 'run' / 'train_state.pt').write_bytes(pickle.dumps(Boom()))
    r = _tiny_run(cli, tmp_path, '--resume')
    assert r.returncode == 2 and 'train_state.pt' in r.stderr and 'Traceback' not in r.stderr
    literal = cli('eval', '--ckpt', 'checkpoints/velhist_literal.pt', '--episodes', 2)
    assert literal.returncode == 0  # blind: no parameter to misread under the other preset
