"""Rerun visualisation: viz_node live over DDS, `gyre viz` from a bag, `gyre eval --rerun`,
`gyre plot`. Every .rrd is read back with rerun's own reader."""
from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
import rrd_reader  # tests/rrd_reader.py

from gyre_sim import viz
from gyre_trainer.closed_loop import node_command, ros_env, run_closed_loop
from gyre_trainer.data.dataset import Applied, replay_steps
from gyre_trainer.data.mcap import read_messages

HORIZON = 300
EPISODES = 2

pytestmark = pytest.mark.ros


def gyre(*args, check=True):
    r = subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', *map(str, args)],
                       capture_output=True, text=True, env=ros_env(), timeout=600)
    if check:
        assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope='module')
def live(tmp_path_factory):
    """One lockstep run with both a recorder and a live viz_node."""
    tmp = tmp_path_factory.mktemp('viz')
    bag, rrd = tmp / 'bag', tmp / 'live.rrd'
    extra = [node_command('gyre_trainer.data.recorder_node', ['--out', str(bag)]),
             # reliable: the checks below compare every step; no wall-time cap on field
             # refreshes (a viz_node behind the loop takes a backlog within one cap period;
             # the cap has its unit test in src/gyre_sim/test/test_viz.py)
             node_command('gyre_sim.viz_node', params={'sink': 'save', 'target': str(rrd),
                                                       'reliable': True, 'field_max_hz': 0.0})]
    rows = run_closed_loop(['--controller', 'flow_compensating'], EPISODES, 3,
                           sim_params={'wait_subscribers': 3, 'horizon': HORIZON},
                           workdir=str(tmp / 'loop'), extra=extra, timeout=240)
    return tmp, bag, rrd, rows


def recorded_readings(bag):
    """Positions, flow readings and applied commands per episode index, as the dataset
    builder reads them."""
    pos: dict[int, list] = {}
    flow: dict[int, list] = {}
    applied: dict[int, np.ndarray] = {}
    for ev in replay_steps(read_messages([bag]), frozenset({'velocity'})):
        if isinstance(ev, Applied):
            applied[ev.stamp_ns] = ev.command
        else:
            pos.setdefault(ev.episode.index, []).append(ev.readings.position[0])
            flow.setdefault(ev.episode.index, []).append(ev.readings.velocity[0])
    return ({k: np.array(v) for k, v in pos.items()},
            {k: np.array(v) for k, v in flow.items()}, applied)


def check_episodes(rrd, bag, rows, track='robot'):
    paths = rrd_reader.entity_paths(str(rrd))
    positions, flows, applied = recorded_readings(bag)
    assert sorted(positions) == [r['episode'] for r in rows]
    for r in rows:
        root = viz.episode_root(r['episode'])
        for sub in ('map', 'map/field', 'map/flow', 'map/goal', 'map/goal/radius', 'map/start',
                    'legend', f'map/{track}/position', f'map/{track}/trajectory',
                    f'map/{track}/command', f'map/{track}/flow_here',
                    f'metrics/{track}/distance', f'metrics/{track}/hits',
                    f'metrics/{track}/cumulative_reward', f'metrics/{track}/control_effort'):
            assert f'{root}/{sub}' in paths, sub
        # the timeline is simulation time: step k at the episode's start stamp + k dt
        t, pos = rrd_reader.read_entity(str(rrd), f'{root}/map/{track}/position',
                                 'Points2D:positions')
        ref = positions[r['episode']]
        assert len(t) == HORIZON + 1
        assert np.all(np.diff(t) == 100_000_000)
        np.testing.assert_array_equal(np.array([p[0] for p in pos]),
                                      ref.astype(np.float32))
        # the local-flow arrow (flow model at the robot) equals the noise-free reading
        _, vec = rrd_reader.read_entity(str(rrd), f'{root}/map/{track}/flow_here',
                                        'Arrows2D:vectors')
        np.testing.assert_allclose(np.array([v[0] for v in vec]), flows[r['episode']],
                                   atol=1e-6)
        # command arrows: the applied commands (viz_node derives them from odom's ground
        # velocity, the replay reads cmd_vel/applied)
        tc, cmd = rrd_reader.read_entity(str(rrd), f'{root}/map/{track}/command',
                                         'Arrows2D:vectors')
        assert len(tc) == HORIZON
        np.testing.assert_allclose(np.array([c[0] for c in cmd]),
                                   np.array([applied[int(ns)] for ns in tc]), atol=1e-6)
        # the last trajectory strip holds the whole path
        _, strips = rrd_reader.read_entity(str(rrd), f'{root}/map/{track}/trajectory',
                                    'LineStrips2D:strips')
        seg = np.array(strips[-1], dtype=np.float64)
        path = np.concatenate([seg[:, 0], seg[-1:, 1]])
        np.testing.assert_array_equal(path, ref.astype(np.float32))
        # scalars recomputed from the topics agree with sim_node's own episode summary
        _, hits = rrd_reader.read_entity(str(rrd), f'{root}/metrics/{track}/hits',
                                         'Scalars:scalars')
        assert hits[-1] == [float(r['hits'])]
        _, ret = rrd_reader.read_entity(str(rrd), f'{root}/metrics/{track}/cumulative_reward',
                                 'Scalars:scalars')
        assert ret[-1][0] == pytest.approx(r['return'], rel=1e-9, abs=1e-9)
        _, fmt = rrd_reader.read_entity(str(rrd), f'{root}/map/field', 'Image:format')
        assert (fmt[0][0]['width'], fmt[0][0]['height']) == (120, 60)
        tf, buf = rrd_reader.read_entity(str(rrd), f'{root}/map/field', 'Image:buffer')
        assert len(buf[0][0]) == 120 * 60 * 3
        # every refresh drawn: every 0.5 s of simulation time
        assert list(tf) == [int(t[0]) + k * 500_000_000
                            for k in range(int(HORIZON * 0.1 / 0.5) + 1)]


