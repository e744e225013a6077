"""`gyre loop`: collect with the ROS stack, train on all recordings, evaluate, redeploy.

Iteration i: sim_node + policy_node (the current policy with exploration noise; uniform
random commands in the first round) + recorder_node in lockstep for E episodes; offline TD3 on
every bag recorded so far; held-out evaluation; the new checkpoint is deployed next round.
"""
from __future__ import annotations

import json
import pathlib
import time

from gyre_agent.observations import ObservationSpec
from gyre_sim.episodes import get_preset
from gyre_trainer.closed_loop import node_command, run_closed_loop
from gyre_trainer.evaluation import evaluate
from gyre_trainer.configs import LoopConfig, TD3Config
from gyre_trainer.locks import FolderLock
from gyre_trainer.training.offline import load_transitions, train_offline


def run_loop(cfg: LoopConfig, spec: ObservationSpec, td3: TD3Config) -> list[dict]:
    with FolderLock(cfg.out, 'gyre loop'):
        return _run_loop(cfg, spec, td3)


def _run_loop(cfg: LoopConfig, spec: ObservationSpec, td3: TD3Config) -> list[dict]:
    out = pathlib.Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / 'loop.json'
    results: list[dict] = []
    bags: list[str] = []
    policy_path: pathlib.Path | None = None
    get_preset(cfg.preset)
    for it in range(cfg.iterations):
        d = out / f'iter_{it:02d}'
        d.mkdir(exist_ok=True)
        bag = d / 'bag'
        if policy_path is None:
            policy_args = ['--controller', 'random', '--noise-seed', str(cfg.seed + it)]
        else:
            policy_args = ['--ckpt', str(policy_path), '--noise-std', str(cfg.noise_std),
                           '--noise-seed', str(cfg.seed + it)]
        t0 = time.perf_counter()
        rows = run_closed_loop(
            policy_args, cfg.episodes_per_iteration, cfg.seed + 1000 * it,
            sim_params={'preset': cfg.preset, 'wait_subscribers': 2}, workdir=str(d),
            extra=[node_command('gyre_trainer.data.recorder_node', ['--out', str(bag)])],
            timeout=60 + 30 * cfg.episodes_per_iteration,
            domain_id=None if cfg.domain_id < 0 else cfg.domain_id)
        collect_s = time.perf_counter() - t0
        bags.append(str(bag))
        data, report = load_transitions(bags, spec)
        t0 = time.perf_counter()
        policy = train_offline(data, td3, cfg.updates, cfg.seed, cfg.preset,
                               {'iteration': it, 'bags': list(bags)})
        train_s = time.perf_counter() - t0
        policy_path = d / 'policy.pt'
        policy.save(policy_path)
        s = evaluate(policy, cfg.preset, cfg.eval_episodes, name=f'iter {it}').summary()
        res = {'iteration': it, 'collected_success': sum(r['success'] for r in rows) / len(rows),
               'transitions': len(data), 'skipped_episodes': report['skipped'],
               'heldout': s, 'collect_s': collect_s, 'train_s': train_s,
               'policy': str(policy_path)}
        results.append(res)
        results_path.write_text(json.dumps(results, indent=2) + '\n')
        lo, hi = s['success_ci95']
        print(f"iteration {it}: collected {len(rows)} episodes (success "
              f"{res['collected_success']:.2f}), {len(data)} transitions; held-out success "
              f"{s['success_rate']:.3f} [{lo:.3f}, {hi:.3f}], return {s['mean_return']:.1f}",
              flush=True)
    return results
