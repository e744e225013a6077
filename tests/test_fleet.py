"""A fleet in one sim_node: N robots in one flow, one /clock, per-robot topics and frames,
lockstep over real processes (Fast DDS, localhost rule, own domain)."""
from __future__ import annotations

import collections
import json
import signal
import time

import numpy as np
import pytest

from gyre_agent.controllers import make_controller
from gyre_sim.env import NavigationCore
from gyre_agent.contract.topics import fleet_namespaces
from gyre_sim.simulator import SimConfig, Simulator
from gyre_trainer.closed_loop import node_command, processes

pytestmark = pytest.mark.ros


def min_pairwise_distance(position: np.ndarray) -> float:
    """The smallest distance between two of the robots at (N, 2) positions (inf for N < 2):
    the reference the simulator's min_separation is checked against."""
    if len(position) < 2:
        return float('inf')
    d = np.linalg.norm(position[:, None, :] - position[None, :, :], axis=-1)
    d[np.diag_indices(len(position))] = np.inf
    return float(d.min())


def fleet_rollout(actor, seed: int, robots: tuple[str, ...], horizon: int) -> np.ndarray:
    """Positions (N, horizon + 1, 2) of the fleet's first episode rolled out in-process:
    the simulator's draw, the env's NavigationCore, the actor on every robot."""
    sim = Simulator(SimConfig(seed=seed, horizon=horizon, robots=robots))
    core = NavigationCore(len(robots), actor.spec, sim.preset, horizon=horizon)
    obs = core.start(sim.draw_fleet_episode(), np.ones(len(robots), dtype=bool))
    pos = [core.position.copy()]
    for _ in range(horizon):
        obs, _ = core.step(actor.act(obs.astype(np.float32)))
        pos.append(core.position.copy())
    return np.stack(pos, axis=1)


def fleet_returns(actor, seed: int, robots: tuple[str, ...], horizon: int,
                  blind: bool = False) -> np.ndarray:
    """Each robot's return over the fleet's first episode rolled out in-process, and the
    fleet's smallest separation. blind: the actor's neighbour block zeroed (what it would
    do if the neighbours never reached it)."""
    sim = Simulator(SimConfig(seed=seed, horizon=horizon, robots=robots))
    core = NavigationCore(len(robots), actor.spec, sim.preset, horizon=horizon,
                          fleet=len(robots))
    near = slice(actor.spec.dim - 2 * actor.spec.neighbours, None)
    obs = core.start(sim.draw_fleet_episode(), np.ones(len(robots), dtype=bool))
    total, sep = np.zeros(len(robots)), min_pairwise_distance(core.position)
    for _ in range(horizon):
        if blind:
            obs[:, near] = 0.0
        obs, terms = core.step(actor.act(obs.astype(np.float32)))
        total += terms['reward']
        sep = min(sep, min_pairwise_distance(core.position))
    return total, sep


def trajectory(listener, ns: str, horizon: int) -> np.ndarray:
    info = listener.episodes[ns][0]
    out = np.full((horizon + 1, 2), np.nan)
    with listener.lock:
        for stamp, pos, _ in listener.odom[ns]:
            k = info.step_of(stamp)
            if k is not None:
                out[k] = pos
    return out


def test_fleet_names_and_config():
    assert fleet_namespaces(1) == ('',)
    assert fleet_namespaces(3) == ('robot_0', 'robot_1', 'robot_2')
    assert fleet_namespaces(1, ['a', 'b']) == ('a', 'b')
    for kw, match in [({'robots': ('a', 'a')}, 'repeat'), ({'robots': ('1x',)}, 'relative'),
                      ({'robots': ()}, '1 to')]:
        with pytest.raises(ValueError, match=match):
            SimConfig(**kw)
    with pytest.raises(ValueError, match='robot_names lists 2'):
        fleet_namespaces(3, ['a', 'b'])
    assert min_pairwise_distance(np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])) == 1.0


