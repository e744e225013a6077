"""The gyre command's settings: one mechanism from the config dataclasses to flags, help and
config files, with every range checked and every refusal naming the flag or file key."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gyre_trainer.cli import main, parse
from gyre_trainer.cli.flags import build
from gyre_trainer.configs import LoopConfig, OfflineConfig, RunConfig, TD3Config


def refused(capsys, argv) -> str:
    assert main(argv) == 2
    return capsys.readouterr().err


def test_help_and_version_import_no_torch():
    code = ('import sys; from gyre_trainer.cli import build_parser; '
            'build_parser().format_help(); print("torch" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == 'False'
    v = subprocess.run([sys.executable, '-m', 'gyre_trainer.cli', '--version'],
                       capture_output=True, text=True)
    assert v.returncode == 0 and v.stdout.startswith('gyre ')


@pytest.mark.parametrize('argv, message', [
    (['--learning-rate', 'inf'], '--learning-rate inf: must be a finite number'),
    (['--exploration-noise', 'inf'], '--exploration-noise inf: must be a finite number'),
    (['--hidden', '10000000'], '--hidden 10000000: must be in [1, 4,096]'),
    (['--envs-per-agent', '100000000'], '--envs-per-agent 100000000: must be in [1, 4,096]'),
    (['--buffer-size', '10000000000000'], '--buffer-size 10000000000000: must be in'),
    (['--eval-every', '-5'], '--eval-every -5: must be in [0,'),
    (['--gamma', '1'], '--gamma 1.0: must be in [0, 0.9999]'),
    # a memoryless kind would silently train with M = 1
    (['--observation', 'velocity', '--memory', '10'],
     '--memory 10: --observation velocity has no memory'),
])
def test_out_of_range_settings_are_refused_by_flag(capsys, tmp_path, argv, message):
    err = refused(capsys, ['train', '--out', str(tmp_path / 'x'), *argv])
    assert message in err, err
    assert not (tmp_path / 'x').exists()


def test_type_errors_and_huge_memories_are_refused_by_argparse(capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        parse(['train', '--out', str(tmp_path), '--buffer-size', '1e13'])
    assert e.value.code == 2 and "'1e13' is not an integer" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse(['train', '--out', str(tmp_path), '--memory', '1000000'])
    assert '1000000 must be <= 800' in capsys.readouterr().err


@pytest.mark.parametrize('text, message', [
    ('eval_every: -5\n', 'eval_every -5: must be in [0,'),
    ('learning-rate: .inf\n', 'learning_rate inf: must be a finite number'),
    ('hidden: 64.5\n', "hidden: '64.5' is not an integer"),
    ('preset: nowhere\n', "preset: 'nowhere' is not one of"),
    ('bf16: 3\n', 'bf16: 3 is not true or false'),
    ('no_such_setting: 1\n', "unknown settings ['no_such_setting']"),
])
def test_a_config_file_meets_the_flags_checks(capsys, tmp_path, text, message):
    cfg = tmp_path / 'c.yaml'
    cfg.write_text(text)
    try:
        code = main(['train', '--config', str(cfg), '--out', str(tmp_path / 'x')])
    except SystemExit as e:  # refused while parsing
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and str(cfg) in err and message in err, err
    assert not (tmp_path / 'x').exists()


def test_config_file_then_flags_and_sections(tmp_path):
    cfg = tmp_path / 'c.toml'
    cfg.write_text('[td3]\nlearning_rate = 1e-4\nhidden = 64\n[run]\neval-every = 0\n')
    args = parse(['train', '--config', str(cfg), '--hidden', '32', '--out', str(tmp_path)])
    td3, run = build(TD3Config, args), build(RunConfig, args, out=args.out)
    assert (td3.learning_rate, td3.hidden, run.eval_every) == (1e-4, 32, 0)


def test_every_training_command_takes_the_td3_flags(tmp_path):
    off = parse(['train-offline', '--bags', 'b', '--out', 'p.pt', '--learning-rate', '1e-4',
                 '--hidden', '64', '--algo', 'td3', '--updates', '10'])
    assert build(TD3Config, off).learning_rate == 1e-4
    assert build(OfflineConfig, off, out=off.out).algo == 'td3'
    loop = parse(['loop', '--out', str(tmp_path), '--batch-size', '64', '--iterations', '1',
                  '--domain-id', '42', '--observation', 'velocity', '--memory', '3'])
    assert build(TD3Config, loop).batch_size == 64
    assert build(LoopConfig, loop, out=loop.out).domain_id == 42
    assert (loop.observation, loop.memory) == ('velocity', 3)


@pytest.mark.slow
def test_resume_takes_the_recorded_settings_and_names_a_conflict(capsys, tmp_path):
    out = str(tmp_path / 'run')
    first = ['train', '--observation', 'naive', '--seeds', '3', '--episodes', '16',
             '--warmup-episodes', '8', '--hidden', '16', '--batch-size', '32', '--eval-every',
             '8', '--eval-episodes', '4', '--no-progress', '--threads', '1', '--out', out]
    assert main(first) == 0
    assert main(['train', '--out', out, '--resume', '--episodes', '24']) == 0
    lines = (tmp_path / 'run' / 'naive_s3' / 'metrics.jsonl').read_text().splitlines()
    assert [json.loads(x)['episode'] for x in lines] == list(range(24))
    err = refused(capsys, ['train', '--out', out, '--resume', '--episodes', '32',
                           '--learning-rate', '1e-3'])
    assert '--learning-rate 0.001 (the run has 0.0003)' in err
    err = refused(capsys, ['train', '--out', str(tmp_path / 'none'), '--resume'])
    assert 'does not exist (no run in --out' in err


@pytest.mark.slow  # spawns commands
@pytest.mark.parametrize('argv, code', [
    (['-m', 'gyre_trainer.cli', 'eval', '--controller', 'straight', '--episodes', '4',
      '--no-progress'], 141),
    (['-m', 'gyre_agent.policy_node', '--help'], 0),
], ids=['gyre-eval', 'node-help'])
def test_a_closed_output_pipe_ends_quietly(argv, code):
    """`... | head`: the reader went away before the output was written (EPIPE)."""
    p = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=120) == code and 'Traceback' not in err, err
