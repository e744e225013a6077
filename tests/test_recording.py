"""recorder_node + bag datasets: lossless conversion, faults, bad input."""
from __future__ import annotations

import collections
import os
import signal
import time
import warnings

import numpy as np
import pytest

from gyre_agent.controllers import make_controller
from gyre_agent.observations import ObservationSpec
from gyre_sim.env import DoubleGyreNavEnv
from gyre_trainer.data.dataset import build_transitions
from gyre_trainer.data.mcap import BagError, read_messages
from gyre_trainer.closed_loop import node_command, run_closed_loop

pytestmark = pytest.mark.ros

SPECS = [ObservationSpec('velocity_history', 4),
         ObservationSpec('vorticity_history', 3, True, ('eps', 'omega')), ObservationSpec('naive')]


def in_process_transitions(spec, controller, seed, episodes, horizon=800):
    policy_env = DoubleGyreNavEnv(controller.spec, horizon=horizon)
    env = DoubleGyreNavEnv(spec, horizon=horizon)
    out = collections.defaultdict(list)
    for e in range(episodes):
        s = seed if e == 0 else None
        pobs, _ = policy_env.reset(seed=s)
        obs, _ = env.reset(seed=s)
        for _ in range(horizon):
            u = controller.act(pobs[None].astype(np.float32))[0]
            pobs, *_ = policy_env.step(u)
            nobs, r, term, trunc, info = env.step(u)
            out['obs'].append(obs)
            out['action'].append(info['applied_action'])
            out['reward'].append(r)
            out['next_obs'].append(nobs)
            out['truncated'].append(trunc)
            obs = nobs
    return {k: np.array(v) for k, v in out.items()}


def record(tmp_path, episodes=2, seed=5, sim_params=None, horizon=800, recorder_args=()):
    bag = tmp_path / 'bag'
    rec = node_command('gyre_trainer.data.recorder_node', ['--out', str(bag),
                                                           *recorder_args])
    rows = run_closed_loop(['--controller', 'flow_compensating'], episodes, seed,
                           sim_params={'wait_subscribers': 2, 'horizon': horizon,
                                       **(sim_params or {})},
                           workdir=str(tmp_path / 'loop'), extra=[rec], timeout=240)
    return bag, rows


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    return record(tmp_path_factory.mktemp('rec'))


def test_recording_is_lossless_for_several_kinds(recorded):
    bag, rows = recorded
    assert (bag / 'metadata.yaml').exists() and list(bag.glob('*.mcap'))
    counts = collections.Counter(m.topic for m in read_messages([bag]))
    assert counts['/odom'] == 2 * 801 and counts['/cmd_vel/applied'] == 2 * 800
    assert counts['/flow/velocity'] == counts['/flow/vorticity'] == 2 * 801
    trans, report = build_transitions(read_messages([bag]), SPECS)
    assert report['episodes_complete'] == 2 and not report['skipped']
    ctl = make_controller('flow_compensating')
    for spec, t in zip(SPECS, trans):
        ref = in_process_transitions(spec, ctl, 5, 2)
        assert len(t) == 1600
        assert np.array_equal(t.obs, ref['obs']), spec
        assert np.array_equal(t.next_obs, ref['next_obs']), spec
        assert np.array_equal(t.action, ref['action'])
        assert np.array_equal(t.reward, ref['reward'])
        assert np.array_equal(t.truncated, ref['truncated']) and not t.terminated.any()
    np.testing.assert_allclose([r['return'] for r in rows],
                               [trans[0].reward[:800].sum(), trans[0].reward[800:].sum()],
                               rtol=1e-12)


