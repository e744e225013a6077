"""Any flow through the commands, and the double gyre unchanged behind the flow interface:
a CF current field written here with xarray alone (not the project's writers) runs through
`gyre flow check`, `gyre eval --flow` and a short `gyre train --flow`; files with wrong units
or a missing variable are refused by name; a generated turbulence file reads back as the
periodic task domain; results/paper-blind's per-episode test successes reproduce."""
from __future__ import annotations

import json

import numpy as np
import pytest

from gyre_trainer.cli import main

xr = pytest.importorskip('xarray')


def current_field(path, units='m/s', drop_v=False):
    """An eastward current of 0.15-0.2 m/s sheared along y on a 2 x 1 m grid, times in
    seconds, named as an ocean model would (uo / vo with CF standard names)."""
    x = np.linspace(0.0, 2.0, 41)
    y = np.linspace(0.0, 1.0, 21)
    t = np.arange(0.0, 100.0, 10.0)
    uo = np.broadcast_to(0.15 + 0.05 * y[None, :, None], (len(t), len(y), len(x)))
    vo = np.zeros_like(uo)
    data = {'uo': (('time', 'y', 'x'), uo.copy(),
                   {'units': units, 'standard_name': 'eastward_sea_water_velocity'})}
    if not drop_v:
        data['vo'] = (('time', 'y', 'x'), vo,
                      {'units': units, 'standard_name': 'northward_sea_water_velocity'})
    xr.Dataset(data, coords={'time': ('time', t, {'units': 's'}),
                             'y': ('y', y, {'units': 'm'}),
                             'x': ('x', x, {'units': 'm'})}).to_netcdf(path)
    return str(path)


