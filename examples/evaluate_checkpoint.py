"""Evaluate a checkpoint and a classical controller on the same held-out episodes.

  python examples/evaluate_checkpoint.py [CHECKPOINT] [EPISODES]
"""
import sys

from gyre_agent.controllers import make_controller
from gyre_agent.policy import Policy
from gyre_trainer.evaluation import evaluate
from gyre_trainer.experiments.stats import mcnemar

ckpt = sys.argv[1] if len(sys.argv) > 1 else 'velhist.pt'  # a path or a shipped name
episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 1000

policy = Policy.load(ckpt)
agent = evaluate(policy, episodes=episodes, name=ckpt)  # the held-out test set
straight = evaluate(make_controller('straight'), episodes=episodes, name='straight')
for r in (agent, straight):
    s = r.summary()
    lo, hi = s['success_ci95']
    print(f'{r.name:>12}: success {s["success_rate"]:.3f} [{lo:.3f}, {hi:.3f}], '
          f'return {s["mean_return"]:.1f}, control cost {s["mean_control_cost"]:.1f}')
p = mcnemar(agent.success, straight.success)['p']
print(f'paired on the same {episodes} episodes: exact McNemar p = {p:.3g}')
