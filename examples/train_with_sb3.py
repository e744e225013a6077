"""Train Stable-Baselines3's TD3 on the gyre env, then run it as a gyre checkpoint.

  python examples/train_with_sb3.py [TIMESTEPS] [OUT_DIR]
"""
import pathlib
import sys

from stable_baselines3 import TD3
from stable_baselines3.common.env_util import make_vec_env

import gyre_sim  # noqa: F401 - registers gyre_sim/DoubleGyreNav-v0
from gyre_agent.observations import ObservationSpec
from gyre_trainer.evaluation import evaluate
from gyre_trainer.interop import import_sb3

timesteps = int(sys.argv[1]) if len(sys.argv) > 1 else 50_000
out = pathlib.Path(sys.argv[2] if len(sys.argv) > 2 else 'runs/sb3')
out.mkdir(parents=True, exist_ok=True)

kwargs = {'observation': 'velocity_history', 'memory': 10}
venv = make_vec_env('gyre_sim/DoubleGyreNav-v0', n_envs=2, env_kwargs=kwargs)
model = TD3('MlpPolicy', venv, learning_starts=min(1000, timesteps // 2), seed=0)
model.learn(timesteps)
model.save(out / 'td3_gyre.zip')

policy = import_sb3(str(out / 'td3_gyre.zip'), ObservationSpec('velocity_history', 10))
policy.save(out / 'td3.pt')  # runs in policy_node --ckpt and gyre eval --ckpt
result = evaluate(policy, episodes=100).summary()
lo, hi = result['success_ci95']
print(f'held-out success {result["success_rate"]:.3f} [{lo:.3f}, {hi:.3f}] on 100 test '
      f'episodes; wrote {out / "td3.pt"}')
