"""Checkpoints: everything needed to continue training exactly, written atomically.

A checkpoint holds the model parts, their optimisers (and AMP scalers), the epoch just finished,
the whole fit config, the dataset manifest's sha256, the metric history, the best score so far and
the RNG states, so ``--resume`` after epoch k computes the same weights as an uninterrupted run.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lcprep.errors import ConfigError, IntegrityError

FORMAT = "lctrain-checkpoint"
VERSION = 1


def rng_state() -> dict[str, Any]:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def save(path: str | Path, state: dict[str, Any]) -> None:
    """torch.save to a temp name beside the target, then os.replace: readers never see half a file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format": FORMAT, "format_version": VERSION, **state}, tmp)
    os.replace(tmp, path)


def keep_as(src: str | Path, dst: str | Path) -> None:
    """Make dst the same checkpoint as src, atomically: a hard link where the filesystem allows
    (a full-size disjoint checkpoint is ~0.5 GB; the next save of src replaces src's name, not the
    linked file), else a copy."""
    src, dst = Path(src), Path(dst)
    tmp = dst.with_name(dst.name + ".tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        import shutil

        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def load(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint")
    try:
        # weights_only=False: our own file holds numpy RNG state and plain Python objects.
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise IntegrityError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise IntegrityError(f"{path}: not an lctrain checkpoint (format {state.get('format') if isinstance(state, dict) else type(state).__name__!r})")
    if state.get("format_version") != VERSION:
        raise IntegrityError(f"{path}: checkpoint format version {state.get('format_version')}, this lctrain reads {VERSION}")
    return state