def test_the_metadata_says_jazzy_and_each_topics_offered_qos(recorded):
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader
    bag, _ = recorded
    with Reader(bag) as reader:
        assert reader.ros_distro == 'jazzy'
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    latched = {t for t, q in qos.items() if q[0].durability == QosDurability.TRANSIENT_LOCAL}
    assert latched == {'/episode', '/goal_pose', '/flow/params'}
    assert all(len(q) == 1 and q[0].reliability == QosReliability.RELIABLE
               for q in qos.values())
    assert qos['/odom'][0].depth == 1000 and qos['/episode'][0].depth == 1


def test_a_zstd_recording_is_smaller_and_reads_the_same(recorded, tmp_path):
    from rosbags.highlevel import AnyReader
    bag, _ = record(tmp_path, episodes=1, seed=5, recorder_args=['--compression', 'zstd'])
    plain = sum(f.stat().st_size for f in recorded[0].glob('*.mcap')) / 2  # 2 episodes
    packed = sum(f.stat().st_size for f in bag.glob('*.mcap'))
    assert packed < 0.5 * plain, (packed, plain)
    trans, report = build_transitions(read_messages([bag]), SPECS[:1])
    ref = in_process_transitions(SPECS[0], make_controller('flow_compensating'), 5, 1)
    assert report['episodes_complete'] == 1 and np.array_equal(trans[0].obs, ref['obs'])
    with AnyReader([bag]) as reader:  # a stock reader decompresses the chunks too
        n = sum(1 for _ in reader.messages(connections=[
            c for c in reader.connections if c.topic == '/odom']))
    assert n == 801


def test_builder_batches_replay_and_corrupt_messages(recorded, monkeypatch):
    """Cut into small decode batches, the columnar builder gives the same transitions; its
    readings equal the step-by-step replay's (the ReadingAssembler of policy_node); a corrupt
    per-step message is named."""
    from gyre_trainer.data import dataset
    bag, _ = recorded
    spec = SPECS[1]  # vorticity history with params: every stream the builder reads
    whole, _ = build_transitions(read_messages([bag]), [spec])
    monkeypatch.setattr(dataset, 'BATCH', 97)
    parts, report = build_transitions(read_messages([bag]), [spec])
    assert report['episodes_complete'] == 2 and not report['skipped']
    for field in ('obs', 'next_obs', 'action', 'reward', 'truncated', 'episode', 'k'):
        assert np.array_equal(getattr(whole[0], field), getattr(parts[0], field)), field
    # one topic logged 3000 messages (30 batches) behind the others, as a recorder that took
    # it late would write it: same transitions, nothing skipped
    msgs = list(read_messages([bag]))
    late = sorted(range(len(msgs)),
                  key=lambda j: j + (3000 if msgs[j].topic == '/flow/vorticity' else 0))
    lagged, report = build_transitions(iter([msgs[j] for j in late]), [spec])
    assert report['episodes_complete'] == 2 and not report['skipped'], report['skipped']
    for field in ('obs', 'next_obs', 'action', 'reward'):
        assert np.array_equal(getattr(whole[0], field), getattr(lagged[0], field)), field
    steps = [e for e in dataset.replay_steps(read_messages([bag]), spec.needs)
             if not isinstance(e, dataset.Applied)]
    from gyre_agent.contract.readings import Readings
    from gyre_agent.observations import episode_observations
    first = Readings.stack([s.readings for s in steps[:801]])
    assert np.array_equal(episode_observations(spec, first)[:-1].astype(np.float32),
                          whole[0].obs[:800])
    msgs = list(read_messages([bag]))
    i = next(j for j, m in enumerate(msgs) if m.topic == '/odom')
    msgs[i] = msgs[i]._replace(data=msgs[i].data[:30])
    with pytest.warns(UserWarning, match=f'undecodable /odom message at log time '
                                         f'{msgs[i].log_ns}'):
        cut, report = build_transitions(iter(msgs), [spec])
    assert report['undecodable'] == {'/odom': 1}  # dropped; its episode lacks that step
    assert report['episodes_complete'] == 1 and len(report['skipped']) == 1


