"""Which torch device a learner runs on: `--device {auto,cpu,cuda}` of the training commands."""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

DEVICES = ('auto', 'cpu', 'cuda')


def resolve_device(name: str) -> 'torch.device':
    """'auto': the first CUDA device when torch sees one, else the CPU; 'cuda' or 'cuda:N'
    without CUDA: a ValueError that says why (a CPU build of torch, or no GPU visible)."""
    import torch  # noqa: PLC0415 - the CLI's parsers import DEVICES without torch
    if name == 'auto':
        return torch.device('cuda' if torch.cuda.is_available() else 'cpu')
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f'--device {name!r} is not a torch device (one of {DEVICES}, or '
                         'cuda:N)') from None
    if device.type not in ('cpu', 'cuda'):
        raise ValueError(f'--device {name!r}: gyre trains on cpu or cuda')
    if device.type == 'cuda':
        if not torch.cuda.is_available():
            build = 'a CPU-only build' if torch.version.cuda is None else \
                f'built for CUDA {torch.version.cuda}, but no GPU is visible'
            raise ValueError(f'--device {name}: torch {torch.__version__} is {build}; use '
                             '--device cpu or auto')
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f'--device {name}: there are {torch.cuda.device_count()} CUDA '
                             'devices')
    return device


def describe(device: 'torch.device') -> str:
    """The device in words for logs and benchmark tables."""
    import torch  # noqa: PLC0415
    if device.type == 'cuda':
        return f'{device} ({torch.cuda.get_device_name(device)})'
    return f'cpu ({torch.get_num_threads()} threads)'