@pytest.mark.slow  # trains
def test_a_users_current_field_through_check_eval_and_train(tmp_path, capsys):
    f = current_field(tmp_path / 'current.nc')
    assert main(['flow', 'check', f]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info['domain_m'] == [0.0, 2.0, 0.0, 1.0] and info['parameters'] == []
    assert abs(info['rms_speed_m_s'] - np.sqrt(np.mean((0.15 + 0.05 * np.linspace(0, 1, 21))
                                                       ** 2))) < 1e-9
    out = tmp_path / 'eval.json'
    assert main(['eval', '--controller', 'straight', '--controller', 'flow_compensating',
                 '--ckpt', 'velhist.pt', '--episodes', '40', '--flow', f, '--json', str(out),
                 '--no-progress']) == 0
    rows = json.loads(out.read_text())
    assert {r['flow'] for r in rows} == {'gridded:current.nc'} and len(rows) == 3
    in_current = {r['name']: r['success_rate'] for r in rows}
    base = tmp_path / 'base.json'
    assert main(['eval', '--controller', 'straight', '--episodes', '40', '--json', str(base),
                 '--no-progress']) == 0
    in_gyre = json.loads(base.read_text())[0]
    assert in_gyre['flow'] == 'double_gyre:closed form'
    # the same 40 episodes: a steady current slower than the robot's top speed is easy for
    # a controller that heads for the goal; the double gyre, three times faster, is not
    assert in_current['straight'] > in_gyre['success_rate'] + 0.2
    # parameters the flow does not have are refused by name
    assert main(['eval', '--ckpt', 'velhist.pt', '--episodes', '4', '--flow', f,
                 '--no-progress', '--store']) == 2
    assert 'not with --flow' in capsys.readouterr().err
    run = tmp_path / 'run'
    assert main(['train', '--observation', 'velocity', '--seeds', '1', '--episodes', '16',
                 '--warmup-episodes', '8', '--eval-every', '16', '--eval-episodes', '8',
                 '--flow', f, '--out', str(run), '--no-progress']) == 0
    from gyre_agent.policy import Policy
    meta = Policy.load(run / 'velocity_s1' / 'policy.pt').metadata
    assert meta['flow'] == 'gridded:current.nc' and len(meta['flow_hash']) == 16


@pytest.mark.parametrize('kwargs, said', [
    ({'units': 'furlongs per fortnight'}, "uo has units 'furlongs per fortnight'"),
    ({'drop_v': True}, 'no northward (v) velocity'),
])
def test_bad_current_files_are_refused_by_name(tmp_path, capsys, kwargs, said):
    f = current_field(tmp_path / 'bad.nc', **kwargs)
    assert main(['eval', '--controller', 'straight', '--episodes', '4', '--flow', f,
                 '--no-progress']) == 2
    err = capsys.readouterr().err
    assert said in err and 'bad.nc' in err and 'Traceback' not in err
    assert main(['flow', 'check', f]) == 2


def test_generated_turbulence_is_the_periodic_task_domain(tmp_path, capsys):
    f = str(tmp_path / 'turb.nc')
    assert main(['flow', 'generate', f, '--nx', '32', '--duration', '2', '--spin-up', '2']) == 0
    assert json.loads(capsys.readouterr().out)['frames'] == 5
    assert main(['flow', 'check', f]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info['domain_m'] == [0.0, 2.0, 0.0, 1.0] and info['periodic'] == 'xy'
    assert abs(info['rms_speed_m_s'] - 0.2236) < 1e-4  # scaled so (float32 frames)
    assert main(['flow', 'generate', str(tmp_path / 'x.txt')]) == 2


@pytest.mark.parametrize('agent', ['velocity_s1', 'vorticity_history_m10_s5'])
def test_the_paper_blind_test_figures_reproduce_behind_the_flow_interface(agent):
    """The first 200 of the 5,000 held-out test episodes of results/paper-blind: the same
    successes, episode by episode, through the flow interface."""
    import json
    import pathlib
    from gyre_agent.policy import Policy
    from gyre_sim.flows import load_flow
    from gyre_trainer.evaluation import evaluate
    root = pathlib.Path(__file__).resolve().parents[1] / 'results' / 'paper-blind'
    stored = json.loads((root / 'eval' / f'{agent}.json').read_text())
    res = evaluate(Policy.load(root / 'policies' / f'{agent}.pt'), 'paper', 200,
                   flow=load_flow('double_gyre'))
    got = ''.join('1' if s else '0' for s in res.success)
    assert got == stored['success_bits'][:200]


@pytest.mark.slow  # an experiment grid
def test_the_blind_grid_in_a_flow_file_and_the_paper_grid_refused(tmp_path, capsys):
    f = current_field(tmp_path / 'current.nc')
    out = tmp_path / 'grid'
    assert main(['experiment', 'paper', '--budget', 'smoke', '--flow', f,
                 '--out', str(out)]) == 2
    assert 'use the blind grid' in capsys.readouterr().err and not out.exists()
    assert main(['experiment', 'blind', '--budget', 'smoke', '--flow', f, '--threads', '1',
                 '--out', str(out)]) == 0
    results = json.loads((out / 'results.json').read_text())
    assert results['flow']['id'] == 'gridded:current.nc' and results['other_preset'] is None
    assert not list((out / 'baselines').glob('*@*.json'))
    conditions = set(json.loads((out / 'robustness' / 'straight.json').read_text()))
    assert 'action_delay=1' in conditions and not any(c.startswith(('A=', 'omega='))
                                                      for c in conditions)
    from gyre_agent.policy import Policy
    meta = Policy.load(out / 'policies' / 'naive_s1.pt').metadata
    assert meta['flow'] == 'gridded:current.nc'
    figures = {p.name for p in (out / 'figures').glob('*.png')}
    assert 'trajectory_velhist_vs_naive.png' in figures and 'robustness_A.png' not in figures
    assert 'Flow: `gridded:current.nc`' in (out / 'report.md').read_text()
    # the straight controller in the steady current: the same as gyre eval --flow gives
    straight = json.loads((out / 'baselines' / 'straight.json').read_text())
    assert straight['success_rate'] > 0.5
    # its agents are this flow's: taken into a double-gyre grid they are refused by name
    assert main(['experiment', 'blind', '--budget', 'smoke', '--train-from', str(out / 'train'),
                 '--out', str(tmp_path / 'elsewhere')]) == 2
    assert 'was trained in flow gridded:current.nc' in capsys.readouterr().err
    # the folder is this flow's: the double gyre into it is refused by name
    capsys.readouterr()
    assert main(['experiment', 'blind', '--budget', 'smoke', '--out', str(out)]) == 2
    assert 'or flow' in capsys.readouterr().err