def test_a_fleet_shares_the_flow_and_one_robot_is_todays_simulator():
    one, fleet = Simulator(SimConfig(seed=4)), Simulator(SimConfig(seed=4, robots=('a', 'b')))
    one.begin_episode()
    fleet.begin_episode()
    a, b = fleet.infos
    assert a.params == b.params == one.info.params  # robot 0 draws as one robot does
    assert a.start == one.info.start and a.start != b.start
    res = fleet.step_fleet(np.array([[0.5, 0.0], [0.0, -0.5]]))
    assert res.applied.tolist() == [[0.2, 0.0], [0.0, -0.2]] and res.reward.shape == (2,)
    with pytest.raises(ValueError, match='fleet has 2'):
        fleet.step(np.zeros(2))
    rows = fleet.abort('test')
    assert [r['robot'] for r in rows] == ['a', 'b'] and rows[0]['min_separation'] > 0


def test_lockstep_fleet_each_robot_equals_the_in_process_rollout(tmp_path, ros_domain,
                                                                 listener_factory):
    """Three robots, one per-robot policy_node each (as on real robots), two controllers."""
    _, env = ros_domain
    robots, horizon, seed = ('robot_0', 'robot_1', 'robot_2'), 120, 5
    names = [f'/{r}' for r in robots]
    listener = listener_factory(namespaces=tuple(names))
    controllers = ['flow_compensating', 'straight', 'flow_compensating']
    summary = tmp_path / 'summary.jsonl'
    cmds = [node_command('gyre_agent.policy_node', ['--controller', c],
                         ros_args=['-r', f'__ns:={ns}']) for c, ns in zip(controllers, names)]
    cmds.append(node_command('gyre_sim.sim_node', params={
        'robots': 3, 'episodes': 1, 'seed': seed, 'horizon': horizon, 'wait_subscribers': 2,
        'summary_path': str(summary)}))
    with processes(cmds, env, tmp_path / 'logs') as procs:
        assert procs[-1].wait(timeout=120) == 0
    rows = [json.loads(line) for line in summary.read_text().splitlines()]
    assert [r['robot'] for r in rows] == list(robots)
    assert all(r['steps'] == horizon and r['timed_out'] == 0 and r['stale'] == 0
               for r in rows)
    assert len({r['min_separation'] for r in rows}) == 1
    for i, (ns, c) in enumerate(zip(names, controllers)):
        assert listener.wait_for_odom(ns, horizon + 1) >= horizon + 1, ns
        ros = trajectory(listener, ns, horizon)
        ref = fleet_rollout(make_controller(c), seed, robots, horizon)[i]
        assert not np.isnan(ros).any(), f'{ns}: a step is missing from odom'
        # every robot moves in the shared flow under its own policy, as in-process; a
        # controller that is not its own would give another trajectory
        assert np.max(np.abs(ros - ref)) <= 1e-9, ns
    positions = np.stack([trajectory(listener, ns, horizon) for ns in names], axis=1)
    want = min(min_pairwise_distance(p) for p in positions)
    assert rows[0]['min_separation'] == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize('policy', ['flow_compensating', 'velhist.pt'])
def test_one_policy_node_serves_the_fleet_batched(policy, tmp_path, ros_domain,
                                                 listener_factory):
    """One policy_node for three robots, one actor call per step for all of them (a long
    fleet_wait: every batch complete, so the rows equal the in-process batch bit for bit)."""
    _, env = ros_domain
    robots, horizon, seed = ('robot_0', 'robot_1', 'robot_2'), 100, 8
    names = [f'/{r}' for r in robots]
    listener = listener_factory(namespaces=tuple(names))
    flag = '--ckpt' if policy.endswith('.pt') else '--controller'
    cmds = [node_command('gyre_agent.policy_node', [flag, policy],
                         params={'robots': 3, 'fleet_wait': 1.0}),
            node_command('gyre_sim.sim_node', params={
                'robots': 3, 'episodes': 1, 'seed': seed, 'horizon': horizon,
                'wait_subscribers': 2})]
    with processes(cmds, env, tmp_path / 'logs') as procs:
        assert procs[1].wait(timeout=120) == 0
    log = (tmp_path / 'logs' / '0_gyre_agent.policy_node.log').read_text()
    assert 'serves 3 robots' in log
    if flag == '--ckpt':
        from gyre_agent.policy import Policy, resolve_checkpoint
        actor = Policy.load(resolve_checkpoint(policy))
    else:
        actor = make_controller(policy)
    ref = fleet_rollout(actor, seed, robots, horizon)
    for i, ns in enumerate(names):
        assert listener.wait_for_odom(ns, horizon + 1) >= horizon + 1, ns
        ros = trajectory(listener, ns, horizon)
        assert not np.isnan(ros).any(), f'{ns}: a step is missing from odom'
        assert np.max(np.abs(ros - ref[i])) <= 1e-9, ns


