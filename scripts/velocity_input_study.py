"""Why does the memoryless velocity agent learn slowly? A controlled test of the input scale.

Trains the velocity agent (d_x, d_y, v_x, v_y) at seeds 1, 5, 10, one batch per variant of its
velocity inputs: scaled as gyre does (`standard`, v / (pi A_max), O(1)), 4x smaller (`v_x0.25`,
about the relative scale of raw SI inputs: |v| <= pi A = 0.31 m/s against |d| up to 2 m), 4x
larger (`v_x4`), or multiplied by zero (`position_only`). Everything else is the blind grid's:
preset paper, UTD 1/4, fp32 unless --bf16, validation every 200 episodes on 200 episodes. If
the learning speed moves with the scale, normalisation is the cause; if the position-only
agent learns as fast as the standard one, the velocity reading does not help early learning.

    python scripts/velocity_input_study.py --variants standard v_x0.25 --episodes 600 \
        --threads 1 --out results/velocity-study/input-scale
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from gyre_agent.observations import ObservationSpec
from gyre_trainer.configs import TD3Config
from gyre_trainer.experiments.budgets import trainer_finished
from gyre_trainer.jsonl import read_records
from gyre_trainer.labels import AgentSpec
from gyre_trainer.training.online import RunConfig, Trainer

VARIANTS = {'standard': 1.0, 'v_x0.25': 0.25, 'v_x4': 4.0, 'position_only': 0.0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--episodes', type=int, default=800)
    ap.add_argument('--seeds', type=int, nargs='+', default=[1, 5, 10])
    ap.add_argument('--variants', nargs='+', choices=list(VARIANTS), default=list(VARIANTS))
    ap.add_argument('--bf16', action='store_true',
                    help='bf16 updates (fast only on CPUs with bf16 instructions)')
    ap.add_argument('--threads', type=int, default=2)
    ap.add_argument('--out', required=True)
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)
    # each variant is its own batch of the same seeds (paired across variants)
    results = {}
    for name in args.variants:
        factor = VARIANTS[name]
        batch = [AgentSpec(ObservationSpec('velocity'), s) for s in args.seeds]
        run = RunConfig(out=str(out / name), preset='paper', eval_every=200, eval_episodes=200,
                        checkpoint_minutes=1e9, buffer_in_state=False, threads=args.threads,
                        progress=False, device='cpu')
        cfg = TD3Config(episodes=args.episodes, bf16=args.bf16)
        tr = Trainer(batch, cfg, run, ' '.join(sys.argv))
        # the velocity inputs are features 2, 3; a larger scale makes the input smaller
        if factor == 0.0:
            tr.loc[:, 2:4], tr.scale[:, 2:4] = 0.0, np.float32(1e30)
        else:
            tr.scale[:, 2:4] /= np.float32(factor)
        if trainer_finished(out / name, batch, args.episodes):
            print(f'# {name}: done before, skipped', flush=True)
        else:
            # a variant without its state (a lost machine) starts again from scratch
            resume = (out / name / 'train_state.pt').exists()
            tr.train(resume=resume, restart=not resume)
        results[name] = {a.label: read_records(out / name / a.label / 'evals.jsonl')
                         for a in batch}
        print(f'# {name} done', flush=True)
    table = {name: {label: [(r['train_episodes'], r['success_rate']) for r in rows]
                    for label, rows in per.items()} for name, per in results.items()}
    (out / 'validation.json').write_text(json.dumps(table, indent=2) + '\n')
    for name, per in table.items():
        points = sorted({e for rows in per.values() for e, _ in rows})
        means = [np.mean([dict(rows)[e] for rows in per.values()]) for e in points]
        print(f'{name:<14}' + ' '.join(f'{e}:{m:.3f}' for e, m in zip(points, means)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
