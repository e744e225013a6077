"""TD3 actor checkpoints (docs/design.md, Checkpoint format) and the public loader Policy.load.

A checkpoint is a plain dict read with torch.load(path, weights_only=True):
  format            'gyre.policy/1'
  spec              ObservationSpec as a dict (kind, memory, with_params, params; earlier
                    checkpoints' `varied` is read as the double gyre's params)
  action_limit      0.2 (m/s); the actor's tanh output is scaled by it
  architecture      {'hidden': [256, 256], 'activation': 'relu', 'output': 'tanh'}
  obs_loc, obs_scale  float32 (dim,) tensors: the actor sees (obs - loc) / scale
  actor_state_dict  state_dict of ActorMLP
  metadata          JSON-like dict: config, seed, env_steps, command, evaluation, ...
"""
from __future__ import annotations

import errno
import math
import os
import pathlib
import shutil
from typing import Any

import numpy as np
import torch
from torch import nn

from gyre_agent.contract.constants import MAX_HIDDEN, MAX_LAYERS, U_MAX
from gyre_agent.observations import ObservationSpec, check_observations, normalisation  # noqa


FORMAT = 'gyre.policy/1'


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used, with the file and the reason."""


def atomic_torch_save(obj: Any, path: pathlib.Path) -> None:
    """torch.save to path through a temporary file beside it: a crash or a full disk leaves
    the old file (or none) and no temporary file; OSError names the file and the reason."""
    tmp = path.with_name(path.name + '.tmp')
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except (OSError, RuntimeError) as e:
        tmp.unlink(missing_ok=True)
        free = shutil.disk_usage(path.parent).free if path.parent.is_dir() else -1
        if getattr(e, 'errno', None) == errno.ENOSPC or 0 <= free < 1 << 26:
            reason = f'no space left on the device ({free:,} bytes free)'
        else:
            reason = ' '.join(str(e).split())[:200]
        raise OSError(f'cannot write {path}: {reason}') from None


class ActorMLP(nn.Module):
    """obs -> normalise -> [Linear, ReLU] x len(hidden) -> Linear -> tanh -> x action_limit."""

    def __init__(self, dim: int, hidden: tuple[int, ...] = (256, 256),
                 action_limit: float = U_MAX) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 2))
        self.net = nn.Sequential(*layers)
        self.action_limit = action_limit
        self.register_buffer('obs_loc', torch.zeros(dim))
        self.register_buffer('obs_scale', torch.ones(dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net((obs - self.obs_loc) / self.obs_scale)) * self.action_limit


def shipped_checkpoint_dirs() -> list[pathlib.Path]:
    """Where a bare checkpoint name is looked up, in order: $GYRE_CHECKPOINTS, the installed
    share/gyre_agent/checkpoints (colcon build, the container), and the checkpoints/ folder
    of the source checkout this package runs from."""
    dirs = []
    if os.environ.get('GYRE_CHECKPOINTS'):
        dirs.append(pathlib.Path(os.environ['GYRE_CHECKPOINTS']))
    try:
        from ament_index_python.packages import get_package_share_directory  # noqa: PLC0415
        dirs.append(pathlib.Path(get_package_share_directory('gyre_agent')) / 'checkpoints')
    except (ImportError, LookupError, OSError):  # not installed in an ament prefix
        pass
    dirs.append(pathlib.Path(__file__).resolve().parents[3] / 'checkpoints')
    return dirs


def resolve_checkpoint(name: str | os.PathLike) -> pathlib.Path:
    """A checkpoint path: `name` itself when it exists, else for a bare file name
    (velhist.pt, or velhist) the shipped checkpoint of that name; else `name` unchanged
    (loading it then says there is no such file)."""
    path = pathlib.Path(name)
    if path.exists() or path.parent != pathlib.Path('.'):
        return path
    for folder in shipped_checkpoint_dirs():
        for candidate in (folder / path.name, folder / f'{path.name}.pt'):
            if candidate.is_file():
                return candidate
    return path


def torch_error_reason(e: BaseException) -> str:
    """The part of torch.load's message that says why: the weights_only unpickler's own
    reason (an unsupported global, say) rather than its advice that follows."""
    paragraphs = [' '.join(p.split()) for p in str(e).split('\n\n') if p.strip()]
    for p in paragraphs:
        if p.startswith(('Trying to load unsupported', 'Unsupported global', 'Unsupported '
                         'operand', 'WeightsUnpickler error')):
            return p[:300]
    for p in paragraphs:  # the advice paragraphs are not the reason
        if not p.startswith(('Weights only load failed', 'Check the documentation')):
            return p[:300]
    return ' '.join(str(e).split())[:300] or type(e).__name__


def load_torch_file(path: pathlib.Path, what: str) -> Any:
    """torch.load(weights_only=True) of a checkpoint or train state, or a CheckpointError
    naming the file and the reason (missing, empty, not a torch file, a pickle that asks for
    code)."""
    if not path.is_file():
        raise _fail(path, 'no such file')
    if path.stat().st_size == 0:
        raise _fail(path, f'the file is empty (not a {what})')
    try:
        return torch.load(path, weights_only=True, map_location='cpu')
    except Exception as e:  # torch raises many types for corrupt or foreign files
        raise _fail(path, f'cannot be read as a torch {what} ({type(e).__name__}: '
                          f'{torch_error_reason(e)})') from None


def check_actor(actor: 'ActorMLP', path) -> None:
    """Values a usable actor has: finite weights, positive finite input scales, the
    contract's action limit."""
    for name, t in actor.state_dict().items():
        if not torch.isfinite(t).all():
            bad = int((~torch.isfinite(t)).sum())
            raise _fail(path, f'{name} holds {bad} non-finite values')
    if not (actor.obs_scale > 0).all():
        raise _fail(path, f'obs_scale must be positive, got {actor.obs_scale.tolist()}')
    if not math.isclose(actor.action_limit, U_MAX):
        raise _fail(path, f'action limit {actor.action_limit} m/s is not the contract\'s '
                          f'{U_MAX} m/s')


