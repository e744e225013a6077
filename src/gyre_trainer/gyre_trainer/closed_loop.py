"""Run sim_node and policy_node as separate processes (the ROS closed loop of `gyre demo`,
the tests and `gyre bench ros`), under the localhost rule with a domain of their own."""
from __future__ import annotations

import contextlib
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time
from typing import Iterator, Sequence

from gyre_trainer.jsonl import read_records

_domain_counter = 0


class ClosedLoopError(RuntimeError):
    """A node of the closed loop failed, or the loop did not finish in time (names the node
    and its log)."""


def domain_from_environment() -> int | None:
    """The ROS_DOMAIN_ID the user exported (None when unset or empty); a value ROS would
    refuse is named."""
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if not text:
        return None
    try:
        domain = int(text)
    except ValueError:
        raise ValueError(f'ROS_DOMAIN_ID={text!r} is not an integer') from None
    check_domain(domain, 'ROS_DOMAIN_ID')
    return domain


def check_domain(domain: int, name: str = '--domain-id') -> int:
    # 0-101 are the ids whose DDS ports stay clear of Linux's ephemeral range
    if not 0 <= domain <= 101:
        raise ValueError(f'{name} {domain}: a ROS 2 domain id is 0 to 101 on Linux')
    return domain


def ros_env(domain_id: int | None = None) -> dict[str, str]:
    """Environment for ROS processes: loopback-only discovery and a domain: `domain_id`, else
    the ROS_DOMAIN_ID the user exported, else one of our own picked by process id."""
    global _domain_counter
    if domain_id is None:
        domain_id = domain_from_environment()
    if domain_id is None:
        _domain_counter += 1
        domain_id = 1 + (os.getpid() * 7 + _domain_counter * 13) % 100
    check_domain(domain_id)
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['RERUN_TELEMETRY_ENABLED'] = 'false'
    env['TELEMETRY_ENABLED'] = 'false'
    env['PYTHONUNBUFFERED'] = '1'
    env['PYTHONFAULTHANDLER'] = '1'  # a node stuck at shutdown dumps its stacks (see stop)
    env.setdefault('OMP_NUM_THREADS', '1')
    return env


def node_command(module: str, args: Sequence[str] = (), params: dict | None = None,
                 ros_args: Sequence[str] = ()) -> list[str]:
    # -E: a node imports the project's packages, never a PYTHONPATH's (the container's
    # /opt/ros/jazzy rclpy, built against numpy 1)
    cmd = [sys.executable, '-E', '-m', module, *args]
    if params or ros_args:
        cmd.append('--ros-args')
        for k, v in (params or {}).items():
            cmd += ['-p', f'{k}:={_param_text(v)}']
        cmd += list(ros_args)
    return cmd


def _param_text(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(_param_text(x) for x in v) + ']'
    if isinstance(v, str):
        return v
    return repr(float(v)) if isinstance(v, float) else str(v)


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT, then wait; if it does not go, SIGABRT (faulthandler writes every thread's
    stack to its log, to show where it hung), then SIGKILL."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            try:
                proc.wait(3.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return proc.returncode


def module_of(cmd: list[str]) -> str:
    """The module a node_command runs ('gyre_sim.sim_node'), else the program."""
    return cmd[cmd.index('-m') + 1] if '-m' in cmd else pathlib.Path(cmd[0]).name


def log_path(logs: pathlib.Path, i: int, cmd: list[str]) -> pathlib.Path:
    """Where processes() writes the output of cmds[i]: LOGS/<i>_<module>.log."""
    return logs / f'{i}_{module_of(cmd)}.log'


@contextlib.contextmanager
def processes(cmds: Sequence[list[str]], env: dict[str, str],
              logs: pathlib.Path) -> Iterator[list[subprocess.Popen]]:
    logs.mkdir(parents=True, exist_ok=True)
    procs = []
    try:
        for i, cmd in enumerate(cmds):
            out = open(log_path(logs, i, cmd), 'w')
            procs.append(subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT))
        yield procs
    finally:
        for p in reversed(procs):
            stop(p)


def exit_message(cmd: list[str], proc: subprocess.Popen, log: pathlib.Path) -> str:
    """'recorder_node exited with 2: <its last log line> (log: PATH)'."""
    lines = log.read_text(errors='replace').strip().splitlines() if log.exists() else []
    last = f': {lines[-1].strip()}' if lines else ''
    name = module_of(cmd).rsplit('.', 1)[-1]
    return f'{name} exited with {proc.returncode}{last} (log: {log})'


def run_closed_loop(policy_args: Sequence[str], episodes: int = 3, seed: int = 0,
                    sim_params: dict | None = None, timeout: float = 300.0,
                    workdir: str | None = None, domain_id: int | None = None,
                    extra: Sequence[list[str]] = (), sim_module: str = 'gyre_sim.sim_node',
                    sim_args: Sequence[str] = ()) -> list[dict]:
    """Run `episodes` lockstep episodes; returns the per-episode summaries of sim_node
    (sim_module: the simulator's module, e.g. gyre_trainer.data.recording_sim_node, with its own
    flags sim_args)."""
    work = pathlib.Path(workdir or tempfile.mkdtemp(prefix='gyre-loop-'))
    work.mkdir(parents=True, exist_ok=True)
    summary = work / 'summary.jsonl'
    if summary.exists():
        summary.unlink()
    params = {'episodes': episodes, 'seed': seed, 'summary_path': str(summary),
              **(sim_params or {})}
    env = ros_env(domain_id)
    sim = node_command(sim_module, sim_args, params=params)
    pol = node_command('gyre_agent.policy_node', policy_args)
    cmds = [pol, *extra, sim]
    with processes(cmds, env, work / 'logs') as procs:
        sim_proc = procs[-1]
        deadline = time.monotonic() + timeout
        while sim_proc.poll() is None:
            if time.monotonic() > deadline:
                raise ClosedLoopError(f'closed loop did not finish {episodes} episodes in '
                                      f'{timeout:.0f} s (logs in {work / "logs"})')
            for i, (cmd, proc) in enumerate(zip(cmds, procs)):
                if proc is not sim_proc and proc.poll() is not None:
                    raise ClosedLoopError(exit_message(cmd, proc, log_path(work / 'logs', i, cmd)))
            time.sleep(0.05)
        if sim_proc.returncode != 0:
            raise ClosedLoopError(exit_message(sim, sim_proc,
                                          log_path(work / 'logs', len(cmds) - 1, sim)))
        if extra:
            time.sleep(1.0)  # let a recorder take in the last messages still in flight
    return read_records(summary)
