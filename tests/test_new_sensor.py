"""A sensor added in the test alone (docs/recipes.md): one row of the sensor table, its
reading function, and a kind that reads it. It goes through the env, a recorded bag (what
sim_node publishes, written by the recorder's BagSink) and the dataset builder, and the
builder's transitions are the env's, bit for bit."""
from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from gyre_agent.contract import codec, sensors, topics
from gyre_agent.controllers import make_controller
from gyre_agent.observations import ObservationSpec
from gyre_agent.policy import normalisation
from gyre_sim import flow
from gyre_sim.env import DoubleGyreNavEnv
from gyre_sim.sensors import register_reading, unregister_reading
from gyre_sim.simulator import SimConfig, Simulator
from gyre_trainer.data.dataset import build_transitions
from gyre_trainer.data.mcap import read_messages

STREAM = sensors.Sensor('stream', 'flow/stream', ('z',), ('psi',), 'm^2/s',
                        lambda strength: max(strength, 1e-3), 'stream function at the robot')
KIND = sensors.Kind('stream_history', 'stream', history=True)


@pytest.fixture
def stream_sensor():
    def psi(x, y, t, params, ff):
        return flow.stream_function(x, y, t, params['A'], params['eps'], params['omega'])[:, None]

    with sensors.registered(STREAM, KIND):
        register_reading('stream', psi)
        try:
            yield
        finally:
            unregister_reading('stream')


def test_a_toy_sensor_through_env_bag_and_dataset(stream_sensor, tmp_path):
    from gyre_trainer.data.recorder_node import BagSink
    spec = ObservationSpec('stream_history', 3)
    assert spec.dim == 2 + 3 and spec.needs == {'stream'}
    assert spec.feature_names() == ['d_x', 'd_y', 'psi[t]', 'psi[t-1]', 'psi[t-2]']
    assert topics.topic('flow/stream').msg_type == 'geometry_msgs/msg/Vector3Stamped'
    loc, scale = normalisation(spec, strength=0.1)
    assert list(scale[2:]) == pytest.approx([0.1] * 3)

    # the env: the reading is the stream function at the robot, remembered for 3 steps
    env = DoubleGyreNavEnv(spec, horizon=30)
    obs, info = env.reset(seed=4)
    straight = make_controller('straight', ObservationSpec('naive'))
    env_obs, actions = [obs], []
    for k in range(30):
        d = env.core.position - env.core.episodes.goal
        u = straight.act(np.concatenate([[[k * 0.1]], d], 1))[0]
        obs, *_ = env.step(u)
        env_obs.append(obs)
        actions.append(u)
    x, y = env.core.position[0]
    ep = env.core.episodes
    want = flow.stream_function(x, y, 3.0, *ep.params[0])
    assert env_obs[-1][2] == np.float32(want)

    # a recording of the same episode: the simulator's own messages, the recorder's writer
    sim = Simulator(SimConfig(seed=4, horizon=30, episodes=1))
    enc = codec.Encoder()
    sink = BagSink(tmp_path / 'bag')
    t_ns = [0]

    def write(name: str, data: bytes) -> None:
        t_ns[0] += 1
        sink.write('/' + name.lstrip('/'), topics.topic(name).msg_type, t_ns[0], data)

    sim.begin_episode()
    for name, msg in sim.episode_messages():
        write(name, bytes(serialize_message(msg)))
    for name, data in sim.reading_messages(enc):
        write(name, data)
    for u in actions:
        ns = sim.stamp_ns
        res = sim.step(u)
        write(topics.CMD_APPLIED, enc.twist_stamped(ns, res.applied))
        for name, data in sim.reading_messages(enc):
            write(name, data)
    sink.close()
    seen = {m.topic for m in read_messages([tmp_path / 'bag'])}
    assert '/flow/stream' in seen and '/flow/velocity' in seen

    # the dataset builder reads the new topic from the table and rebuilds the env's vectors
    (trans,), report = build_transitions(read_messages([tmp_path / 'bag']), [spec])
    assert report['episodes_complete'] == 1 and not report['skipped']
    np.testing.assert_array_equal(trans.obs, np.stack(env_obs[:-1]))
    np.testing.assert_array_equal(trans.next_obs, np.stack(env_obs[1:]))
    np.testing.assert_array_equal(trans.action, np.stack(actions))
    assert math.isclose(float(trans.reward.sum()),
                        float(sum(r for r in _env_rewards(spec, actions))), rel_tol=1e-12)


def _env_rewards(spec, actions):
    env = DoubleGyreNavEnv(spec, horizon=30)
    env.reset(seed=4)
    for u in actions:
        yield env.step(u)[1]


def test_a_kind_needs_a_registered_sensor():
    with pytest.raises(ValueError, match="no sensor 'sonar'"):
        sensors.register_kind(sensors.Kind('sonar_history', 'sonar', history=True))
    with pytest.raises(ValueError, match='topic'):
        sensors.register_sensor(sensors.Sensor('v2', 'flow/velocity', ('x',), ('v',), 'm/s',
                                               lambda a: 1.0, 'duplicate topic'))
    with pytest.raises(ValueError, match="unknown observation kind 'stream_history'"):
        ObservationSpec('stream_history')  # not registered outside the fixture
