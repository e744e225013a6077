"""scripts/flow_transfer.py, the transfer table of results/flows: actors split over runs and
merged into one table, the gridded copy tested against its closed form, bad input named."""
from __future__ import annotations

import json

import pytest



@pytest.fixture
def transfer(script):
    return script('flow_transfer.py')


def test_two_split_runs_merge_into_one_table(tmp_path, transfer):
    for name, json_name in (('straight', 'a.json'), ('naive', 'b.json')):
        out = transfer('--episodes', 12, '--only', name, '--out', tmp_path, '--json', json_name)
        assert out.returncode == 0, out.stderr
    merged = transfer('--out', tmp_path, '--merge', tmp_path / 'a.json', tmp_path / 'b.json')
    assert merged.returncode == 0, merged.stderr
    table = json.loads((tmp_path / 'transfer.json').read_text())
    flows = ['double_gyre', 'double_gyre fixed', 'gridded copy']
    assert [(r['flow'], r['name']) for r in table['rows']] == [
        (f, n) for f in flows for n in ('straight',)] + [(f, 'naive') for f in flows]
    assert all(r['episodes'] == 12 for r in table['rows'])
    # the closed form and its gridded copy on the same episodes (the flow interface's check)
    tests = table['gridded_copy_vs_closed_form_mcnemar']
    assert set(tests) == {'straight', 'naive'}
    assert all(t['episodes'] == 12 and 0 <= t['p'] <= 1 for t in tests.values())
    assert '| straight |' in merged.stdout and '| naive |' in merged.stdout


def test_bad_input_is_named(tmp_path, transfer):
    out = transfer('--out', tmp_path, '--only', 'nobody')
    assert out.returncode == 2 and "--only: no actor ['nobody']" in out.stderr
    out = transfer('--out', tmp_path, '--policy', 'x.pt')
    assert out.returncode == 2 and "--policy 'x.pt': expected NAME=CHECKPOINT" in out.stderr
    out = transfer('--out', tmp_path, '--policy', 'mine=nowhere/x.pt')
    assert out.returncode == 2 and 'nowhere/x.pt' in out.stderr
    assert 'Traceback' not in out.stderr
    out = transfer('--out', tmp_path, '--turbulence', tmp_path / 'missing.nc')
    assert out.returncode == 2 and 'missing.nc' in out.stderr and 'Traceback' not in out.stderr
    (tmp_path / 'torn.json').write_text('{"rows": [')
    out = transfer('--out', tmp_path, '--merge', tmp_path / 'torn.json')
    assert out.returncode == 2 and 'torn.json: not a transfer file' in out.stderr
