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
