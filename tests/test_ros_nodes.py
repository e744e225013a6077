"""sim_node + policy_node as real processes over Fast DDS (localhost rule, own domain)."""
from __future__ import annotations

import json
import pathlib
import re
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from geometry_msgs.msg import Twist

from gyre_agent.contract import topics as contract_topics
from gyre_agent.controllers import make_controller
from gyre_agent.observations import ObservationSpec
from gyre_agent.policy import ActorMLP, Policy, normalisation
from gyre_sim.env import DoubleGyreNavEnv
from gyre_trainer.closed_loop import node_command, processes, run_closed_loop, stop

pytestmark = pytest.mark.ros

REPO = pathlib.Path(__file__).resolve().parents[1]
SHIPPED = REPO / 'checkpoints' / 'velhist.pt'


def make_checkpoint(path: pathlib.Path) -> pathlib.Path:
    """The shipped velhist.pt when present, else an (untrained) actor of the same shape."""
    if SHIPPED.exists():
        return SHIPPED
    spec = ObservationSpec('velocity_history', 10)
    torch.manual_seed(0)
    actor = ActorMLP(spec.dim)
    loc, scale = normalisation(spec, 0.1)
    actor.obs_loc.copy_(torch.from_numpy(loc))
    actor.obs_scale.copy_(torch.from_numpy(scale))
    Policy(spec, actor, {'name': 'untrained'}, (256, 256)).save(path)
    return path


def in_process(actor, seed: int, episodes: int, horizon: int = 800):
    """Positions (episodes, horizon + 1, 2) and returns of the env's own rollout."""
    env = DoubleGyreNavEnv(actor.spec, horizon=horizon)
    trajs, rets = [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed if e == 0 else None)
        pos = [env.core.position[0].copy()]
        ret = 0.0
        for _ in range(horizon):
            obs, r, _, _, info = env.step(actor.act(obs[None].astype(np.float32))[0])
            pos.append(info['position'].copy())
            ret += r
        trajs.append(np.array(pos))
        rets.append(ret)
    return np.array(trajs), rets


def ros_trajectories(listener, ns: str, episodes: int, horizon: int = 800) -> np.ndarray:
    infos = listener.episodes[ns]
    out = np.full((episodes, horizon + 1, 2), np.nan)
    with listener.lock:
        odom = list(listener.odom[ns])
    for stamp, pos, _ in odom:
        for e in range(episodes):
            k = infos[e].step_of(stamp)
            if k is not None:
                out[e, k] = pos
    return out


@pytest.mark.parametrize('which', ['controller', 'checkpoint', 'controller, single executor'])
def test_lockstep_loop_equals_in_process_rollout(which, tmp_path, ros_domain,
                                                 listener_factory, monkeypatch):
    domain, _ = ros_domain
    if which.endswith('single executor'):  # the fallback of gyre_agent.ros.make_executor
        monkeypatch.setenv('GYRE_ROS_EXECUTOR', 'single')
    if which.startswith('controller'):
        actor, args, episodes = make_controller('flow_compensating'), \
            ['--controller', 'flow_compensating'], 2
    else:
        ckpt = make_checkpoint(tmp_path / 'actor.pt')
        actor, args, episodes = Policy.load(ckpt), ['--ckpt', str(ckpt)], 1
    seed = 7
    listener = listener_factory()
    rows = run_closed_loop(args, episodes, seed, sim_params={'wait_subscribers': 2},
                           workdir=str(tmp_path), domain_id=domain, timeout=240)
    listener.wait_for_odom('', episodes * 801)
    ros = ros_trajectories(listener, '', episodes)
    ref, rets = in_process(actor, seed, episodes)
    assert not np.isnan(ros).any(), 'a step is missing from odom'
    assert np.max(np.abs(ros - ref)) <= 1e-9
    np.testing.assert_allclose([r['return'] for r in rows], rets, rtol=1e-9, atol=1e-9)
    assert all(r['stale'] == 0 and r['rejected_nonfinite'] == 0 for r in rows)


