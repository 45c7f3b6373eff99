"""The dataset contract on disk: build.json, manifest.json, samples.jsonl, and their provenance.

Every JSON file here is written canonically (sorted keys, indent 2, trailing newline) and atomically
(temp name, fsync, ``os.replace``), so the same build writes the same bytes and a reader never sees a
half-written file. The packer calls these helpers; ``verify``, ``stats`` and lctrain read with them.

File access for reading goes through :func:`filesystem`, one small function over fsspec, so local
folders and URLs (``s3://``, ``https://``, ...) are read the same way.

Layout (docs/dataset-format.md)::

    OUT/build.json
    OUT/roi-x{k}/tte-{t}/manifest.json      written last
    OUT/roi-x{k}/tte-{t}/samples.jsonl      one row per planned window, sorted by key
    OUT/roi-x{k}/tte-{t}/{split}-{NNNNNN}.tar
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import platform
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from lcprep._version import __version__
from lcprep.config import BuildConfig
from lcprep.errors import FormatError, IntegrityError, MissingInputError
from lcprep.io.atomic import atomic_write_bytes
from lcprep.io.store import LocalStore, Store, open_store
from lcprep.io.urls import MAX_JSON_BYTES, exists, file_digest, filesystem, join, read_bytes
from lcprep.prevention.model import CLASS_NAMES, FILE_ROLES, DriveFiles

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
MAX_INDEX_BYTES = 1 << 34  # samples.jsonl is read whole; far above any real index
_SAFE_COMPONENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,199}$")
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
# A dataset folder under a build root (the manifest schema's "dataset" pattern): what build.json
# may name. Anything else ("../../elsewhere", "/etc", "a/../../b") is never opened.
DATASET_RE = re.compile(r"^roi-x[1-9][0-9]*/tte-[0-9]+$")
TMP_SUFFIX = ".tmp"
FLOW_QUANTISATION = "q = clip(round(v / bound * 127) + 128, 1, 255)"


@dataclass(frozen=True)
class ShardEntry:
    """One finished shard as the manifest lists it."""

    file: str  # e.g. "train-000003.tar", relative to the dataset folder
    split: str  # "train" or "val"
    samples: int
    bytes: int
    sha256: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ShardEntry:
        return cls(
            file=str(d["file"]),
            split=str(d["split"]),
            samples=int(d["samples"]),
            bytes=int(d["bytes"]),
            sha256=str(d["sha256"]),
        )

    @classmethod
    def of_file(cls, path: str | Path, split: str, samples: int) -> ShardEntry:
        """Fingerprint a finished shard on disk."""
        fp = file_fingerprint(path)
        return cls(Path(path).name, split, int(samples), fp["bytes"], fp["sha256"])


# ----------------------------------------------------------------------------------------- names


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


# ----------------------------------------------------------------------------------- provenance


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


# ----------------------------------------------------------------------------------- writing


def plain(obj: Any) -> Any:
    """``obj`` as JSON would read it back (tuples become lists), so dicts validate like files do."""
    return json.loads(json.dumps(obj, allow_nan=False))


def json_bytes(obj: Any) -> bytes:
    """Canonical JSON: sorted keys, indent 2, trailing newline (same object, same bytes)."""
    return (json.dumps(obj, sort_keys=True, indent=2, ensure_ascii=False, allow_nan=False) + "\n").encode()


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    """Canonical JSON written atomically; an object that is not JSON leaves the old file as it was."""
    return atomic_write_bytes(path, json_bytes(obj))


def _written(store: Store, name: str) -> Path | str:
    return store.path(name) if isinstance(store, LocalStore) else join(store.location, name)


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


def write_samples_index(dataset_dir: str | Path | Store, rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Write samples.jsonl atomically (a folder, a URL or a store); returns the manifest's
    ``samples_index`` entry."""
    data = samples_index_bytes(rows)
    open_store(dataset_dir).write_bytes(SAMPLES_INDEX, data)
    return {"file": SAMPLES_INDEX, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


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


# ----------------------------------------------------------------------------------- reading


def safe_name(name: Any, where: str, what: str = "a plain file name") -> str:
    """A file name from a manifest: one path component, no '..', no separators, no hidden files."""
    if not isinstance(name, str) or not _SAFE_COMPONENT.match(name) or ".." in name:
        raise FormatError(where, None, repr(name), f"{what} (letters, digits, '_', '-', '.', no '/' or '..')")
    return name


def safe_dataset_path(name: Any, where: str) -> str:
    """A dataset folder from build.json, e.g. ``roi-x3/tte-20``: relative, plain components."""
    if not isinstance(name, str) or not name:
        raise FormatError(where, None, repr(name), "a relative dataset folder like 'roi-x3/tte-20'")
    for part in name.split("/"):
        safe_name(part, where, "a relative dataset folder like 'roi-x3/tte-20'")
    return name


def parse_json(data: bytes, where: str) -> Any:
    """JSON from bytes; a malformed file is a FormatError naming file, line and text."""
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise FormatError(where, None, repr(data[:40]), "UTF-8 JSON") from exc
    except RecursionError:
        raise FormatError(where, None, repr(data[:40]), "JSON nested less than a thousand levels deep") from None
    except json.JSONDecodeError as exc:
        line = data.decode("utf-8").splitlines()[exc.lineno - 1] if exc.lineno else ""
        raise FormatError(where, exc.lineno, line, f"JSON ({exc.msg})") from exc


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _file_entry(entry: Any, where: str, what: str) -> FileEntry:
    if not isinstance(entry, dict):
        raise FormatError(where, None, repr(entry)[:80], f"{what}: an object with file, bytes, sha256")
    safe_name(entry.get("file"), where)
    n = entry.get("bytes")
    if not _count(n):
        raise FormatError(where, None, repr(n), f"{what} {entry.get('file')}: bytes as a non-negative integer")
    digest = entry.get("sha256")
    if not isinstance(digest, str) or not _HEX64.match(digest):
        raise FormatError(where, None, repr(digest), f"{what} {entry.get('file')}: sha256 as 64 lower-case hex digits")
    return FileEntry(entry["file"], n, digest)


@dataclass(frozen=True)
class FileEntry:
    """A file a manifest vouches for: name in the dataset folder, size and sha256."""

    file: str
    bytes: int
    sha256: str


@dataclass(frozen=True)
class Manifest:
    """A dataset's manifest.json, parsed once (:func:`parse_manifest`) and checked safe to act on:
    every file it lists is a plain name in the dataset folder with a size and a sha256.

    ``raw`` is the whole JSON object (verify checks it against the schema; stats and the MCAP
    export read its counts); ``data`` its exact bytes (lctrain records their sha256).
    """

    raw: dict[str, Any]
    data: bytes
    where: str
    shards: tuple[ShardEntry, ...]

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    @property
    def dataset(self) -> str:
        return str(self.raw.get("dataset", ""))

    def shards_of(self, split: str | None = None) -> list[ShardEntry]:
        return [s for s in self.shards if split is None or s.split == split]

    @property
    def splits(self) -> list[str]:
        return sorted({s.split for s in self.shards})

    def samples_index(self) -> FileEntry | None:
        """The samples.jsonl entry, its size and digest checked now (the name was checked at parse)."""
        index = self.raw.get("samples_index")
        return None if index is None else _file_entry(index, self.where, "samples_index")

    def listed_files(self) -> list[FileEntry]:
        """Every file the manifest vouches for: shards, then the samples index."""
        files = [FileEntry(s.file, s.bytes, s.sha256) for s in self.shards]
        index = self.samples_index()
        return files + ([index] if index is not None else [])


def parse_manifest(
    data: bytes, where: str = MANIFEST, require: Sequence[str] = (), *, schema: bool = False
) -> Manifest:
    """The one manifest parser: JSON, the keys a reader ``require``s, format and version, and every
    listed file safe to fetch and verify. ``schema=True`` (readers that use every field: sizes
    decide what is allocated, names what is opened) also checks the whole manifest against
    schemas/manifest.schema.json, one line naming the first violation; ``lcprep verify`` reports
    every violation as a finding instead."""
    manifest = parse_json(data, where)
    if not isinstance(manifest, dict):
        raise FormatError(where, None, repr(manifest)[:80], "a JSON object (an lcprep dataset manifest)")
    missing = [k for k in require if k not in manifest]
    if missing:
        raise FormatError(where, None, ", ".join(sorted(manifest)), f"an lcprep manifest with keys {missing}")
    if manifest.get("format") != DATASET_FORMAT:
        raise FormatError(where, None, repr(manifest.get("format")), f"format '{DATASET_FORMAT}'")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise FormatError(where, None, repr(manifest.get("format_version")), f"format_version {FORMAT_VERSION}")
    if schema:
        from lcprep.format.schemas_io import MANIFEST_SCHEMA, require_valid

        require_valid(manifest, MANIFEST_SCHEMA, where, "a dataset manifest")
    # Absent: a manifest that lists no shards (the MCAP export reads a dataset by its samples.jsonl);
    # readers that need the list say so with ``require``.
    listed = manifest.get("shards", [])
    if not isinstance(listed, list):
        raise FormatError(where, None, repr(listed)[:80], "a list of shards")
    seen: set[str] = set()
    shards = []
    for entry in listed:
        f = _file_entry(entry, where, "shard")
        if not isinstance(entry.get("split"), str) or not _SAFE_COMPONENT.match(entry["split"]):
            raise FormatError(where, None, repr(entry.get("split")), f"shard {f.file}: a split name")
        samples = entry.get("samples")
        if not _count(samples):
            raise FormatError(where, None, repr(samples), f"shard {f.file}: samples as a non-negative integer")
        if f.file in seen or f.file == MANIFEST:
            raise FormatError(where, None, f.file, "each shard listed once")
        seen.add(f.file)
        shards.append(ShardEntry(f.file, entry["split"], samples, f.bytes, f.sha256))
    index = manifest.get("samples_index")
    if index is not None:
        # Its name is checked now; its size and digest when the index itself is used
        # (Manifest.listed_files), so a reader that needs only the shards is not held up by it.
        if not isinstance(index, dict):
            raise FormatError(where, None, repr(index)[:80], "samples_index: an object with file, bytes, sha256")
        safe_name(index.get("file"), where)
        if index["file"] in seen or index["file"] == MANIFEST:
            raise FormatError(where, None, index["file"], "a samples index that is not also a shard")
    return Manifest(manifest, bytes(data), where, tuple(shards))


def load_manifest(dir_or_url: str | Path, storage_options: dict | None = None, *, schema: bool = False) -> Manifest:
    """The parsed manifest of the dataset folder (or URL) ``dir_or_url``."""
    where = join(str(dir_or_url), MANIFEST)
    return parse_manifest(read_bytes(where, MAX_JSON_BYTES, storage_options), where, schema=schema)


def read_manifest(dir_or_url: str | Path) -> dict[str, Any]:
    """The manifest.json of a dataset folder (or URL) as a dict, parsed by :func:`parse_manifest`
    and checked against its schema (its callers use every field)."""
    return load_manifest(dir_or_url, schema=True).raw


def read_json(location: str | Path) -> Any:
    return parse_json(read_bytes(str(location), MAX_JSON_BYTES), str(location))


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


def shard_urls(dir_or_url: str | Path, manifest: Mapping[str, Any], split: str) -> list[str]:
    """Full paths/URLs of one split's shards, in manifest order (for WebDataset or lctrain)."""
    return [join(str(dir_or_url), sh["file"]) for sh in manifest["shards"] if sh["split"] == split]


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