def test_fleet_topic_batches_a_step_in_one_message_each_way(tmp_path, ros_domain):
    """sim_node and policy_node with fleet_topic: every robot's readings of a step in one
    fleet/readings, the answers in one fleet/cmd; the same episode as in-process."""
    _, env = ros_domain
    robots, horizon, seed = fleet_namespaces(3), 120, 7
    summary = tmp_path / 'summary.jsonl'
    cmds = [node_command('gyre_agent.policy_node', ['--controller', 'flow_compensating'],
                         params={'robots': 3, 'fleet_topic': True}),
            node_command('gyre_sim.sim_node', params={
                'robots': 3, 'episodes': 1, 'seed': seed, 'horizon': horizon,
                'fleet_topic': True, 'summary_path': str(summary)})]
    with processes(cmds, env, tmp_path / 'logs') as procs:
        assert procs[-1].wait(timeout=120) == 0
    rows = [json.loads(line) for line in summary.read_text().splitlines()]
    assert [r['robot'] for r in rows] == list(robots)
    assert all(r['steps'] == horizon and r['timed_out'] == 0 and r['stale'] == 0 and
               r['command_publishers'] == ['/policy_node'] for r in rows)
    want, sep = fleet_returns(make_controller('flow_compensating'), seed, robots, horizon)
    np.testing.assert_allclose([r['return'] for r in rows], want, rtol=1e-12, atol=1e-12)
    assert rows[0]['min_separation'] == pytest.approx(sep, abs=1e-12)


def neighbours_checkpoint(path, k: int):
    """An untrained velocity actor observing k neighbours (its commands depend on them)."""
    import torch

    from gyre_agent.observations import ObservationSpec, normalisation
    from gyre_agent.policy import ActorMLP, Policy
    spec = ObservationSpec('velocity', neighbours=k)
    torch.manual_seed(3)
    actor = ActorMLP(spec.dim, (32, 32))
    loc, scale = normalisation(spec, 0.1)
    actor.obs_loc.copy_(torch.from_numpy(loc))
    actor.obs_scale.copy_(torch.from_numpy(scale / 4))  # a sharper response to the offsets
    policy = Policy(spec, actor, {'name': 'untrained'}, (32, 32))
    policy.save(path)
    return Policy.load(path)


@pytest.mark.parametrize('fleet_topic', [False, True])
def test_a_policy_with_neighbours_reads_them_from_sim_node(fleet_topic, tmp_path, ros_domain):
    """sim_node neighbours:=2 publishes each robot's two nearest fleet-mates (per robot, or
    as fleet/readings columns); one policy_node runs a neighbours checkpoint on them: every
    robot's return equals the in-process fleet env's, which the neighbours change. (Per robot
    the simulator is recording_sim_node, whose bag then holds every robot's neighbours.)"""
    from gyre_trainer.data.mcap import read_messages
    _, env = ros_domain
    robots, horizon, seed = fleet_namespaces(3), 80, 11
    actor = neighbours_checkpoint(tmp_path / 'near.pt', 2)
    summary, bag = tmp_path / 'summary.jsonl', tmp_path / 'bag'
    sim = ('gyre_sim.sim_node', []) if fleet_topic else \
        ('gyre_trainer.data.recording_sim_node', ['--record', str(bag)])
    cmds = [node_command('gyre_agent.policy_node', ['--ckpt', str(tmp_path / 'near.pt')],
                         params={'robots': 3, 'fleet_wait': 1.0, 'fleet_topic': fleet_topic}),
            node_command(sim[0], sim[1], params={
                'robots': 3, 'neighbours': 2, 'episodes': 1, 'seed': seed,
                'horizon': horizon, 'fleet_topic': fleet_topic, 'summary_path': str(summary)})]
    with processes(cmds, env, tmp_path / 'logs') as procs:
        assert procs[-1].wait(timeout=120) == 0
    assert 'observes 2 neighbours' in (tmp_path / 'logs' /
                                       '0_gyre_agent.policy_node.log').read_text()
    rows = [json.loads(line) for line in summary.read_text().splitlines()]
    assert all(r['steps'] == horizon and r['timed_out'] == 0 for r in rows)
    got = [r['return'] for r in rows]
    want, sep = fleet_returns(actor, seed, robots, horizon)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert rows[0]['min_separation'] == pytest.approx(sep, abs=1e-12)
    blind, _ = fleet_returns(actor, seed, robots, horizon, blind=True)
    assert np.max(np.abs(blind - want)) > 1e-3, 'the test actor ignores its neighbours'
    if not fleet_topic:
        counts = collections.Counter(m.topic for m in read_messages([bag]))
        assert all(counts[f'/{r}/neighbours'] == horizon + 1 for r in robots), counts


