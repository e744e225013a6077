"""The design's dependency rules, checked on the source: rclpy only in modules named *_node.py,
gyre_agent never imports gyre_sim (nor gyre_sim the trainer), no import cycle between
modules; the training and evaluation commands load no rclpy; the launch file and compose
file name only topics of the contract; the user documentation exists and the README is
short."""
from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import pytest

from gyre_agent.contract import topics

pytestmark = pytest.mark.slow

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ('gyre_agent', 'gyre_sim', 'gyre_trainer')


def modules() -> dict[str, pathlib.Path]:
    out = {}
    for pkg in PACKAGES:
        base = ROOT / 'src' / pkg
        for path in sorted((base / pkg).rglob('*.py')):
            rel = path.relative_to(base).with_suffix('')
            parts = list(rel.parts)
            if parts[-1] == '__init__':
                parts = parts[:-1]
            out['.'.join(parts)] = path
    return out


def imports_of(path: pathlib.Path, name: str) -> set[str]:
    """Every module an import statement of the file names (function-level ones too)."""
    found = set()
    package = name if path.name == '__init__.py' else name.rsplit('.', 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                up = package.split('.')[:len(package.split('.')) - node.level + 1]
                base = '.'.join(up + ([base] if base else []))
            found.add(base)
            found |= {f'{base}.{a.name}' for a in node.names}
    return found


FORBIDDEN_ON_TRAINING_PATHS = ('rclpy', 'rosidl_runtime_py', 'rosidl_parser', 'std_msgs',
                               'geometry_msgs', 'nav_msgs', 'builtin_interfaces',
                               'rosgraph_msgs', 'rerun', 'ray')
MODULES = modules()
IMPORTS = {name: imports_of(path, name) for name, path in MODULES.items()}


def test_rclpy_only_in_node_modules():
    offenders = [name for name, imps in IMPORTS.items()
                 if any(i == 'rclpy' or i.startswith('rclpy.') for i in imps)
                 and not MODULES[name].name.endswith('_node.py')]
    assert offenders == []


def test_ray_only_in_the_cluster_module():
    users = sorted(name for name, imps in IMPORTS.items()
                   if any(i == 'ray' or i.startswith('ray.') for i in imps))
    assert users == ['gyre_trainer.experiments.cluster']


def test_dependency_direction():
    for name, imps in IMPORTS.items():
        pkg = name.split('.')[0]
        if pkg == 'gyre_agent':
            assert not {i for i in imps if i.startswith(('gyre_sim', 'gyre_trainer'))}, name
        if pkg == 'gyre_sim':
            assert not {i for i in imps if i.startswith('gyre_trainer')}, name


def test_no_import_cycle():
    graph = {name: {i for i in imps if i in MODULES and i != name}
             for name, imps in IMPORTS.items()}
    # a package's __init__ importing its own submodules is not a cycle of theirs
    for name in graph:
        graph[name] = {i for i in graph[name] if not name.startswith(i + '.')}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(n: str, stack: list[str]) -> bool:
        state[n] = 1
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                cycle.extend(stack[stack.index(m):] + [m] if m in stack else [n, m])
                return True
            if state.get(m) is None and visit(m, stack + [m]):
                return True
        state[n] = 2
        return False

    for n in sorted(graph):
        if state.get(n) is None and visit(n, [n]):
            break
    assert cycle == [], ' -> '.join(cycle)


@pytest.mark.parametrize('argv', [
    ['train', '--observation', 'naive', '--episodes', '4', '--warmup-episodes', '2',
     '--envs-per-agent', '2', '--hidden', '8', '--batch-size', '8', '--eval-every', '0',
     '--no-progress', '--out', '{tmp}/run'],
    ['eval', '--controller', 'straight', '--episodes', '2', '--no-progress'],
    ['bench', 'env', '--n', '1', '--seconds', '0.05'],
    ['bench', 'td3', '--rounds', '1', '--seconds', '0.02', '--agents', '2',
     '--precision', 'fp32'],
    ['experiment', 'blind', '--budget', 'smoke', '--estimate', '--workers', '2'],
], ids=['train', 'eval', 'bench-env', 'bench-td3', 'experiment-estimate'])
def test_training_and_evaluation_commands_load_no_ros_rerun_or_ray(argv, tmp_path):
    """What a GPU machine without ROS runs (scripts/gpu_check.sh): no rclpy, no ROS message
    package, no rerun; and no ray without --ray."""
    argv = [a.replace('{tmp}', str(tmp_path)) for a in argv]
    code = ('import sys\nfrom gyre_trainer.cli import main\n'
            f'rc = main({argv!r})\n'
            "assert rc == 0, rc\n"
            f'banned = {FORBIDDEN_ON_TRAINING_PATHS!r}\n'
            "loaded = sorted(m for m in sys.modules if m.split('.')[0] in banned)\n"
            "assert not loaded, loaded\n")
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]


def test_a_controller_policy_node_starts_without_torch():
    """torch (2 s to import here) only for a checkpoint: a node running a controller builds
    without it."""
    from gyre_trainer.closed_loop import ros_env
    code = ('import sys\nimport rclpy\nfrom rclpy.parameter import Parameter\n'
            'from gyre_agent.policy_node import PolicyNode\n'
            'rclpy.init()\n'
            "node = PolicyNode([Parameter('controller', Parameter.Type.STRING, 'oracle')])\n"
            'node.destroy_node()\nrclpy.shutdown()\n'
            "assert 'torch' not in sys.modules, 'torch loaded'\n")
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       env=ros_env(), timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]


def test_compose_records_exactly_the_contract_topics():
    import yaml
    compose = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())
    cmd = compose['services']['ros2-bag']['command']
    out = cmd.index('-o') + 1
    recorded = {a.lstrip('/') for a in cmd[out + 1:] if a.startswith('/')}
    assert recorded == {t.lstrip('/') for t in topics.recorded()}


def test_user_documentation():
    readme = (ROOT / 'README.md').read_text().splitlines()
    assert len(readme) <= 200, len(readme)
    for doc in ('design.md', 'ros.md', 'training.md', 'performance.md', 'results.md',
                'recipes.md'):
        assert (ROOT / 'docs' / doc).stat().st_size > 1000, doc
    assert '../shared' not in (ROOT / 'README.md').read_text()