def check_shapes(dim: int, hidden: tuple[int, ...], state: dict, path) -> None:
    """The actor state_dict matches the declared architecture, layer by layer, and the
    architecture is within MAX_LAYERS x MAX_HIDDEN: or a CheckpointError naming the layer."""
    if not 1 <= len(hidden) <= MAX_LAYERS or any(not 1 <= h <= MAX_HIDDEN for h in hidden):
        raise _fail(path, f'hidden {list(hidden)}: at most {MAX_LAYERS} layers of 1 to '
                          f'{MAX_HIDDEN} units')
    widths = [dim, *hidden, 2]
    want = {}
    for i, (fan_in, fan_out) in enumerate(zip(widths, widths[1:])):
        want[f'net.{2 * i}.weight'] = (fan_out, fan_in)
        want[f'net.{2 * i}.bias'] = (fan_out,)
    if set(state) != set(want):
        raise _fail(path, f'actor_state_dict has {sorted(state)}, the declared architecture '
                          f'{sorted(want)}')
    for name, shape in want.items():
        t = state[name]
        if not isinstance(t, torch.Tensor) or tuple(t.shape) != shape:
            got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise _fail(path, f'{name} is {got}, the declared architecture needs {shape}')


def _fail(path, why: str) -> CheckpointError:
    return CheckpointError(f'checkpoint {path}: {why}')


