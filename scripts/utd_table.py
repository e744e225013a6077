"""Print the UTD study's table from the committed metrics and evaluations:
python scripts/utd_table.py (from anywhere)."""
import json
import pathlib

HERE = pathlib.Path(__file__).resolve().parents[1] / 'results' / 'utd-study'
RUNS = {'1': 'utd_1_fp32/velocity_history_m10_s1',
        '1/4': 'utd_0.25_fp32/velocity_history_m10_s1',
        '1/4 (seed 5)': 'utd_0.25_fp32_seed5/velocity_history_m10_s5',
        '1/8': 'utd_0.125_fp32/velocity_history_m10_s1'}
POINTS = (400, 600, 800, 1000, 1200)

print('| UTD | episodes run | updates | validation success (200 episodes) at '
      + ' / '.join(map(str, POINTS)) + ' | moving-average success (200) at the same |')
print('|---|---|---|---|---|')
for utd, rel in RUNS.items():
    d = HERE / rel
    if not d.exists():
        continue
    metrics = [json.loads(line) for line in open(d / 'metrics.jsonl')]
    evals = {e['train_episodes']: e for e in map(json.loads, open(d / 'evals.jsonl'))}
    by = {m['episode']: m for m in metrics}
    val = ' / '.join(f"{evals[p]['success_rate']:.3f}" if p in evals else '-' for p in POINTS)
    ma = ' / '.join(f"{by[p - 1]['success_ma200']:.3f}" if p - 1 in by else '-'
                    for p in POINTS)
    print(f"| {utd} | {len(metrics)} | {metrics[-1]['updates']:,} | {val} | {ma} |")
