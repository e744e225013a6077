import numpy as np
import pytest

from gyre_sim.env import DoubleGyreNavEnv
from gyre_sim.simulator import SimConfig, Simulator


def test_episode_sequence_equals_env_resets():
    sim = Simulator(SimConfig(seed=9, preset='paper-literal'))
    env = DoubleGyreNavEnv('velocity', preset='paper-literal')
    for e in range(3):
        info = sim.begin_episode()
        _, einfo = env.reset(seed=9 if e == 0 else None)
        assert np.array_equal(info.start, einfo['start']) and dict(info.params)['A'] == einfo['A']
        assert info.start_ns == e * 801 * 10**8


def test_stamps_steps_and_summary():
    sim = Simulator(SimConfig(seed=1, horizon=5, episodes=1))
    info = sim.begin_episode()
    for k in range(5):
        assert sim.stamp_ns == info.start_ns + k * 10**8
        res = sim.step(np.array([0.5, -0.5]))
        assert np.array_equal(res.applied, [0.2, -0.2])
    assert res.done and sim.all_done and sim.finished[0]['episode'] == 0
    with pytest.raises(ValueError, match='NaN'):
        sim.step(np.array([np.nan, 0.0]))


@pytest.mark.parametrize('kw, match', [
    ({'mode': 'fast'}, 'mode'), ({'real_time_factor': 0.0}, 'real_time_factor'),
    ({'episodes': -1}, 'episodes'), ({'dt': -0.1}, 'dt'), ({'horizon': 0}, 'horizon'),
    ({'integrator': 'rk45'}, 'integrator'), ({'sensor_noise': (('velocity', -1.0),)}, 'noise'),
    ({'sensor_noise': (('sonar', 0.1),)}, 'no such sensor'),
    ({'pinned': (('goal', (3.0, 0.5)),)}, 'outside the domain'),
    ({'ranges': (('omega', (2.0, 1.0)),)}, 'empty'), ({'preset': 'x'}, 'unknown preset'),
])
def test_config_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**kw)


def test_sensor_noise_only_on_readings():
    clean = Simulator(SimConfig(seed=2))
    noisy = Simulator(SimConfig(seed=2, sensor_noise=(('velocity', 0.05),)))
    clean.begin_episode()
    noisy.begin_episode()
    rc, rn = clean.readings(), noisy.readings()
    assert not np.array_equal(rc.velocity, rn.velocity)
    assert np.array_equal(rc.vorticity, rn.vorticity)
    for s in (clean, noisy):
        s.step(np.array([0.1, 0.1]))
    assert np.array_equal(clean.core.position, noisy.core.position)


def test_neighbours_messages_hold_each_robots_nearest_fleet_mates():
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message

    from gyre_agent.contract import codec
    robots = ('a', 'b', 'c', 'd')
    sim = Simulator(SimConfig(seed=3, robots=robots, neighbours=2))
    sim.begin_episode()
    sim.step_fleet(np.full((4, 2), 0.1))
    encoders = [codec.Encoder(f'{r}/odom', f'{r}/base_link') for r in robots]
    pos = sim.core.position
    for i, messages in enumerate(sim.robot_messages(encoders)):
        topics = [t for t, _ in messages]
        assert topics[-1] == 'odom' and topics.count('neighbours') == 1
        msg = deserialize_message(dict(messages)['neighbours'], PoseArray)
        assert msg.header.frame_id == f'{robots[i]}/base_link'
        others = sorted((j for j in range(4) if j != i),
                        key=lambda j: np.hypot(*(pos[j] - pos[i])))[:2]
        want = np.concatenate([pos[j] - pos[i] for j in others])
        np.testing.assert_allclose(codec.neighbour_offsets(msg), want, atol=1e-15)
    plain = Simulator(SimConfig(seed=3, robots=robots))
    plain.begin_episode()
    assert all('neighbours' not in dict(m) for m in plain.robot_messages(encoders))