def test_sigkill_leaves_readable_complete_episodes(tmp_path):
    import subprocess
    from gyre_trainer.closed_loop import processes, ros_env
    env = ros_env()
    bag = tmp_path / 'bag'
    cmds = [node_command('gyre_agent.policy_node', ['--controller', 'straight']),
            node_command('gyre_trainer.data.recorder_node', ['--out', str(bag)]),
            node_command('gyre_sim.sim_node', params={'episodes': 0, 'horizon': 200,
                                                      'wait_subscribers': 2,
                                                      'summary_path': str(tmp_path / 's')})]
    with processes(cmds, env, tmp_path / 'logs') as procs:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # until the bag on disk holds 4 episode starts
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter('ignore')
                    starts = sum(m.topic == '/episode' for m in read_messages([bag]))
            except BagError:
                starts = 0
            if starts >= 4:
                break
            time.sleep(0.2)
        os.kill(procs[1].pid, signal.SIGKILL)
        procs[1].wait()
    assert not (bag / 'metadata.yaml').exists()
    with pytest.warns(UserWarning) as warned:
        trans, report = build_transitions(read_messages([bag]), SPECS[:1])
    assert report["episodes_complete"] >= 2, report
    assert any('skipped' in str(w.message) or 'MCAP' in str(w.message) for w in warned)
    assert len(trans[0]) == 200 * report['episodes_complete']
    assert np.all(np.bincount(trans[0].episode)[np.unique(trans[0].episode)] == 200)
    del subprocess


def test_sigint_and_sigterm_mid_stream_close_the_bag(tmp_path):
    """Stopped while messages stream in (a callback may be running), a recorder exits by
    itself, promptly, with a complete bag: footer, metadata and whole episodes."""
    from gyre_trainer.closed_loop import processes, ros_env, stop
    bags = [tmp_path / 'bag_int', tmp_path / 'bag_term']
    summary = tmp_path / 'episodes.jsonl'
    cmds = [node_command('gyre_agent.policy_node', ['--controller', 'straight']),
            *[node_command('gyre_trainer.data.recorder_node', ['--out', str(b)]) for b in bags],
            node_command('gyre_sim.sim_node', params={'episodes': 0, 'horizon': 100,
                                                      'wait_subscribers': 3,
                                                      'summary_path': str(summary)})]
    with processes(cmds, ros_env(), tmp_path / 'logs') as procs:
        deadline = time.monotonic() + 120

        def streamed() -> bool:
            # two whole episodes sent (a file that is not empty may hold only the start of
            # the first: a pause of 0.5 s flushes too), and both recorders have written
            done = len(summary.read_text().splitlines()) if summary.exists() else 0
            return done >= 2 and all(sum(f.stat().st_size for f in b.glob('*.mcap'))
                                     for b in bags)

        while not streamed():
            assert time.monotonic() < deadline, 'the recorders never wrote an episode'
            time.sleep(0.1)
        codes = []
        for proc, signum in zip(procs[1:3], (signal.SIGINT, signal.SIGTERM)):
            start = time.monotonic()
            proc.send_signal(signum)
            codes.append(stop(proc, timeout=10.0))  # SIGKILL (code -9) only after 10 s
            assert time.monotonic() - start < 10.0
        assert procs[3].poll() is None, 'the sim must still be streaming'
    assert codes == [0, 0]
    for bag, log in zip(bags, sorted((tmp_path / 'logs').glob('[12]_*.log'))):
        assert 'closed' in log.read_text() and (bag / 'metadata.yaml').exists()
        with warnings.catch_warnings(record=True) as warned:
            warnings.simplefilter('always')
            trans, report = build_transitions(read_messages([bag]), SPECS[:1])
        # the episode cut by the stop may be skipped, by name; the file itself is whole
        assert not [w for w in warned if 'MCAP' in str(w.message) or 'truncated' in
                    str(w.message)], [str(w.message) for w in warned]
        assert report['episodes_complete'] >= 1
        assert len(trans[0]) == 100 * report['episodes_complete']


