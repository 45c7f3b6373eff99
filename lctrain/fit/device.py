"""The torch device of a run (``--device auto|cpu|cuda|cuda:N``), shared by fit and eval."""

from __future__ import annotations

import torch

from lcprep.errors import ConfigError


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except RuntimeError:
        raise ConfigError(f"--device {name!r}: use auto, cpu, cuda or cuda:N") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda: no CUDA device is available (torch is the CPU build or no GPU)")
    return dev