class Policy:
    """A trained actor: `.spec` and deterministic `.act(obs) -> (N, 2)` commands in m/s."""

    def __init__(self, spec: ObservationSpec, actor: ActorMLP, metadata: dict[str, Any],
                 hidden: tuple[int, ...]) -> None:
        self.spec = spec
        self.actor = actor.eval()
        self.metadata = metadata
        self.hidden = hidden
        self.name = metadata.get('name', spec.kind)
        self.device = torch.device('cpu')
        # numpy views of the actor's own float32 weights (not copies: what changes the module
        # changes these) for the one-observation call
        with torch.no_grad():
            self._layers = [(m.weight.detach().numpy().T, m.bias.detach().numpy())
                            for m in actor.net if isinstance(m, nn.Linear)]
            self._loc = actor.obs_loc.numpy()
            self._scale = actor.obs_scale.numpy()

    def _act_one(self, obs: np.ndarray) -> np.ndarray:
        """The actor on one float32 observation (1, dim) in numpy: what a node calls every
        step. Same weights and float32 arithmetic as the module, within float32 rounding of
        it, without torch's per-call dispatch (docs/performance.md, Inference)."""
        h = (obs - self._loc) / self._scale
        for w, b in self._layers[:-1]:
            h = np.maximum(h @ w + b, np.float32(0))
        w, b = self._layers[-1]
        return (np.tanh(h @ w + b) * np.float32(self.actor.action_limit)).astype(np.float64)

    def act(self, obs) -> np.ndarray:
        obs = check_observations(obs, self.spec, self.name, np.float32)
        if len(obs) == 1:
            u = self._act_one(obs)
        else:  # batches (evaluation): torch, on self.device
            with torch.inference_mode():
                x = torch.from_numpy(obs).to(self.device)
                u = self.actor(x).double().cpu().numpy()
        # float32 tanh * 0.2 can round to 0.2000000030 > 0.2: keep inside the saturation box
        limit = self.actor.action_limit
        return np.clip(u, -limit, limit)

    def to(self, device: 'torch.device | str') -> 'Policy':
        """Run batched calls (evaluation) on `device`. The one-observation call a node makes
        stays numpy on the CPU (a launch per layer on a GPU costs more than the layer)."""
        self.device = torch.device(device)
        self.actor.to(self.device)
        return self

    def predict(self, observation, state=None, episode_start=None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Stable-Baselines3's interface: (action, None) for one observation (dim,) or a
        batch (N, dim); the actor is deterministic, so deterministic=False changes nothing."""
        obs = np.asarray(observation, dtype=np.float32)
        u = self.act(obs)
        return (u[0] if obs.ndim == 1 else u).astype(np.float32), None

    def reset(self) -> None:
        """The actor is memoryless; memory lives in the observation builder."""

    def to_checkpoint(self) -> dict[str, Any]:
        return {'format': FORMAT, 'spec': self.spec.to_dict(),
                'action_limit': float(self.actor.action_limit),
                'architecture': {'hidden': list(self.hidden), 'activation': 'relu',
                                 'output': 'tanh'},
                'obs_loc': self.actor.obs_loc.cpu().clone(),
                'obs_scale': self.actor.obs_scale.cpu().clone(),
                'actor_state_dict': {k: v.cpu().clone() for k, v in
                                     self.actor.state_dict().items()
                                     if k not in ('obs_loc', 'obs_scale')},
                'metadata': self.metadata}

    def save(self, path: str | os.PathLike) -> None:
        """Atomic write: a crash mid-save never leaves a half-written checkpoint at `path`,
        and an actor with non-finite weights is never written (CheckpointError)."""
        path = pathlib.Path(path)
        check_actor(self.actor, path)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_torch_save(self.to_checkpoint(), path)

    @classmethod
    def from_checkpoint(cls, ckpt: Any, path: str = '<memory>') -> 'Policy':
        if not isinstance(ckpt, dict) or 'format' not in ckpt:
            raise _fail(path, 'not a gyre policy checkpoint (no format tag)')
        if ckpt['format'] != FORMAT:
            raise _fail(path, f"format {ckpt['format']!r} is not {FORMAT!r}")
        try:
            spec = ObservationSpec.from_dict(ckpt['spec'])
            hidden = tuple(int(h) for h in ckpt['architecture']['hidden'])
            state = dict(ckpt['actor_state_dict'])
            # the declared architecture against the weights, before any network is built:
            # a small file must not make us allocate what its shapes do not justify
            check_shapes(spec.dim, hidden, state, path)
            actor = ActorMLP(spec.dim, hidden, float(ckpt['action_limit']))
            state['obs_loc'] = ckpt['obs_loc']
            state['obs_scale'] = ckpt['obs_scale']
            actor.load_state_dict(state)
        except CheckpointError:
            raise
        except (KeyError, TypeError, RuntimeError, ValueError, AttributeError) as e:
            raise _fail(path, f'malformed policy ({type(e).__name__}: {e})') from None
        check_actor(actor, path)
        metadata = ckpt.get('metadata', {})
        if not isinstance(metadata, dict):
            raise _fail(path, 'metadata is not a mapping')
        return cls(spec, actor, dict(metadata), hidden)

    @classmethod
    def load(cls, path: str | os.PathLike) -> 'Policy':
        """A checkpoint file, or the bare name of a shipped one (velhist.pt), as every
        command takes it (resolve_checkpoint)."""
        path = resolve_checkpoint(path)
        return cls.from_checkpoint(load_torch_file(path, 'checkpoint'), str(path))