def test_neighbours_are_refused_by_name():
    with pytest.raises(ValueError, match=r'neighbours must be an integer in \[0, robots - 1 = 1'):
        SimConfig(robots=('a', 'b'), neighbours=2)
    with pytest.raises(ValueError, match='robots - 1 = 0'):
        SimConfig(neighbours=1)
    sim = Simulator(SimConfig(robots=('a', 'b', 'c'), neighbours=2))
    with pytest.raises(ValueError, match='neighbours cannot change'):
        sim.reconfigure(SimConfig(robots=('a', 'b', 'c'), neighbours=1))


def test_a_robot_whose_policy_dies_holds_still_and_the_fleet_goes_on(tmp_path, ros_domain,
                                                                     listener_factory):
    """robot_1's policy is killed mid-episode and restarted: robot_0 keeps stepping (no step
    waits longer than lockstep_timeout), robot_1's missing answers are counted as timed_out,
    and it answers again after the restart."""
    _, env = ros_domain
    listener = listener_factory(namespaces=('/robot_0', '/robot_1'))
    summary = tmp_path / 'summary.jsonl'
    policy = [node_command('gyre_agent.policy_node', ['--controller', 'straight'],
                           ros_args=['-r', f'__ns:=/robot_{i}']) for i in range(2)]
    sim = node_command('gyre_sim.sim_node', params={
        'robots': 2, 'episodes': 1, 'wait_subscribers': 2, 'lockstep_timeout': 0.4,
        'summary_path': str(summary)})

    def steps() -> int:
        with listener.lock:
            return len(listener.odom['/robot_0'])

    with processes([*policy, sim], env, tmp_path / 'logs') as procs:
        deadline = time.monotonic() + 60
        while steps() < 50 and time.monotonic() < deadline:
            time.sleep(0.01)
        procs[1].send_signal(signal.SIGINT)
        assert procs[1].wait(timeout=20) == 0
        before = steps()
        time.sleep(2.0)
        assert steps() - before >= 3, 'robot_0 stalled with robot_1'
        with processes([policy[1]], env, tmp_path / 'logs2'):
            assert procs[2].wait(timeout=180) == 0
    rows = {r['robot']: r for r in map(json.loads, summary.read_text().splitlines())}
    # robot_0's own answers are not late for robot_1's absence (one may be, on a loaded
    # machine: its policy is a process of its own that the scheduler can hold back 0.4 s)
    assert rows['robot_0']['timed_out'] <= 2 and rows['robot_0']['steps'] == 800
    assert rows['robot_1']['timed_out'] >= 4
    assert rows['robot_1']['timed_out'] < 500, 'the restarted policy answers again'
    assert 'hold still' in (tmp_path / 'logs' / '2_gyre_sim.sim_node.log').read_text()