def test_viz_node_logs_live_episodes(live):
    tmp, bag, rrd, rows = live
    assert rrd.exists()
    check_episodes(rrd, bag, rows)
    # a saved file gets its blueprint once, at close: one map view per episode
    assert rrd_reader.blueprint_map_views(str(rrd)) == [viz.episode_root(r['episode'])
                                                        for r in rows]


def test_gyre_viz_replays_a_bag_into_the_same_views(live):
    tmp, bag, _, rows = live
    out = tmp / 'replay.rrd'
    r = gyre('viz', bag, '--out', out)
    assert 'open it with: rerun' in r.stdout
    check_episodes(out, bag, rows)
    again = gyre('viz', bag, '--out', out, check=False)
    assert again.returncode == 2 and 'exists' in again.stderr


def test_gyre_viz_bad_input(tmp_path):
    r = gyre('viz', tmp_path / 'nope', '--out', tmp_path / 'x.rrd', check=False)
    assert r.returncode == 2 and 'nope' in r.stderr and 'Traceback' not in r.stderr
    assert not (tmp_path / 'x.rrd').exists() and not list(tmp_path.glob('*.partial.rrd'))
    r = gyre('viz', tmp_path, '--out', tmp_path / 'x.png', check=False)
    assert r.returncode == 2 and '.rrd' in r.stderr


SERVE = """
import os, sys, time, urllib.request
from gyre_sim import viz
import rerun as rr
rec = viz.open_recording('t', 'serve', sys.argv[1], web_viewer=True)
rec.log('x', rr.Points2D([[0.0, 0.0]]))
time.sleep(0.5)
print(urllib.request.urlopen('http://localhost:9090', timeout=10).status)
import subprocess
listening = subprocess.run(['ss', '-ltnH'], capture_output=True, text=True).stdout
ours = [x.split()[3] for x in listening.splitlines() if x.split()[3].endswith(':' + sys.argv[1])]
print('data on', ours)
"""


def test_serve_sink_serves_the_data_on_loopback_and_the_web_viewer():
    port = 20000 + os.getpid() % 20000
    r = subprocess.run([sys.executable, '-c', SERVE, str(port)], capture_output=True, text=True,
                       env=ros_env(), timeout=60)
    assert r.returncode == 0, r.stderr
    assert '200' in r.stdout and f':{port}' in r.stdout
    assert f"data on ['127.0.0.1:{port}']" in r.stdout  # bind: loopback by default


def test_viz_node_rejects_a_bad_sink():
    r = subprocess.run(node_command('gyre_sim.viz_node', params={'sink': 'printer'}),
                       capture_output=True, text=True, env=ros_env(), timeout=60)
    assert r.returncode == 2 and "sink = 'printer'" in r.stderr, r.stderr


def test_eval_rerun_logs_policies_side_by_side(tmp_path):
    out = tmp_path / 'cmp.rrd'
    js = tmp_path / 'cmp.json'
    gyre('eval', '--controller', 'straight', '--controller', 'flow_compensating',
         '--episodes', 3, '--rerun', out, '--rerun-episodes', 2, '--json', js)
    summaries = json.loads(js.read_text())
    paths = rrd_reader.entity_paths(str(out))
    assert not any(p.startswith('episode_0002') for p in paths)  # only the first two
    from gyre_agent.controllers import make_controller
    from gyre_trainer.evaluation import evaluate
    for name, s in zip(('straight', 'flow_compensating'), summaries):
        res = evaluate(make_controller(name), episodes=3, keep_trace=True)
        assert res.summary()['mean_return'] == pytest.approx(s['mean_return'])
        for i in range(2):
            root = viz.episode_root(i)
            t, pos = rrd_reader.read_entity(str(out), f'{root}/map/{name}/position',
                                     'Points2D:positions')
            assert t[0] == 0 and len(t) == 801
            np.testing.assert_array_equal(np.array([p[0] for p in pos]),
                                          res.trace.positions[:, i].astype(np.float32))
            _, ret = rrd_reader.read_entity(str(out), f'{root}/metrics/{name}/cumulative_reward',
                                     'Scalars:scalars')
            assert ret[-1][0] == pytest.approx(res.returns[i], rel=1e-9)