def test_bad_recordings_are_named(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'this is not an mcap file')
    with pytest.raises(BagError, match='junk.mcap: not an MCAP file'):
        list(read_messages([junk]))
    with pytest.raises(BagError, match='no such bag'):
        list(read_messages([tmp_path / 'nothing']))
    empty = tmp_path / 'emptydir'
    empty.mkdir()
    with pytest.raises(BagError, match='no .mcap file'):
        list(read_messages([empty]))


def test_missing_step_contract_version_and_missing_topics(recorded, tmp_path):
    from rosbags.typesys import Stores, get_typestore
    from gyre_trainer.data.recorder_node import BagSink
    bag, _ = recorded
    msgs = list(read_messages([bag]))
    ts = get_typestore(Stores.ROS2_JAZZY)
    first = next(m for m in msgs if m.topic == '/episode')
    start_ns = __import__('json').loads(ts.deserialize_cdr(first.data, first.msgtype).data)[
        'start_ns']

    def stamp(m):
        msg = ts.deserialize_cdr(m.data, m.msgtype)
        return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec

    dropped = [m for m in msgs if not (m.topic == '/odom' and stamp(m) == start_ns + 100 * 10**8)]
    with pytest.warns(UserWarning, match='episode 0 skipped: missing step 100'):
        trans, report = build_transitions(iter(dropped), SPECS[:1])
    assert report['episodes_complete'] == 1 and report['skipped'][0]['episode'] == 0
    assert set(trans[0].episode) == {1}

    other = tmp_path / 'other'
    sink = BagSink(other)
    text = ts.deserialize_cdr(first.data, first.msgtype).data.replace('"contract": 1',
                                                                      '"contract": 7')
    sink.write('/episode', 'std_msgs/msg/String', 1,
               ts.serialize_cdr(ts.types['std_msgs/msg/String'](data=text),
                                'std_msgs/msg/String'))
    sink.close()
    with pytest.raises(BagError, match='contract version 7'):
        build_transitions(read_messages([other]), SPECS[:1])

    clocks = tmp_path / 'clocks'
    sink = BagSink(clocks)
    for m in msgs[:50]:
        if m.topic == '/clock':
            sink.write(m.topic, m.msgtype, m.log_ns, m.data)
    sink.close()
    with pytest.raises(BagError, match=r"lacks the topics \['odom', 'goal_pose', 'episode'"):
        build_transitions(read_messages([clocks]), SPECS[:1])


def test_td3bc_on_recorded_flow_compensating_beats_random(tmp_path):
    from gyre_trainer.evaluation import evaluate
    from gyre_trainer.algo.td3 import TD3Config
    from gyre_trainer.training.offline import load_transitions, train_offline
    bag = tmp_path / 'bag'
    rec = node_command('gyre_trainer.data.recorder_node', ['--out', str(bag)])
    run_closed_loop(['--controller', 'flow_compensating', '--noise-std', '0.05'], 3, 21,
                    sim_params={'wait_subscribers': 2}, workdir=str(tmp_path / 'loop'),
                    extra=[rec], timeout=240)
    spec = ObservationSpec('velocity')
    data, report = load_transitions([bag], spec)
    assert len(data) == 2400
    # alpha 2.5 needs a critic past its first few thousand updates: 12000 here (~20 s)
    policy = train_offline(data, TD3Config(hidden=64, batch_size=128, bc_alpha=2.5), 12000, 0)
    trained = evaluate(policy, episodes=200).summary()
    random = evaluate(make_controller('random', spec), episodes=200).summary()
    assert trained['mean_return'] > random['mean_return'] + 150, (trained, random)