def test_a_fleet_recorded_into_one_bag_gives_every_robots_transitions(tmp_path, ros_domain,
                                                                      cli):
    """recorder_node robots:=2 writes both robots' topics into one bag; the offline dataset
    reads each robot's episodes from it (gyre train-offline --namespace robot_0,robot_1),
    the neighbours topic (sim_node neighbours:=1) included; gyre viz draws each fleet
    episode once with a track per robot."""
    from gyre_agent.observations import ObservationSpec
    from gyre_agent.contract.assembler import Step
    from gyre_trainer.data.dataset import build_transitions, replay_steps
    from gyre_trainer.data.mcap import read_messages
    from gyre_trainer.training.offline import load_transitions
    _, env = ros_domain
    bag, horizon = tmp_path / 'bag', 60
    cmds = [node_command('gyre_agent.policy_node', ['--controller', 'flow_compensating'],
                         params={'robots': 2}),
            node_command('gyre_trainer.data.recorder_node', ['--out', str(bag)],
                         params={'robots': 2}),
            node_command('gyre_sim.sim_node', params={
                'robots': 2, 'episodes': 2, 'horizon': horizon, 'wait_subscribers': 2,
                'neighbours': 1})]
    with processes(cmds, env, tmp_path / 'logs') as procs:
        assert procs[2].wait(timeout=120) == 0
        time.sleep(1.0)  # the recorder takes in the last messages
    spec = ObservationSpec('velocity_history', 3)
    near = ObservationSpec('velocity_history', 3, neighbours=1)
    actions, offsets = [], []
    for ns in ('robot_0', 'robot_1'):
        (trans, with_near), report = build_transitions(read_messages([bag]), [spec, near], ns)
        assert report['episodes_complete'] == 2 and len(trans) == 2 * horizon, (ns, report)
        assert np.array_equal(with_near.obs[:, :spec.dim], trans.obs)
        actions.append(trans.action)
        offsets.append(with_near.obs[:, spec.dim:])
    assert not np.array_equal(actions[0], actions[1])  # two robots, two trajectories
    # with two robots each one's neighbour is the other: the offset is the other's position
    # minus its own, at every recorded step
    pos = {ns: np.array([s.readings.position[0] for s in replay_steps(
        read_messages([bag]), frozenset(), ns) if isinstance(s, Step) and s.k < horizon])
        for ns in ('robot_0', 'robot_1')}
    np.testing.assert_allclose(offsets[0], pos['robot_1'] - pos['robot_0'], atol=1e-6)
    np.testing.assert_allclose(offsets[1], pos['robot_0'] - pos['robot_1'], atol=1e-6)
    both, report = load_transitions([str(bag)], spec, 'robot_0,robot_1')
    assert len(both) == 4 * horizon and report['episodes_complete'] == 4
    rrd = tmp_path / 'fleet.rrd'
    assert cli('viz', str(bag), '--out', str(rrd)).returncode == 0
    import rrd_reader  # tests/rrd_reader.py
    paths = rrd_reader.entity_paths(str(rrd))
    for e in ('episode_0000', 'episode_0001'):
        assert {f'{e}/map/field', f'{e}/map/robot_0/position',
                f'{e}/map/robot_1/position'} <= paths, e
    assert not any(p.startswith('robot_') for p in paths)  # no scene per robot
    assert rrd_reader.blueprint_map_views(str(rrd)) == ['episode_0000', 'episode_0001']


def test_viz_node_draws_a_live_fleet_in_one_scene(tmp_path, ros_domain):
    """viz_node robots:=2 beside a fleet: each fleet episode one subtree, the field once, a
    track per robot."""
    import rrd_reader  # tests/rrd_reader.py
    _, env = ros_domain
    rrd = tmp_path / 'live.rrd'
    cmds = [node_command('gyre_agent.policy_node', ['--controller', 'straight'],
                         params={'robots': 2}),
            node_command('gyre_sim.viz_node', params={'robots': 2, 'sink': 'save',
                                                      'target': str(rrd), 'reliable': True}),
            node_command('gyre_sim.sim_node', params={
                'robots': 2, 'episodes': 1, 'horizon': 50, 'wait_subscribers': 2})]
    with processes(cmds, env, tmp_path / 'logs') as procs:
        assert procs[2].wait(timeout=120) == 0
        time.sleep(1.0)
    paths = rrd_reader.entity_paths(str(rrd))
    assert {'episode_0000/map/field', 'episode_0000/map/robot_0/position',
            'episode_0000/map/robot_1/position'} <= paths
    t, pos = rrd_reader.read_entity(str(rrd), 'episode_0000/map/robot_1/position',
                                    'Points2D:positions')
    assert len(t) == 51
    assert rrd_reader.blueprint_map_views(str(rrd)) == ['episode_0000']
