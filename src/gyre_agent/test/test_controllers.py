import numpy as np
import pytest

from gyre_agent.controllers import make_controller
from gyre_agent.observations import ObservationSpec


def test_straight_points_at_goal_with_full_thrust():
    c = make_controller('straight', ObservationSpec('naive'))
    obs = np.array([[5.0, 0.4, -0.1], [0.0, 0.0, 0.0], [1.0, -0.3, 0.3]])
    u = c.act(obs)
    np.testing.assert_allclose(u, [[-0.2, 0.05], [0.0, 0.0], [0.2, -0.2]])


def test_flow_compensating_cancels_flow_within_saturation():
    c = make_controller('flow_compensating', ObservationSpec('velocity_history', 3))
    obs = np.zeros((2, 8))
    obs[0, :4] = [1.0, 0.0, 0.05, -0.05]
    obs[1, :4] = [0.0, -1.0, -0.5, 0.5]
    u = c.act(obs)
    np.testing.assert_allclose(u, [[-0.2, 0.05], [0.2, -0.2]])
    assert np.all(np.abs(c.act(np.random.default_rng(0).normal(0, 3, (100, 8)))) <= 0.2)


def test_bad_input():
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        make_controller('pid')
    with pytest.raises(ValueError, match='needs a velocity observation'):
        make_controller('flow_compensating', ObservationSpec('vorticity'))
    with pytest.raises(ValueError, match=r'\(N, 4\)'):
        make_controller('straight').act(np.zeros((3, 5)))