def test_gyre_loop_two_iterations(tmp_path):
    import json
    import subprocess
    import sys
    from gyre_trainer.closed_loop import ros_env
    r = subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', 'loop', '--iterations', '2',
                        '--episodes-per-iteration', '1', '--observation', 'velocity',
                        '--updates', '300', '--hidden', '32', '--batch-size', '64',
                        '--eval-episodes', '20', '--out', str(tmp_path / 'loop')],
                       env=ros_env(), capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    res = json.loads((tmp_path / 'loop' / 'loop.json').read_text())
    assert [x['iteration'] for x in res] == [0, 1]
    assert res[1]['transitions'] == 1600 and 'success_rate' in res[1]['heldout']
    assert 'iteration 1: collected 1 episodes' in r.stdout


def test_fast_cdr_decoder_equals_rosbags(recorded):
    from gyre_agent.contract.codec import decode, fast_decode, odom_ground_velocity, stamp_to_ns
    from gyre_trainer.data.mcap import typestore
    bag, _ = recorded
    ts = typestore()
    slow = {t: (lambda msg, t=t: decode(t[1:], msg))
            for t in ('/odom', '/flow/velocity', '/flow/vorticity', '/cmd_vel/applied')}
    checked = collections.Counter()
    for m in read_messages([bag]):
        if m.topic in slow and checked[m.topic] < 300:
            ns, value = fast_decode(m.topic[1:], m.data)
            msg = ts.deserialize_cdr(m.data, m.msgtype)
            assert ns == stamp_to_ns(msg.header.stamp)
            assert np.array_equal(value, slow[m.topic](msg))
            if m.topic == '/odom':
                _, (pos, ground) = fast_decode('odom/state', m.data)
                assert np.array_equal(pos, value)
                assert np.array_equal(ground, odom_ground_velocity(msg))
            checked[m.topic] += 1
    assert set(checked) == set(slow)


def test_a_node_that_exits_early_stops_the_loop_with_its_reason(tmp_path):
    """A recorder that refuses its --out (it never overwrites) ends the closed loop at once
    with a ClosedLoopError naming the node and its last log line, not a 300 s timeout."""
    from gyre_trainer.closed_loop import ClosedLoopError
    taken = tmp_path / 'bag'
    taken.mkdir()
    t0 = time.monotonic()
    with pytest.raises(ClosedLoopError, match='recorder_node exited with 2: .*never overwrites'):
        run_closed_loop(['--controller', 'straight'], 1, 0,
                        sim_params={'wait_subscribers': 2}, workdir=str(tmp_path / 'loop'),
                        extra=[node_command('gyre_trainer.data.recorder_node',
                                            ['--out', str(taken)])])
    assert time.monotonic() - t0 < 60


def test_rerun_reads_the_recorders_mcap(recorded, tmp_path):
    """rerun's own MCAP loader takes the recorder's bag: every topic an entity, one row per
    recorded message, on the bag's time lines."""
    import rerun as rr
    from rerun.chunk import RrdReader
    bag, _ = recorded
    want = collections.Counter(m.topic for m in read_messages([bag]))
    rrd = tmp_path / 'bag.rrd'
    rec = rr.RecordingStream('gyre_bag_check')
    rec.save(str(rrd))
    rec.log_file_from_path(next(bag.glob('*.mcap')))
    rows: collections.Counter = collections.Counter()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # the loader runs in the background
        rec.flush()
        try:
            rows = collections.Counter()
            with warnings.catch_warnings():  # no footer yet: the file is still open
                warnings.simplefilter('ignore')
                for chunk in RrdReader(str(rrd)).stream():
                    if chunk.timeline_names:
                        rows[chunk.entity_path] += chunk.num_rows
        except Exception:  # noqa: BLE001 - a file still being written
            pass
        if rows == want:
            break
        time.sleep(0.5)
    rec.disconnect()
    assert rows == want