def test_contract_topics_and_two_namespaced_robots(tmp_path, ros_domain, listener_factory):
    domain, env = ros_domain
    listener = listener_factory(namespaces=('/robot1', '/robot2'), tf=True)
    cmds = []
    for i, ns in enumerate(('/robot1', '/robot2')):
        cmds.append(node_command('gyre_agent.policy_node', ['--controller', 'straight'],
                                 ros_args=['-r', f'__ns:={ns}']))
        cmds.append(node_command('gyre_sim.sim_node', params={
            'episodes': 1, 'seed': 10 + i, 'horizon': 200, 'wait_subscribers': 2,
            'publish_clock': i == 0}, ros_args=['-r', f'__ns:={ns}']))
    with processes(cmds, env, tmp_path / 'logs') as procs:
        deadline = time.monotonic() + 60
        topics = {}
        while time.monotonic() < deadline:
            for name, types in listener.node.get_topic_names_and_types():
                topics.setdefault(name, types)  # union of graph views while the nodes live
            if all(p.poll() is not None for p in (procs[1], procs[3])):
                break
            time.sleep(0.1)
        assert procs[1].returncode == 0 and procs[3].returncode == 0
    # every topic of the contract's table, relative ones under each namespace, the clock
    # global (one simulator publishes it)
    for name, t in contract_topics.table().items():
        if t.only_with:
            continue  # another mode's (fleet_topic)
        where = [name] if name.startswith('/') else [f'{ns}/{name}' for ns in ('/robot1',
                                                                               '/robot2')]
        for full in where:
            assert topics.get(full) == [t.msg_type], (full, topics.get(full))
    assert '/odom' not in topics and '/cmd_vel' not in topics
    assert '/robot1/clock' not in topics and '/robot2/clock' not in topics
    for ns in ('/robot1', '/robot2'):
        listener.wait_for_odom(ns, 201)
    straight = make_controller('straight')
    for i, ns in enumerate(('/robot1', '/robot2')):
        ros = ros_trajectories(listener, ns, 1, horizon=200)
        ref, _ = in_process(straight, 10 + i, 1, horizon=200)
        assert not np.isnan(ros).any(), f'{ns}: a step is missing from odom'
        assert np.max(np.abs(ros - ref)) <= 1e-9, ns  # no cross-talk between the robots
        # REP 105 frames per robot, broadcast on the global /tf at every step: the pose of odom
        with listener.lock:
            tf = {s: xy for f, c, s, xy in listener.tf
                  if (f, c) == (f'{ns[1:]}/odom', f'{ns[1:]}/base_link')}
        odom = {s: xy for s, xy, _ in listener.odom[ns]}
        assert len(tf) == 201 and all(np.allclose(tf[s], odom[s]) for s in tf), ns
    assert {(f, c) for f, c, _, _ in listener.tf} == {('robot1/odom', 'robot1/base_link'),
                                                     ('robot2/odom', 'robot2/base_link')}


def test_realtime_rate_timeout_nan_and_saturation(tmp_path, ros_domain, listener_factory):
    domain, env = ros_domain
    listener = listener_factory()
    pub = listener.publisher(Twist, 'cmd_vel')
    sim = node_command('gyre_sim.sim_node', params={
        'mode': 'realtime', 'real_time_factor': 4.0, 'cmd_timeout': 0.5})
    with processes([sim], env, tmp_path / 'logs') as procs:
        time.sleep(2.0)  # discovery, then the rate window
        # the saturation check needs the sim to read this publisher from the first command on
        assert not listener.wait_for_readers([pub], 15), 'sim_node never subscribed to cmd_vel'

        def send(u, seconds):
            msg = Twist()
            msg.linear.x, msg.linear.y = u
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                pub.publish(msg)
                time.sleep(0.02)
        t0 = time.monotonic()
        send((1.0, -3.0), 1.0)             # out of range: saturated
        send((float('nan'), 0.0), 0.5)     # rejected, previous command held
        t_stop = time.monotonic()
        time.sleep(1.5)                    # silence: zero after cmd_timeout
        t1 = time.monotonic()
        assert procs[0].poll() is None
    with listener.lock:
        odom = [a for _, _, a in listener.odom['']]
        applied = list(listener.applied[''])
    n = sum(t0 <= a <= t1 for a in odom)
    rate = n / (t1 - t0)
    # never faster than asked; slower only as far as a loaded 2-core machine delays a timer
    assert 0.5 < rate / 40.0 < 1.1, rate
    values = np.array([u for _, u, _ in applied])
    assert np.all(np.isfinite(values))
    assert np.abs(values).max() <= 0.2 + 1e-12
    assert any(np.allclose(u, (0.2, -0.2)) for _, u, a in applied if t0 < a < t_stop)
    late = [u for _, u, a in applied if a > t_stop + 0.5 + 0.3]
    assert late and all(np.allclose(u, 0.0) for u in late)
    log = next((tmp_path / 'logs').glob('*.log')).read_text()
    assert 'rejected non-finite command' in log and 'Traceback' not in log


