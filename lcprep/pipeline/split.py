"""Deterministic train/val split by group (a vehicle track, or a whole drive).

A group's side depends only on (seed, group name): sha256 of both mapped to [0, 1) and compared with
the validation fraction. So windows of one group never straddle the split, adding a drive never moves
another drive's groups, and the same seed gives the same split on every machine (never Python's
``hash()``, which is salted per process).
"""

from __future__ import annotations

import hashlib

from lcprep.config import SPLIT_BY
from lcprep.errors import ConfigError


def group_of(drive: str, track_id: int, split_by: str = "track") -> str:
    """The group a window belongs to: ``r1d1/v000012`` (track) or ``r1d1`` (drive)."""
    if split_by == "track":
        return f"{drive}/v{int(track_id):06d}"
    if split_by == "drive":
        return drive
    raise ConfigError(f"--split-by must be one of {SPLIT_BY}, got {split_by!r}")


def unit_hash(seed: int, group: str) -> float:
    """sha256(seed, group) as a number in [0, 1), from the first 8 bytes of the digest."""
    digest = hashlib.sha256(f"lcprep-split\0{int(seed)}\0{group}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def split_of(group: str, seed: int = 0, val_fraction: float = 0.15) -> str:
    """``"val"`` for about ``val_fraction`` of groups, ``"train"`` for the rest."""
    if not 0.0 <= val_fraction <= 1.0:
        raise ConfigError(f"--val-fraction must be within 0..1, got {val_fraction}")
    return "val" if unit_hash(seed, group) < val_fraction else "train"


def assign(drive: str, track_id: int, split_by: str = "track", seed: int = 0, val_fraction: float = 0.15) -> str:
    """Split of one window, from its drive and track."""
    return split_of(group_of(drive, track_id, split_by), seed, val_fraction)
