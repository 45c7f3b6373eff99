"""The records a build writes, as plain dicts: the manifest of a dataset and build.json, with
their provenance (input files by size and sha256, versions, the flow and codec blocks), and the
rows of samples.jsonl. Pure functions (no I/O besides reading the inputs' bytes and the versions);
:mod:`lcprep.format.store` writes them.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import platform
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lcprep._version import __version__
from lcprep.config import BuildConfig
from lcprep.errors import IntegrityError, MissingInputError
from lcprep.format.names import (
    BUILD_FORMAT,
    DATASET_FORMAT,
    FORMAT_VERSION,
    SHARD_RE,
    SPLITS,
    brace_pattern,
    dataset_name,
)
from lcprep.io.jsonio import plain
from lcprep.io.urls import file_digest
from lcprep.prevention.model import CLASS_NAMES, FILE_ROLES, DriveFiles

if TYPE_CHECKING:
    from lcprep.format.manifest import ShardEntry

FLOW_QUANTISATION = "q = clip(round(v / bound * 127) + 128, 1, 255)"


def file_fingerprint(path: str | Path) -> dict[str, Any]:
    """``{"bytes": n, "sha256": hex}`` of a local file, read in 1 MiB chunks (videos are large)."""
    try:
        n, digest = file_digest(path)
    except FileNotFoundError:
        raise MissingInputError(f"{path}: file not found") from None
    return {"bytes": n, "sha256": digest}


def _dist_version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "not-installed"


def versions() -> dict[str, str]:
    """Versions that shape the bytes of a build. Never imports webdataset (it imports torch)."""
    import zlib

    import cv2
    import numpy

    return {
        "lcprep": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "opencv": cv2.__version__,
        "zlib": zlib.ZLIB_RUNTIME_VERSION,  # compresses flow.png (lcprep.format.png)
        "webdataset": _dist_version("webdataset"),
    }


def _recorded_path(path: Path, root: str | Path | None) -> str:
    # Relative to the source root the user gave, so build.json names no temp folders.
    if root is not None:
        try:
            return Path(path).resolve().relative_to(Path(root).resolve()).as_posix()
        except ValueError:
            pass
    return Path(path).as_posix()


def input_record(
    files: DriveFiles, root: str | Path | None = None, facts: dict[str, Any] | None = None
) -> dict[str, Any]:
    """``{"drive": name, "files": {role: {"path", "bytes", "sha256"}}}`` for one drive's present files,
    plus ``facts`` (the build's undistortion decision, counts of odd rows and ids <= 0) when given.

    ``root`` is the SRC folder the drive was found under; paths inside it are recorded relative to it.
    """
    out: dict[str, Any] = {}
    for role in FILE_ROLES:
        path = getattr(files, role, None)
        if path is None:
            continue
        out[role] = {"path": _recorded_path(Path(path), root), **file_fingerprint(path)}
    record: dict[str, Any] = {"drive": files.name, "files": out}
    if facts:
        record.update(facts)
    return record


def flow_record(config: BuildConfig) -> dict[str, Any]:
    """The manifest's ``flow`` block: how flow was computed and stored."""
    return {
        "algorithm": config.flow.algorithm,
        "params": dict(config.flow.params),
        "bound": float(config.flow.bound),
        "dtype": "uint8",
        "quantisation": FLOW_QUANTISATION,
        "computed_at": "size x size grey crops",
        "lossy": True,
    }


_RGB_LAYOUT = {"jpg": "filmstrip-vertical", "png": "filmstrip-vertical", "npy": "(N,S,S,3) uint8"}
_FLOW_LAYOUT = {
    "npy": "(N-1,S,S,2) uint8",
    "png": "filmstrip-vertical grey, field i = rows i*S..(i+1)*S, x left half, y right half",
}


def codecs_record(config: BuildConfig) -> dict[str, Any]:
    """The ``codecs`` block (manifest and sample json): member name, codec, layout, lossy."""
    rgb: dict[str, Any] = {
        "member": f"rgb.{config.rgb_codec}",
        "codec": config.rgb_codec,
        "layout": _RGB_LAYOUT.get(config.rgb_codec, config.rgb_codec),
        "lossy": config.rgb_codec == "jpg",
    }
    if config.rgb_codec == "jpg":
        rgb["quality"] = int(config.jpeg_quality)
        rgb["sampling"] = {"444": "4:4:4", "420": "4:2:0"}[config.jpeg_sampling]
    flow = {
        "member": f"flow.{config.flow_codec}",
        "codec": config.flow_codec,
        "layout": _FLOW_LAYOUT.get(config.flow_codec, config.flow_codec),
        "lossy": False,  # the quantisation is lossy (flow.lossy); the codec itself is not
    }
    return {"rgb": rgb, "flow": flow}


def written_row(key: str, split: str, label: int, shard: str) -> dict[str, Any]:
    """samples.jsonl row of a window that was packed into ``shard``."""
    return {"key": key, "status": "written", "split": split, "label": int(label), "shard": shard}


def samples_index_bytes(rows: Iterable[Mapping[str, Any]]) -> bytes:
    """samples.jsonl content: one compact JSON object per line, sorted by key; keys must be unique."""
    ordered = sorted(rows, key=lambda r: r["key"])
    for a, b in zip(ordered, ordered[1:], strict=False):
        if a["key"] == b["key"]:
            raise IntegrityError(f"samples index: key {a['key']!r} appears twice")
    lines = [json.dumps(dict(r), sort_keys=True, separators=(",", ":")) + "\n" for r in ordered]
    return "".join(lines).encode()


def split_counts(rows: Iterable[Mapping[str, Any]]) -> tuple[dict[str, dict[str, int]], dict[str, int]]:
    """(per split: class name -> written samples, skipped reason -> count) from samples.jsonl rows."""
    classes = {s: {name: 0 for name in CLASS_NAMES} for s in SPLITS}
    skipped: dict[str, int] = {}
    for r in rows:
        if r["status"] == "written":
            classes[r["split"]][CLASS_NAMES[int(r["label"])]] += 1
        else:
            skipped[r["reason"]] = skipped.get(r["reason"], 0) + 1
    return classes, dict(sorted(skipped.items()))


def build_manifest(
    *,
    config: BuildConfig,
    scale: int,
    tte: int,
    inputs: Sequence[Mapping[str, Any]],
    shards: Sequence[ShardEntry],
    rows: Sequence[Mapping[str, Any]],
    samples_index: Mapping[str, Any],
    versions_: Mapping[str, str] | None = None,
    failed_inputs: Sequence[Mapping[str, str]] = (),
) -> dict[str, Any]:
    """The manifest of one (scale, TTE) dataset as a dict (pure: no I/O besides ``versions()``).

    Class counts, skipped counts and totals come from ``rows`` (the samples.jsonl rows), and are
    checked against ``shards`` so the manifest cannot disagree with itself. ``failed_inputs``
    (``[{drive, error}]``, drives a ``--keep-going`` build dropped) appears only when not empty.
    """
    classes, skipped = split_counts(rows)
    splits: dict[str, Any] = {}
    for s in SPLITS:
        mine = [sh for sh in shards if sh.split == s]
        n = sum(sh.samples for sh in mine)
        if n != sum(classes[s].values()):
            raise IntegrityError(
                f"{dataset_name(scale, tte)}: {s} shards hold {n} samples but samples.jsonl lists "
                f"{sum(classes[s].values())} written"
            )
        splits[s] = {"samples": n, "shards": len(mine), "classes": classes[s]}
        pattern = brace_pattern([sh.file for sh in mine])
        if pattern is not None:  # what WebDataset users paste: train-{000000..000007}.tar
            splits[s]["pattern"] = pattern
    names = [sh.file for sh in shards]
    if len(set(names)) != len(names):
        raise IntegrityError(f"{dataset_name(scale, tte)}: a shard is listed twice")
    manifest = {
        "format": DATASET_FORMAT,
        "format_version": FORMAT_VERSION,
        "dataset": dataset_name(scale, tte),
        "roi_scale": int(scale),
        "tte": int(tte),
        "horizon": int(config.horizon),
        "size": int(config.size),
        "classes": list(CLASS_NAMES),
        "config": plain(config.to_dict()),
        "config_fingerprint": config.fingerprint(),
        "versions": dict(versions_ if versions_ is not None else versions()),
        "inputs": plain(list(inputs)),
        "flow": flow_record(config),
        "codecs": codecs_record(config),
        "splits": splits,
        "shards": [sh.to_dict() for sh in sorted(shards, key=lambda sh: sh.file)],
        "skipped": skipped,
        "samples_index": dict(samples_index),
        "total_samples": sum(sh.samples for sh in shards),
    }
    if failed_inputs:
        manifest["failed_inputs"] = plain(list(failed_inputs))
    return manifest


def build_record(
    config: BuildConfig,
    inputs: Sequence[Mapping[str, Any]],
    datasets: Sequence[str],
    versions_: Mapping[str, str] | None = None,
    failed_inputs: Sequence[Mapping[str, str]] = (),
    manifests: Mapping[str, bytes] | None = None,
) -> dict[str, Any]:
    """build.json. ``manifests`` (dataset -> the exact bytes of its manifest.json) are pinned by
    size and sha256, so that a dataset manifest changed (and re-signed) after the build is caught
    at the root (``lcprep verify``, ``pull``)."""
    record = {
        "format": BUILD_FORMAT,
        "format_version": FORMAT_VERSION,
        "config": plain(config.to_dict()),
        "config_fingerprint": config.fingerprint(),
        "versions": dict(versions_ if versions_ is not None else versions()),
        "inputs": plain(list(inputs)),
        "datasets": sorted(datasets),
    }
    if failed_inputs:  # only then, so a build without failures keeps its bytes
        record["failed_inputs"] = plain(list(failed_inputs))
    if manifests is not None:
        record["manifests"] = {name: manifest_pin(data) for name, data in sorted(manifests.items())}
    return record


def manifest_pin(data: bytes) -> dict[str, Any]:
    """How build.json pins one dataset manifest: its size and sha256."""
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


_ROW_FIELDS = {
    "written": {"key": str, "status": str, "split": str, "label": int, "shard": str},
    "skipped": {"key": str, "status": str, "reason": str, "detail": str, "label": int},
}


def index_row_problem(row: dict[str, Any]) -> str | None:
    """What a samples.jsonl row lacks to be one the build writes (None when fine): the fields of
    its status with their types, a label of 0, 1 or 2, a split, a shard name."""
    fields_ = _ROW_FIELDS.get(row.get("status"))  # type: ignore[arg-type]
    if fields_ is None:
        return 'a row whose "status" is "written" or "skipped"'
    for name, typ in fields_.items():
        v = row.get(name)
        if not isinstance(v, typ) or isinstance(v, bool):
            return f'a {row["status"]} row with "{name}" as {typ.__name__}'
    if row["label"] not in (0, 1, 2):
        return 'a row with "label" 0, 1 or 2'
    if row["status"] == "written" and (row["split"] not in SPLITS or SHARD_RE.match(row["shard"]) is None):
        return 'a written row with a split (train, val) and a shard name like train-000000.tar'
    return None