def test_the_simulator_records_itself_as_recorder_node_does(tmp_path):
    """recording_sim_node --record writes what sim_node publishes from its own process (here
    split into a part per episode): beside a recorder_node on the same run, the dataset
    builder reads the same transitions from both bags; the policy's own topics are in
    recorder_node's only. A bag that exists
    is refused by parameter name, before anything runs."""
    import subprocess

    from gyre_trainer.closed_loop import ros_env
    mine, theirs, horizon = tmp_path / 'in-process', tmp_path / 'recorder', 120
    rows = run_closed_loop(
        ['--controller', 'flow_compensating'], 2, 3,
        sim_params={'wait_subscribers': 2, 'horizon': horizon}, workdir=str(tmp_path / 'loop'),
        extra=[node_command('gyre_trainer.data.recorder_node', ['--out', str(theirs)])],
        sim_module='gyre_trainer.data.recording_sim_node',
        sim_args=['--record', str(mine), '--split-size-mb', '0.02'])
    assert len(rows) == 2
    # an episode is about 90 KB here: the second one starts a part of its own
    assert sorted(p.name for p in mine.iterdir()) == ['part-0000', 'part-0001']
    second = collections.Counter(m.topic for m in read_messages([mine / 'part-0001']))
    assert second['/episode'] == 2 and second['/odom'] == horizon + 1  # latched again first
    a, report_a = build_transitions(read_messages([mine]), SPECS)
    b, report_b = build_transitions(read_messages([theirs]), SPECS)
    assert report_a['episodes_complete'] == report_b['episodes_complete'] == 2
    for x, y in zip(a, b):
        assert len(x) == 2 * horizon
        assert np.array_equal(x.obs, y.obs) and np.array_equal(x.action, y.action)
        assert np.array_equal(x.reward, y.reward)
    counts = collections.Counter(m.topic for m in read_messages([mine]))
    assert counts['/odom'] == counts['/clock'] == 2 * (horizon + 1)
    assert counts['/cmd_vel/applied'] == 2 * horizon
    assert counts['/episode'] == 3  # the second part repeats the first episode's message
    assert '/cmd_vel' not in counts and '/cmd_vel/stamped' not in counts
    again = subprocess.run(node_command('gyre_trainer.data.recording_sim_node',
                                        ['--record', str(mine)]),
                           env=ros_env(), capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and 'parameter record' in again.stderr and \
        'exists already' in again.stderr, again.stderr
    batched = subprocess.run(node_command('gyre_trainer.data.recording_sim_node',
                                          ['--record', str(tmp_path / 'new')],
                                          params={'robots': 2, 'fleet_topic': True}),
                             env=ros_env(), capture_output=True, text=True, timeout=60)
    assert batched.returncode == 2 and 'fleet_topic' in batched.stderr, batched.stderr
    assert not (tmp_path / 'new').exists()


def test_a_split_recording_reads_as_one(tmp_path):
    """recorder_node --split-size-mb: a new part (with the latched messages again) once the
    part is that large, at the checkpoint after an episode start; the parts together give
    every transition, each part is a bag of its own."""
    from rosbags.rosbag2 import Reader
    horizon = 120
    bag, _ = record(tmp_path, episodes=2, seed=6, horizon=horizon,
                    recorder_args=['--split-size-mb', '0.02'])
    parts = sorted(p.name for p in bag.iterdir())
    assert parts == ['part-0000', 'part-0001'], parts
    for part in parts:
        with Reader(bag / part) as reader:
            assert reader.message_count > 0
    (trans,), report = build_transitions(read_messages([bag]), SPECS[:1])
    assert report['episodes_complete'] == 2 and len(trans) == 2 * horizon
    ref = in_process_transitions(SPECS[0], make_controller('flow_compensating'), 6, 2,
                                 horizon=horizon)
    assert np.array_equal(trans.obs, ref['obs']) and np.array_equal(trans.action, ref['action'])
    second = collections.Counter(m.topic for m in read_messages([bag / 'part-0001']))
    assert second['/episode'] >= 1 and second['/goal_pose'] >= 1  # latched again
