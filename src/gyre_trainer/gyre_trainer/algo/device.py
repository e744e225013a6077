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


def slow_bf16_reason(device: 'torch.device') -> str | None:
    """Why bf16 matmuls are slow on `device`, or None where they are native (CUDA, or a CPU
    with AVX512-BF16 / AMX that oneDNN uses). Elsewhere torch emulates them: on an AVX2-only
    CPU a batched K = 15 update took 17.7x as long in bf16 as in fp32 (docs/performance.md)."""
    import torch  # noqa: PLC0415
    if device.type != 'cpu' or torch.ops.mkldnn._is_mkldnn_bf16_supported():
        return None
    return (f'this CPU ({torch.backends.cpu.get_cpu_capability()}) has no bf16 instructions, '
            'so torch emulates bf16 and the update runs many times slower than fp32; '
            'leave out --bf16 here')
