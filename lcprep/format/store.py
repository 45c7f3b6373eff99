"""The dataset's files in a store (a local folder or a URL, :mod:`lcprep.io.store`): writing
samples.jsonl, manifest.json (last) and build.json, and reading them back, checked.

Every JSON file is written canonically (:func:`lcprep.io.jsonio.json_bytes`) and atomically, so the
same build writes the same bytes and a reader never sees a half-written file. The packer calls
these helpers; ``verify``, ``stats`` and lctrain read with them. Reading goes through
:func:`lcprep.io.urls.filesystem`, one small function over fsspec, so local folders and URLs
(``s3://``, ``https://``, ...) are read the same way.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from lcprep.config import BuildConfig
from lcprep.errors import FormatError
from lcprep.format.manifest import Manifest, ShardEntry, parse_manifest
from lcprep.format.names import (
    BUILD_FORMAT,
    BUILD_JSON,
    DATASET_RE,
    MANIFEST,
    SAMPLES_INDEX,
    safe_dataset_path,
)
from lcprep.format.records import (
    build_manifest,
    build_record,
    index_row_problem,
    samples_index_bytes,
)
from lcprep.io.jsonio import json_bytes, parse_json
from lcprep.io.store import LocalStore, Store, open_store
from lcprep.io.urls import MAX_JSON_BYTES, exists, filesystem, join, read_bytes

MAX_INDEX_BYTES = 1 << 34  # samples.jsonl is read whole; far above any real index


def _written(store: Store, name: str) -> Path | str:
    return store.path(name) if isinstance(store, LocalStore) else join(store.location, name)


def write_samples_index(dataset_dir: str | Path | Store, rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Write samples.jsonl atomically (a folder, a URL or a store); returns the manifest's
    ``samples_index`` entry."""
    data = samples_index_bytes(rows)
    open_store(dataset_dir).write_bytes(SAMPLES_INDEX, data)
    return {"file": SAMPLES_INDEX, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def write_manifest(
    dataset_dir: str | Path | Store,
    *,
    config: BuildConfig,
    scale: int,
    tte: int,
    inputs: Sequence[Mapping[str, Any]],
    shards: Sequence[ShardEntry],
    rows: Sequence[Mapping[str, Any]],
    versions_: Mapping[str, str] | None = None,
    failed_inputs: Sequence[Mapping[str, str]] = (),
) -> Path | str:
    """Write samples.jsonl, then manifest.json (last, atomically), into a dataset folder, URL or
    store: the build's (and merge's) one way to finish a dataset. Call once all shards are final."""
    store = open_store(dataset_dir)
    index = write_samples_index(store, rows)
    manifest = build_manifest(
        config=config,
        scale=scale,
        tte=tte,
        inputs=inputs,
        shards=shards,
        rows=rows,
        samples_index=index,
        versions_=versions_,
        failed_inputs=failed_inputs,
    )
    store.write_bytes(MANIFEST, json_bytes(manifest))
    return _written(store, MANIFEST)


def write_build_json(
    out: str | Path | Store,
    config: BuildConfig,
    inputs: Sequence[Mapping[str, Any]],
    datasets: Sequence[str],
    versions_: Mapping[str, str] | None = None,
    failed_inputs: Sequence[Mapping[str, str]] = (),
    manifests: Mapping[str, bytes] | None = None,
) -> Path | str:
    """Write OUT/build.json atomically (no timestamps, no absolute temp paths): after every
    manifest, it marks the build finished. It pins the manifest of every dataset (``manifests``:
    dataset -> the bytes written; read back from OUT when not given)."""
    store = open_store(out)
    if manifests is None:
        manifests = {d: data for d in datasets if (data := store.read_bytes(f"{d}/{MANIFEST}")) is not None}
    record = build_record(config, inputs, datasets, versions_, failed_inputs, manifests)
    store.write_bytes(BUILD_JSON, json_bytes(record))
    return _written(store, BUILD_JSON)


def load_manifest(dir_or_url: str | Path, storage_options: dict | None = None, *, schema: bool = False) -> Manifest:
    """The parsed manifest of the dataset folder (or URL) ``dir_or_url``."""
    where = join(str(dir_or_url), MANIFEST)
    return parse_manifest(read_bytes(where, MAX_JSON_BYTES, storage_options), where, schema=schema)


def read_build(url: str | Path, storage_options: dict | None = None, *, confine: bool = True) -> tuple[dict, bytes]:
    """(build.json, its exact bytes) of the build root at ``url``; dataset folders checked safe.

    ``confine=False`` checks the format tag only: :func:`find_datasets` then skips (and ``lcprep
    verify`` reports) each name that is not a folder roi-xK/tte-T under the root, rather than the
    whole file being refused."""
    where = join(str(url), BUILD_JSON)
    data = read_bytes(where, MAX_JSON_BYTES, storage_options)
    build = parse_json(data, where)
    if not isinstance(build, dict) or build.get("format") != BUILD_FORMAT:
        got = repr(build)[:80] if not isinstance(build, dict) else repr(build.get("format"))
        raise FormatError(where, None, got, f"format '{BUILD_FORMAT}'")
    if not confine:
        return build, data
    datasets = build.get("datasets")
    if not isinstance(datasets, list):
        raise FormatError(where, None, repr(datasets)[:80], "a list of dataset folders")
    for name in datasets:
        safe_dataset_path(name, where)
    return build, data


def read_build_json(out: str | Path, *, confine: bool = True) -> dict[str, Any]:
    """OUT/build.json as a dict (:func:`read_build`)."""
    return read_build(out, confine=confine)[0]


def read_samples_index(dir_or_url: str | Path) -> list[dict[str, Any]]:
    """Rows of samples.jsonl; a malformed line raises FormatError naming its 1-based line."""
    where = join(str(dir_or_url), SAMPLES_INDEX)
    rows = []
    for i, line in enumerate(read_bytes(where, MAX_INDEX_BYTES).decode("utf-8", "replace").splitlines(), start=1):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            raise FormatError(where, i, line, "one JSON object per line") from None
        except RecursionError:
            raise FormatError(where, i, line, "one JSON object per line (not nested a thousand deep)") from None
        if not isinstance(row, dict) or "key" not in row or "status" not in row:
            raise FormatError(where, i, line, 'an object with "key" and "status"')
        problem = index_row_problem(row)
        if problem:
            raise FormatError(where, i, line, problem)
        rows.append(row)
    return rows


def shard_urls(dir_or_url: str | Path, manifest: Manifest, split: str) -> list[str]:
    """Full paths/URLs of one split's shards, in manifest order (for WebDataset or lctrain)."""
    return [join(str(dir_or_url), sh.file) for sh in manifest.shards_of(split)]


def find_datasets(root: str | Path) -> list[str]:
    """Dataset folders (relative names, e.g. ``roi-x3/tte-20``) under a build root, or ``["."]``
    when ``root`` is itself a dataset folder. Found by their manifest.json, and by build.json."""
    root = str(root)
    if exists(join(root, MANIFEST)):
        return ["."]
    fs, path = filesystem(root)
    found = set()
    for p in fs.glob(path.rstrip("/") + "/roi-x*/tte-*/" + MANIFEST):
        parts = p.rstrip("/").split("/")
        found.add(f"{parts[-3]}/{parts[-2]}")
    if exists(join(root, BUILD_JSON)):
        record = read_build_json(root, confine=False)
        listed = record.get("datasets")
        if isinstance(listed, list):
            found.update(d for d in listed if isinstance(d, str) and DATASET_RE.match(d))
    return sorted(found)