def test_realtime_start_waits_for_its_subscribers(tmp_path, ros_domain, listener_factory):
    """wait_subscribers (and start_delay) hold step 0 back in realtime mode too: a recorder
    misses nothing."""
    _, env = ros_domain
    first = listener_factory()
    sim = node_command('gyre_sim.sim_node', params={
        'mode': 'realtime', 'real_time_factor': 10.0, 'wait_subscribers': 2})
    with processes([sim], env, tmp_path / 'logs') as procs:
        time.sleep(2.0)
        with first.lock:
            assert not first.odom[''] and not first.episodes['']  # 1 of 2: not started
        second = listener_factory()
        assert second.wait_for_odom('', 5) >= 5 and first.wait_for_odom('', 5) >= 5
        assert procs[0].poll() is None
    with first.lock, second.lock:
        start = second.episodes[''][0].start_ns
        assert first.odom[''][0][0] == second.odom[''][0][0] == start  # both saw step 0


def test_bad_parameters_and_checkpoints_are_refused(tmp_path, ros_domain):
    _, env = ros_domain
    run = lambda cmd: subprocess.run(cmd, env=env, capture_output=True, text=True,  # noqa
                                     timeout=60)
    r = run(node_command('gyre_sim.sim_node', params={'mode': 'fast'}))
    assert r.returncode == 2 and "mode = 'fast' is not one of" in r.stderr
    r = run(node_command('gyre_sim.sim_node', params={'ranges.A': [0.5, 0.1]}))
    assert r.returncode == 2 and 'empty' in r.stderr
    r = subprocess.run(node_command('gyre_sim.sim_node'), env={**env, 'GYRE_ROS_EXECUTOR': 'x'},
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "GYRE_ROS_EXECUTOR = 'x' is not one of" in r.stderr
    r = run(node_command('gyre_agent.policy_node', ['--controller', 'straight'],
                         params={'busy_poll': -0.001}))
    assert r.returncode == 2 and 'busy_poll out of range Min: 0.0, Max: 0.1' in r.stderr
    r = run(node_command('gyre_agent.policy_node', ['--controller', 'straight',
                                                    '--torch-threads', '0']))
    assert r.returncode == 2 and 'torch_threads' in r.stderr and 'Traceback' not in r.stderr
    r = run(node_command('gyre_agent.policy_node', ['--ckpt', str(tmp_path / 'nope.pt')]))
    assert r.returncode == 2 and 'nope.pt: no such file' in r.stderr
    (tmp_path / 'junk.pt').write_text('junk')
    r = run(node_command('gyre_agent.policy_node', ['--ckpt', str(tmp_path / 'junk.pt')]))
    assert r.returncode == 2 and 'junk.pt' in r.stderr and 'Traceback' not in r.stderr


@pytest.mark.parametrize('module, args, params, said', [
    ('gyre_sim.sim_node', ['--bogus-flag'], {}, "unknown argument '--bogus-flag' (it takes no "
     'flags'),
    ('gyre_sim.sim_node', [], {'epsiodes': 3}, 'epsiodes is not a parameter of sim_node; did '
     'you mean episodes?'),
    ('gyre_sim.sim_node', [], {'A': 1e308}, 'parameter A = 1e+308 is outside [0.0, 10.0]'),
    ('gyre_sim.sim_node', [], {'ranges.omega': [0.5, float('inf')]}, 'ranges.omega'),
    ('gyre_agent.policy_node', ['--controller', 'straight', '--noise-stdd', '0.1'], {},
     "unknown argument '--noise-stdd'; did you mean --noise-std?"),
    ('gyre_sim.viz_node', [], {'sinc': 'save'}, 'sinc is not a parameter of viz_node; did you '
     'mean sink?'),
    ('gyre_trainer.data.recorder_node', ['--out', 'x', '--split-size-mb', 'nan'], {},
     'split_size_mb'),
    ('gyre_trainer.data.recorder_node', ['--out', 'x', '--split-size-mb', '-1'], {},
     'split_size_mb out of range'),
    ('gyre_trainer.data.recorder_node', [], {}, 'parameter out (--out): the bag directory'),
])
def test_unknown_and_out_of_range_settings_are_refused_at_start(tmp_path, ros_domain, module,
                                                                 args, params, said):
    r = subprocess.run(node_command(module, args, params=params), env=ros_domain[1],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2 and said in r.stderr and 'Traceback' not in r.stderr, r.stderr
    assert not (tmp_path / 'x').exists()  # a refused recorder writes nothing


def test_recorder_takes_ros_parameters_from_a_params_file(tmp_path, ros_domain):
    params = tmp_path / 'rec.yaml'
    params.write_text(f'recorder_node:\n  ros__parameters:\n    out: {tmp_path / "bag"}\n'
                      '    topics: [odom, episode]\n    poll_period: 0.02\n')
    cmd = node_command('gyre_trainer.data.recorder_node', ros_args=['--params-file',
                                                                    str(params)])
    with processes([cmd], ros_domain[1], tmp_path / 'logs') as procs:
        deadline = time.monotonic() + 30
        while not (tmp_path / 'bag').exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert (tmp_path / 'bag').exists() and procs[0].poll() is None
        assert stop(procs[0]) == 0
    assert (tmp_path / 'bag' / 'metadata.yaml').exists()


def test_runtime_parameter_validation_and_sigint(tmp_path, ros_domain, listener_factory):
    from rcl_interfaces.msg import Parameter as ParamMsg, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    domain, env = ros_domain
    listener = listener_factory()
    sim = node_command('gyre_sim.sim_node', params={'episodes': 0})
    pol = node_command('gyre_agent.policy_node', ['--controller', 'straight'])
    with processes([pol, sim], env, tmp_path / 'logs') as procs:
        client = listener.node.create_client(SetParameters, '/sim_node/set_parameters')
        assert client.wait_for_service(timeout_sec=30)
        deadline = time.monotonic() + 60  # both nodes up (SIGINT during imports is Python's)
        while 'policy_node' not in listener.node.get_node_names():
            assert time.monotonic() < deadline, 'policy_node never appeared'
            time.sleep(0.1)

        def set_param(name, value, ptype):
            req = SetParameters.Request()
            v = ParameterValue(type=ptype)
            if ptype == ParameterType.PARAMETER_DOUBLE:
                v.double_value = value
            else:
                v.string_value = value
            req.parameters = [ParamMsg(name=name, value=v)]
            fut = client.call_async(req)
            end = time.monotonic() + 10
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.02)
            return fut.result().results[0]

        bad = set_param('real_time_factor', -1.0, ParameterType.PARAMETER_DOUBLE)
        assert not bad.successful and 'real_time_factor' in bad.reason
        bad = set_param('mode', 'realtime', ParameterType.PARAMETER_STRING)
        assert not bad.successful and 'read-only' in bad.reason
        good = set_param('noise.velocity_std', 0.01, ParameterType.PARAMETER_DOUBLE)
        assert good.successful
        bad = set_param('busy_poll', 0.5, ParameterType.PARAMETER_DOUBLE)
        assert not bad.successful and 'busy_poll out of range Min: 0.0, Max: 0.1' in bad.reason
        assert set_param('busy_poll', 0.0, ParameterType.PARAMETER_DOUBLE).successful
        time.sleep(1.0)
        codes = [stop(p) for p in reversed(procs)]
    assert codes == [0, 0]
    for log in (tmp_path / 'logs').glob('*.log'):
        assert 'Traceback' not in log.read_text(), log.read_text()[-2000:]


def test_colcon_build_yields_runnable_nodes(tmp_path, ros_domain):
    _, env = ros_domain
    colcon = pathlib.Path(sys.executable).with_name('colcon')
    r = subprocess.run([str(colcon), '--log-base', str(tmp_path / 'log'), 'build',
                        '--base-paths', str(REPO / 'ros_ws' / 'src'),
                        '--build-base', str(tmp_path / 'build'),
                        '--install-base', str(tmp_path / 'install')],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    sim = tmp_path / 'install/gyre_sim/lib/gyre_sim/sim_node'
    pol = tmp_path / 'install/gyre_agent/lib/gyre_agent/policy_node'
    assert sim.exists() and pol.exists()
    setup = tmp_path / 'install' / 'setup.bash'
    # set -m: a background job of a non-interactive shell would otherwise ignore SIGINT
    script = (f'set -m; source {setup} && {pol} --controller straight & '
              f'source {setup} && {sim} --ros-args -p episodes:=1 -p horizon:=100 && '
              'kill -INT %1 && wait %1')
    r = subprocess.run(['bash', '-c', script], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'episode 0: success=' in r.stderr + r.stdout
    shipped = tmp_path / 'install/gyre_agent/share/gyre_agent/checkpoints/velhist.pt'
    assert shipped.exists()
    # colcon test runs the package's own tests
    r = subprocess.run([str(colcon), '--log-base', str(tmp_path / 'log'), 'test',
                        '--base-paths', str(REPO / 'ros_ws' / 'src'),
                        '--build-base', str(tmp_path / 'build'),
                        '--install-base', str(tmp_path / 'install'),
                        '--packages-select', 'gyre_agent', '--event-handlers', 'console_direct+',
                        '--pytest-args', '-q', '-p', 'no:cacheprovider'],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert re.search(r'(\d+) passed', r.stdout) and int(
        re.search(r'(\d+) passed', r.stdout).group(1)) > 50, r.stdout[-2000:]


def test_oracle_runs_in_policy_node_as_in_process(tmp_path, ros_domain):
    """The oracle acts on readings; through DDS it decides exactly as in the evaluator."""
    from gyre_trainer.evaluation import evaluate, seeded_episodes
    domain, _ = ros_domain
    rows = run_closed_loop(['--controller', 'oracle'], 1, 11, workdir=str(tmp_path),
                           domain_id=domain)
    ref = evaluate(make_controller('oracle'), pinned=seeded_episodes('paper', 1, 11))
    assert rows[0]['hits'] == int(ref.hits[0])
    assert rows[0]['return'] == pytest.approx(float(ref.returns[0]), rel=1e-9)


def test_policy_node_from_ros_parameters_and_a_params_file(tmp_path, ros_domain,
                                                            listener_factory):
    """policy_node's checkpoint given only as a ROS parameter (a shipped name, from the
    params file the package installs) closes lockstep episodes; the file it loaded is its
    read-only parameter checkpoint_path."""
    from rcl_interfaces.srv import GetParameters
    _, env = ros_domain
    listener = listener_factory()
    params = REPO / 'src' / 'gyre_sim' / 'config' / 'lockstep_eval.yaml'
    summary = tmp_path / 'summary.jsonl'
    pol = node_command('gyre_agent.policy_node', ros_args=['--params-file', str(params)])
    sim = node_command('gyre_sim.sim_node', ros_args=[
        '--params-file', str(params), '-p', 'episodes:=1', '-p', 'horizon:=120',
        '-p', f'summary_path:={summary}'])
    with processes([pol, sim], env, tmp_path / 'logs') as procs:
        client = listener.node.create_client(GetParameters, '/policy_node/get_parameters')
        assert client.wait_for_service(timeout_sec=30)
        fut = client.call_async(GetParameters.Request(names=['checkpoint_path', 'ckpt',
                                                             'use_sim_time']))
        end = time.monotonic() + 10
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.02)
        path, ckpt, sim_time = fut.result().values
        assert path.string_value == str((REPO / 'checkpoints' / 'velhist.pt').resolve())
        assert ckpt.string_value == 'velhist.pt' and sim_time.bool_value
        assert procs[1].wait(120) == 0
    (row,) = [json.loads(x) for x in summary.read_text().splitlines()]
    assert row['steps'] == 120 and 'aborted' not in row