def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    return struct.unpack('>II', data[16:24])


def test_gyre_plot_writes_pngs_of_the_declared_size(tmp_path):
    traj = tmp_path / 'traj.png'
    gyre('plot', 'trajectory', '--controller', 'straight', '--controller', 'flow_compensating',
         '--episode', 2, '--out', traj)
    assert png_size(traj) == (1000, 560)
    rng = np.random.default_rng(0)
    for agent, episodes in (('velocity_s1', 300), ('velocity_s5', 250)):
        (tmp_path / 'run' / agent).mkdir(parents=True)
        with open(tmp_path / 'run' / agent / 'metrics.jsonl', 'w') as f:
            for e in range(episodes):
                f.write(json.dumps({'episode': e, 'return': float(rng.normal()),
                                    'distance_cost': 1.0, 'control_cost': 2.0,
                                    'success_ma200': e / 300}) + '\n')
    curves = tmp_path / 'curves.png'
    gyre('plot', 'curves', tmp_path / 'run', '--out', curves)
    assert png_size(curves) == (1200, 800)
    bands = tmp_path / 'bands.png'
    gyre('plot', 'curves', tmp_path / 'run', '--seed-bands', '--out', bands)
    assert png_size(bands) == (1200, 800) and bands.read_bytes() != curves.read_bytes()
    bad = gyre('plot', 'curves', tmp_path / 'missing', '--out', tmp_path / 'c.png', check=False)
    assert bad.returncode == 2 and 'no metrics.jsonl' in bad.stderr
    bad = gyre('plot', 'trajectory', '--controller', 'straight', '--episode', 5,
               '--out', tmp_path / 'nodir' / 't.png', check=False)
    assert bad.returncode == 2 and 'does not exist' in bad.stderr


def test_two_namespaced_robots_get_their_own_subtrees(tmp_path):
    """Per robot namespace: a live viz_node each, and one `gyre viz` over both bags."""
    from gyre_trainer.closed_loop import processes
    env = ros_env()
    cmds, bags = [], []
    for i, ns in enumerate(('robot1', 'robot2')):
        remap = ['-r', f'__ns:=/{ns}']
        bags.append(tmp_path / f'bag_{ns}')
        cmds += [node_command('gyre_agent.policy_node', ['--controller', 'straight'],
                              ros_args=remap),
                 node_command('gyre_trainer.data.recorder_node', ['--out', str(bags[-1])],
                              ros_args=remap),
                 # robot1 reliable, robot2 the default best effort
                 node_command('gyre_sim.viz_node', params={
                     'sink': 'save', 'target': str(tmp_path / f'live_{ns}.rrd'),
                     'reliable': ns == 'robot1'}, ros_args=remap),
                 node_command('gyre_sim.sim_node', params={
                     'episodes': 1, 'seed': 20 + i, 'horizon': 120, 'wait_subscribers': 3},
                     ros_args=remap)]
    with processes(cmds, env, tmp_path / 'logs') as procs:
        sims = [procs[3], procs[7]]
        deadline = time.monotonic() + 120
        while any(p.poll() is None for p in sims) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert all(p.returncode == 0 for p in sims)
        time.sleep(1.0)  # the recorders and viz_nodes take the last messages
    out = tmp_path / 'both.rrd'
    gyre('viz', *bags, '--out', out)
    paths = rrd_reader.entity_paths(str(out))
    for ns, bag in zip(('robot1', 'robot2'), bags):
        live = tmp_path / f'live_{ns}.rrd'
        assert not any(p.startswith('robot2' if ns == 'robot1' else 'robot1')
                       for p in rrd_reader.entity_paths(str(live)))
        (ref,) = recorded_namespace_positions(bag, ns)
        for rrd in (out, live):
            assert f'{ns}/episode_0000/map/robot/position' in rrd_reader.entity_paths(str(rrd))
            _, pos = rrd_reader.read_entity(str(rrd), f'{ns}/episode_0000/map/robot/position',
                                     'Points2D:positions')
            pos = np.array([p[0] for p in pos])
            if rrd == live and ns == 'robot2':  # best effort may drop a step, never alter one
                assert len(pos) >= 0.95 * len(ref)
                assert all((row == ref.astype(np.float32)).all(1).any() for row in pos)
            else:
                np.testing.assert_array_equal(pos, ref.astype(np.float32))
    assert {p.split('/')[0] for p in paths if 'episode_' in p} == {'robot1', 'robot2'}


def recorded_namespace_positions(bag, ns):
    out: dict[int, list] = {}
    for ev in replay_steps(read_messages([bag]), frozenset(), ns):
        if not isinstance(ev, Applied):
            out.setdefault(ev.episode.index, []).append(ev.readings.position[0])
    return [np.array(v) for _, v in sorted(out.items())]
