"""gyre_sim.viz: colour scale, config checks, and tracks that tolerate commands arriving late."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import rrd_reader  # tests/rrd_reader.py (conftest puts tests/ on the path)

from gyre_agent.contract.episode import EpisodeInfo
from gyre_sim import render, viz
from gyre_sim.flow import sample_grid
from gyre_sim.flows import DoubleGyre
from gyre_sim.reward import reward_terms

INFO = EpisodeInfo(index=7, start_ns=5_000_000_000, dt_ns=100_000_000, horizon=40,
                   start=(0.3, 0.4), goal=(0.35, 0.42),
                   params=(('A', 0.1), ('eps', 0.3), ('omega', 1.2)),
                   preset='paper', seed=1)


def test_colourise_is_a_diverging_map_clipped_at_the_limit():
    c = render.colourise(np.array([-2.0, -1.0, 0.0, 1.0, 2.0]), 1.0)
    assert c.dtype == np.uint8 and c.shape == (5, 3)
    assert np.array_equal(c[0], c[1]) and np.array_equal(c[3], c[4])  # clipped
    assert c[1][2] > c[1][0] and c[3][0] > c[3][2]  # blue below zero, red above
    assert c[2].min() > 200  # near white at zero


def test_vorticity_limit_bounds_the_field():
    lim = render.vorticity_limit(DoubleGyre(), (0.1, 0.3, 1.2))
    for t in np.linspace(0, 20, 13):
        assert np.abs(sample_grid(t, 0.1, 0.3, 1.2, 201, 101).vorticity).max() <= lim * 1.02


@pytest.mark.parametrize('bad', [dict(field_nx=1), dict(flush_every=0), dict(field_period=0.0),
                                 dict(arrow_seconds=-1.0), dict(blueprint_tabs=0)])
def test_viz_config_rejects_bad_values(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        viz.VizConfig(**bad)


def test_open_recording_names_a_bad_sink_or_target(tmp_path):
    with pytest.raises(ValueError, match='printer'):
        viz.open_recording('t', 'printer')
    with pytest.raises(ValueError, match='does not exist'):
        viz.open_recording('t', 'save', str(tmp_path / 'no' / 'x.rrd'))


def _run_track(tmp_path, late: bool):
    """One short episode; late=True delivers every command after the next reading."""
    rec = viz.open_recording('t', 'save', str(tmp_path / f'late{late}.rrd'))
    track = viz.Track(viz.EpisodeScene(rec, INFO, 'robot1', viz.VizConfig(flush_every=3)))
    rng = np.random.default_rng(0)
    p = np.array(INFO.start)
    u = rng.uniform(-0.2, 0.2, (INFO.horizon, 2))
    positions = [p]
    for k in range(INFO.horizon + 1):
        track.step(k, positions[-1], np.zeros(2))
        if late and k > 0:
            track.command(k - 1, u[k - 1])
        if k < INFO.horizon:
            if not late:
                track.command(k, u[k])
            positions.append(positions[-1] + 0.1 * u[k])
    track.finish()
    rec.flush()
    rec.disconnect()
    pos = np.array(positions)
    terms = reward_terms(pos[1:], np.repeat(np.array(INFO.goal)[None], INFO.horizon, 0), u)
    return track, terms


@pytest.mark.parametrize('late', [False, True])
def test_track_scores_every_step_even_with_late_commands(tmp_path, late):
    track, terms = _run_track(tmp_path, late)
    assert track.cumulative_reward == pytest.approx(terms.reward.sum(), rel=1e-12)
    assert track.hits == int(terms.bonus.sum()) > 0
    path = str(tmp_path / f'late{late}.rrd')
    root = 'robot1/episode_0007'
    t, ret = rrd_reader.read_entity(path, f'{root}/metrics/robot/cumulative_reward',
                                    'Scalars:scalars')
    assert len(t) == INFO.horizon + 1 and t[0] == INFO.start_ns
    np.testing.assert_allclose([r[0] for r in ret][1:], np.cumsum(terms.reward), rtol=1e-12)
    t, _ = rrd_reader.read_entity(path, f'{root}/map/robot/command', 'Arrows2D:vectors')
    assert len(t) == INFO.horizon


def test_field_max_hz_skips_refreshes_that_come_too_soon(tmp_path):
    """Live views cap field redraws per wall second; the first of an episode always comes."""
    counts = {}
    for hz in (0.0, 1.0):
        rec = viz.open_recording('t', 'save', str(tmp_path / f'hz{hz}.rrd'))
        scene = viz.EpisodeScene(rec, INFO, '', viz.VizConfig(field_max_hz=hz))
        for k in range(INFO.horizon + 1):  # a whole episode in far less than a second
            scene.advance(k)
        scene.flush()  # the refreshes are drawn in one batch at the flush
        rec.flush()
        rec.disconnect()
        t, _ = rrd_reader.read_entity(str(tmp_path / f'hz{hz}.rrd'),
                               f'{viz.episode_root(INFO.index)}/map/field', 'Image:format')
        counts[hz] = len(t)
    assert counts == {0.0: 1 + int(INFO.horizon * INFO.dt / 0.5 + 1e-9), 1.0: 1}
    with pytest.raises(ValueError, match='field_max_hz'):
        viz.VizConfig(field_max_hz=-1.0)


def test_blueprint_keeps_the_most_recent_episode_tabs(tmp_path, monkeypatch):
    """The blueprint is re-sent at every episode start with at most blueprint_tabs tabs, so
    a long live run does not pay for all its past episodes each time."""
    import dataclasses
    from gyre_agent.contract.assembler import Step
    from gyre_agent.contract.readings import Readings
    sent = []
    real = viz.episode_blueprint
    monkeypatch.setattr(viz, 'episode_blueprint', lambda roots, *a, **k: (
        sent.append(list(roots)), real(roots, *a, **k))[1])
    rec = viz.open_recording('t', 'save', str(tmp_path / 'bp.rrd'))
    logger = viz.StreamLogger(rec, '', viz.VizConfig(blueprint_tabs=2))
    z = np.zeros(1)
    for e in range(4):
        info = dataclasses.replace(INFO, index=e, start_ns=INFO.start_ns + e * 41 * INFO.dt_ns)
        for k in range(3):
            r = Readings(np.array([k * info.dt]), np.array([[0.5, 0.5]]), np.array([info.goal]),
                         {'velocity': np.zeros((1, 2)), 'vorticity': np.zeros((1, 1))},
                         {n: z + v for n, v in info.params})
            logger.on_step(Step(info.start_ns + k * info.dt_ns, info, k, r))
    logger.finish()
    rec.disconnect()
    assert sent == [['episode_0000'], ['episode_0000', 'episode_0001'],
                    ['episode_0001', 'episode_0002'], ['episode_0002', 'episode_0003']]
    with pytest.raises(ValueError, match="blueprint = 'sometimes'"):
        viz.StreamLogger(rec, '', blueprint='sometimes')


@pytest.mark.parametrize('when', ['episode', 'finish'])
def test_a_fleets_loggers_send_one_blueprint_per_episode(tmp_path, monkeypatch, when):
    """The robots of a fleet share each episode's scene: its blueprint goes out once, not
    once per robot."""
    sent = []
    real = viz.episode_blueprint
    monkeypatch.setattr(viz, 'episode_blueprint', lambda roots, *a, **k: (
        sent.append(list(roots)), real(roots, *a, **k))[1])
    rec = viz.open_recording('t', 'save', str(tmp_path / 'fleet.rrd'))
    fleet = viz.FleetScenes()
    loggers = [viz.StreamLogger(rec, f'robot_{i}', blueprint=when, fleet=fleet)
               for i in range(3)]
    for e in range(2):
        info = dataclasses.replace(INFO, index=e, start_ns=INFO.start_ns + e * 41 * INFO.dt_ns)
        for log in loggers:
            log.on_steps(info, [0, 1], np.full((2, 2), 0.5))
    for log in loggers:
        log.finish()
    rec.disconnect()
    assert sent == ([['episode_0000'], ['episode_0000', 'episode_0001']] if when == 'episode'
                    else [['episode_0000', 'episode_0001']])


def test_batched_refreshes_equal_the_field_drawn_at_their_own_times(tmp_path):
    """Refreshes drawn together at a flush show, row by row, the vorticity image and flow
    arrows of their own time (not of the flush's)."""
    from gyre_sim.flow import fields
    path = str(tmp_path / 'batch.rrd')
    rec = viz.open_recording('t', 'save', path)
    cfg = viz.VizConfig(field_nx=24, arrows_nx=6)
    scene = viz.EpisodeScene(rec, INFO, '', cfg)
    for k in range(INFO.horizon + 1):
        scene.advance(k)
    scene.flush()
    rec.flush()
    rec.disconnect()
    root = viz.episode_root(INFO.index)
    tf, buf = rrd_reader.read_entity(path, f'{root}/map/field', 'Image:buffer')
    ta, vec = rrd_reader.read_entity(path, f'{root}/map/flow', 'Arrows2D:vectors')
    _, org = rrd_reader.read_entity(path, f'{root}/map/flow', 'Arrows2D:origins')
    assert len(tf) == len(ta) == 9 and list(tf) == list(ta)
    for t_ns, image, v, o in zip(tf, buf, vec, org):
        t = (t_ns - INFO.start_ns) / 1e9
        ff = fields(scene._gx, scene._gy, t, *INFO.param_values)
        want = render.colourise(ff.vorticity, scene.limit)
        np.testing.assert_array_equal(np.asarray(image[0], np.uint8), want.ravel())
        o = np.array(o, dtype=np.float64)
        here = fields(o[:, 0], o[:, 1], t, *INFO.param_values)
        np.testing.assert_allclose(np.array(v), np.stack([here.vx, here.vy], 1),
                                   rtol=1e-5, atol=1e-7)
