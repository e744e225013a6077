"""`gyre experiment ... --ray ADDRESS|local`: the grid's stages as Ray tasks.

Training: the grid splits into groups (one per agent kind, or one per seed); each group is one
batched `gyre train` run, OUT/train/<group>/, a Ray task with its own CPUs (or one GPU with
--device cuda) and its own train_state.pt. A task that dies with its worker is retried and
resumes from that state. The evaluation, baseline and robustness stages run one task per agent
or controller. Every task rebuilds the Experiment from its constructor arguments and runs the
same method a one-process run calls, writing into OUT: the results folder must be storage that
every node of the cluster sees at the same path (local disk for `local`, a shared file system
on a cluster; docs/training.md, Ray).

Only this module imports ray; a command without --ray never loads it.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Any, Sequence

TASK_RETRIES = 3
"""Times a task is started again after its worker died (a training group resumes)."""


def _init(address: str, num_cpus: int | None = None) -> Any:
    """Connect to a cluster at `address`, or start a local instance bound to 127.0.0.1 with
    the dashboard and usage statistics off; returns the ray module."""
    os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')
    try:
        import ray  # noqa: PLC0415
    except ImportError:
        raise ValueError('--ray needs the ray package (pip install ray; it is in '
                         'requirements.lock)') from None
    if ray.is_initialized():
        return ray
    # a local instance's workers run the driver's Python (its installed gyre); a cluster's
    # nodes need gyre installed in the Python that `ray start` runs
    env = {'env_vars': {'RAY_USAGE_STATS_ENABLED': '0'}}
    if address == 'local':
        ray.init(num_cpus=num_cpus, include_dashboard=False, _node_ip_address='127.0.0.1',
                 runtime_env=env, log_to_driver=True, logging_level='warning')
    else:
        try:
            ray.init(address=address, runtime_env=env, log_to_driver=True,
                     logging_level='warning')
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise ValueError(f'--ray {address}: cannot connect ({e})') from None
    return ray


def _call(cls: type, args: dict, method: str, item: Any) -> Any:
    """Runs in a worker: the experiment rebuilt (cls travels by reference, as
    module and name), one of its stage methods on one item."""
    return getattr(cls(**args), method)(item)


def train_groups(exp) -> None:
    """Every group of exp.groups as one Ray task, each on exp.cpus_per_task CPUs (torch uses
    that many threads) or, with --device cuda, one GPU."""
    ray = _init(exp.ray, exp.ray_cpus)
    gpus = 1 if exp.device.startswith('cuda') else 0
    args = exp.task_args()
    if not args['threads']:
        args['threads'] = exp.cpus_per_task
    task = ray.remote(num_cpus=exp.cpus_per_task, num_gpus=gpus,
                      max_retries=TASK_RETRIES)(_call)
    names = list(exp.groups)
    print(f'# {time.strftime("%H:%M:%S")} train: {len(names)} Ray tasks (groups by '
          f'{exp.group_by}: {", ".join(f"{g} ({len(exp.groups[g])})" for g in names)}), '
          f'{exp.cpus_per_task} CPU{"s" if exp.cpus_per_task > 1 else ""}'
          f'{" and 1 GPU" if gpus else ""} each', flush=True)
    _wait(ray, {task.remote(type(exp), args, 'train_group', g): g for g in names}, 'train')


def map_tasks(exp, method: str, items: Sequence) -> list:
    """exp.<method>(item) for every item as Ray tasks of one CPU each, in item order."""
    ray = _init(exp.ray, exp.ray_cpus)
    args = exp.task_args()
    args['threads'] = 1
    task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES)(_call)
    refs = {task.remote(type(exp), args, method, item): i for i, item in enumerate(items)}
    done = _wait(ray, refs, method.replace('_', ' '))
    return [done[i] for i in range(len(items))]


def _wait(ray, refs: dict, stage: str) -> dict:
    """Results of every task by its key; the first task that fails ends the stage with its
    error (the others' outputs are in OUT, so a rerun resumes)."""
    results, pending = {}, list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        key = refs[ready[0]]
        try:
            results[key] = ray.get(ready[0])
        except ray.exceptions.RayTaskError as e:
            for ref in pending:
                ray.cancel(ref)
            cause = e.cause if getattr(e, 'cause', None) is not None else e
            raise ValueError(f'{stage} task {key!r} failed: {type(cause).__name__}: '
                             f'{cause}') from None
    return results


def shutdown() -> None:
    """Stop the local instance (or disconnect) if this process started one."""
    if 'ray' in sys.modules:
        import ray  # noqa: PLC0415
        if ray.is_initialized():
            ray.shutdown()
