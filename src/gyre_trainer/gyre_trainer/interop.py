"""Stable-Baselines3 models as gyre checkpoints (`gyre import sb3`).

An SB3 model file is a zip: `data` (JSON; some entries are cloudpickled objects, which are
never unpickled here), `policy.pth` (the policy's state_dict, read with
torch.load(weights_only=True)) and a version file. The actor of a TD3 model (`actor.mu`:
Linear/ReLU layers, then tanh) and the deterministic actor of a SAC model
(`actor.latent_pi` Linear/ReLU layers, `actor.mu`, then tanh: its mean action) are the
same network as gyre's ActorMLP, scaled by the action space's bound, 0.2 m/s.

The model must have been trained on the gyre env (`gyre_sim/DoubleGyreNav-v0`) with the
observation kind given here: the zip records the observation size, not the kind. With
`normalized=True` it was trained with the env's normalize=True, and the checkpoint applies
the same scaling to raw observations.
"""
from __future__ import annotations

import io
import json
import re
import zipfile
from typing import Any

import numpy as np
import torch

from gyre_agent.contract.constants import U_MAX
from gyre_agent.observations import ObservationSpec, normalisation
from gyre_agent.policy import ActorMLP, CheckpointError, Policy
from gyre_sim.episodes import get_preset

ALGOS = {'stable_baselines3.td3.policies': 'td3', 'stable_baselines3.sac.policies': 'sac'}


def _fail(path, why: str) -> CheckpointError:
    return CheckpointError(f'SB3 model {path}: {why}')


def _numbers(value: Any) -> list[float]:
    """The numbers of a field of SB3's JSON: a list, or numpy's printed form '[-0.2 -0.2]'."""
    if isinstance(value, (list, tuple)):
        return [float(x) for x in value]
    return [float(x) for x in re.findall(r'-?\d+(?:\.\d*)?(?:e[-+]?\d+)?', str(value))]


def read_sb3(path: str) -> tuple[dict, dict[str, torch.Tensor], str]:
    """(data JSON, policy state_dict, SB3 version) of a model zip, nothing unpickled."""
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if not {'data', 'policy.pth'} <= names:
                raise _fail(path, f'not an SB3 model (it holds {sorted(names)})')
            data = json.loads(z.read('data'))
            state = torch.load(io.BytesIO(z.read('policy.pth')), weights_only=True,
                               map_location='cpu')
            version = z.read('_stable_baselines3_version').decode().strip() \
                if '_stable_baselines3_version' in names else 'unknown'
    except CheckpointError:
        raise
    except FileNotFoundError:
        raise _fail(path, 'no such file') from None
    except (zipfile.BadZipFile, json.JSONDecodeError, KeyError, OSError) as e:
        raise _fail(path, f'cannot be read ({type(e).__name__}: {e})') from None
    except Exception as e:  # noqa: BLE001 - torch.load's own types (a pickle with code)
        raise _fail(path, f'policy.pth cannot be read with weights_only ({type(e).__name__}: '
                          f'{" ".join(str(e).split())[:300]})') from None
    return data, state, version


def actor_layers(state: dict[str, torch.Tensor], algo: str, path) -> list[tuple]:
    """(weight, bias) of the actor's Linear layers, first to last."""
    prefix = 'actor.mu.' if algo == 'td3' else 'actor.latent_pi.'
    idx = sorted({int(k[len(prefix):].split('.')[0]) for k in state
                  if k.startswith(prefix) and k.endswith('.weight')})
    layers = [(state[f'{prefix}{i}.weight'], state[f'{prefix}{i}.bias']) for i in idx]
    if algo == 'sac':
        if 'actor.mu.weight' not in state:
            raise _fail(path, 'no actor.mu layer: not an SAC actor')
        layers.append((state['actor.mu.weight'], state['actor.mu.bias']))
    if len(layers) < 2:
        raise _fail(path, f'no {prefix} layers: not a {algo.upper()} MlpPolicy actor')
    return layers


def import_sb3(path: str, spec: ObservationSpec, preset: str = 'paper',
               normalized: bool = False, command: str = '') -> Policy:
    """The actor of an SB3 TD3 or SAC model as a gyre Policy (checkpoint format)."""
    data, state, version = read_sb3(path)
    module = (data.get('policy_class') or {}).get('__module__', '')
    if module not in ALGOS:
        raise _fail(path, f'policy class from {module or "?"}: only TD3 and SAC actors import')
    algo = ALGOS[module]
    kwargs = data.get('policy_kwargs') or {}
    act = kwargs.get('activation_fn')
    if act is not None and 'ReLU' not in json.dumps(act):
        raise _fail(path, f'activation {act}: only ReLU networks import')
    space = data.get('action_space') or {}
    low, high = _numbers(space.get('low', '')), _numbers(space.get('high', ''))
    if not (len(low) == len(high) == 2 and np.allclose(low, -U_MAX) and np.allclose(high, U_MAX)):
        raise _fail(path, f'action space [{low}, {high}] is not the env\'s [-{U_MAX}, {U_MAX}]^2')
    shape = _numbers((data.get('observation_space') or {}).get('_shape', ''))
    if shape != [spec.dim]:
        raise _fail(path, f'observations of shape {shape}, the spec {spec.kind} M={spec.memory} '
                          f'with_params={spec.with_params} has {spec.dim}')
    layers = actor_layers(state, algo, path)
    hidden = tuple(int(w.shape[0]) for w, _ in layers[:-1])
    actor = ActorMLP(spec.dim, hidden, U_MAX)
    sd: dict[str, Any] = {}
    for j, (w, b) in enumerate(layers):
        sd[f'net.{2 * j}.weight'], sd[f'net.{2 * j}.bias'] = w.float(), b.float()
    p = get_preset(preset)
    if normalized:
        loc, scale = normalisation(spec, p.strength, p.param_normalisation)
        sd['obs_loc'], sd['obs_scale'] = torch.from_numpy(loc), torch.from_numpy(scale)
    else:
        sd['obs_loc'], sd['obs_scale'] = torch.zeros(spec.dim), torch.ones(spec.dim)
    try:
        actor.load_state_dict(sd)
    except RuntimeError as e:
        raise _fail(path, f'the actor does not fit the spec ({" ".join(str(e).split())[:300]})') \
            from None
    meta = {'name': f'sb3_{algo}_{spec.kind}', 'source': {'format': 'stable-baselines3',
                                                          'algo': algo, 'version': version,
                                                          'file': str(path),
                                                          'normalized': normalized},
            'preset': p.name, 'command': command}
    return Policy(spec, actor, meta, hidden)
