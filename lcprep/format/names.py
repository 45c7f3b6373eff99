"""What the dataset's files are called on disk, and the checks that a name read from disk is safe.

Layout (docs/dataset-format.md)::

    OUT/build.json
    OUT/roi-x{k}/tte-{t}/manifest.json      written last
    OUT/roi-x{k}/tte-{t}/samples.jsonl      one row per planned window, sorted by key
    OUT/roi-x{k}/tte-{t}/{split}-{NNNNNN}.tar

A name that a manifest or build.json gives is opened only once :func:`safe_name` (a plain file
name) or :func:`safe_dataset_path` (a folder ``roi-xK/tte-T`` under the root) has accepted it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

from lcprep.errors import FormatError

BUILD_FORMAT = "lcprep-build"
DATASET_FORMAT = "lcprep-dataset"
FORMAT_VERSION = 1
BUILD_JSON = "build.json"
WORK = ".work"  # OUT/.work/: an unfinished build's state and units (removed once build.json is written)
STATE = "state.json"  # OUT/.work/state.json: what --resume must match (lcprep.build.state)
MANIFEST = "manifest.json"
SAMPLES_INDEX = "samples.jsonl"
SPLITS: tuple[str, ...] = ("train", "val")
SHARD_RE = re.compile(r"^(train|val)-(\d{6})\.tar$")
SAFE_COMPONENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,199}$")
# A dataset folder under a build root (the manifest schema's "dataset" pattern): what build.json
# may name. Anything else ("../../elsewhere", "/etc", "a/../../b") is never opened.
DATASET_RE = re.compile(r"^roi-x[1-9][0-9]*/tte-[0-9]+$")
TMP_SUFFIX = ".tmp"


def dataset_name(scale: int, tte: int) -> str:
    """``roi-x3/tte-20``: the dataset's folder relative to the build root."""
    return f"roi-x{int(scale)}/tte-{int(tte)}"


def shard_name(split: str, index: int) -> str:
    """``train-000000.tar``; brace-expandable as ``train-{000000..000007}.tar``."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    return f"{split}-{int(index):06d}.tar"


def brace_pattern(files: Sequence[str]) -> str | None:
    """``train-{000000..000007}.tar`` for a contiguous run of shard names of one split, else None."""
    parsed = [SHARD_RE.match(f) for f in files]
    if not parsed or not all(parsed):
        return None
    splits = {m.group(1) for m in parsed}  # type: ignore[union-attr]
    idx = sorted(int(m.group(2)) for m in parsed)  # type: ignore[union-attr]
    if len(splits) != 1 or idx != list(range(idx[0], idx[0] + len(idx))):
        return None
    split = splits.pop()
    if len(idx) == 1:
        return shard_name(split, idx[0])
    return f"{split}-{{{idx[0]:06d}..{idx[-1]:06d}}}.tar"


def safe_name(name: Any, where: str, what: str = "a plain file name") -> str:
    """A file name from a manifest: one path component, no '..', no separators, no hidden files."""
    if not isinstance(name, str) or not SAFE_COMPONENT.match(name) or ".." in name:
        raise FormatError(where, None, repr(name), f"{what} (letters, digits, '_', '-', '.', no '/' or '..')")
    return name


def safe_dataset_path(name: Any, where: str) -> str:
    """A dataset folder from build.json, e.g. ``roi-x3/tte-20``: relative, plain components."""
    if not isinstance(name, str) or not name:
        raise FormatError(where, None, repr(name), "a relative dataset folder like 'roi-x3/tte-20'")
    for part in name.split("/"):
        safe_name(part, where, "a relative dataset folder like 'roi-x3/tte-20'")
    return name
