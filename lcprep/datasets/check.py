"""What ``lcprep verify`` checks of one dataset folder, naming every problem found.

For each dataset folder: manifest.json against its schema; samples.jsonl against the manifest's
fingerprint and counts; every shard's byte size, sha256 and sample count (one streaming pass per
shard); every member name (no '/', no '..'), every sample's members, its json against the sample
schema, its decoding with ``lcprep.format.sample.decode_sample``, and that shapes and labels agree with
the json, the manifest and samples.jsonl. Files on disk that the manifest does not list (stray
shards, leftover ``*.tmp``) are problems too. A build root is checked dataset by dataset, plus
build.json. Files are read through ``lcprep.io.urls.filesystem``, so URLs work where fsspec does.

:mod:`lcprep.datasets.verify` runs these over a build root (and build.json); ``lcprep push`` runs them
before publishing (lcprep.datasets.share), which is why they sit apart from the root-level command.
"""

from __future__ import annotations

import hashlib
import json
import tarfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from lcprep.errors import LcprepError, MissingInputError
from lcprep.format.names import MANIFEST, SAMPLES_INDEX, SHARD_RE, SPLITS, TMP_SUFFIX, shard_name
from lcprep.format.records import split_counts
from lcprep.format.sample import NO_FRAMES_TO_EVENT, SampleError, decode_sample, event_of
from lcprep.format.schemas_io import MANIFEST_SCHEMA, SAMPLE_SCHEMA, schema_errors
from lcprep.format.store import MAX_INDEX_BYTES, read_samples_index
from lcprep.io.jsonio import read_json
from lcprep.io.lock import LOCK_NAMES
from lcprep.io.urls import filesystem, join, read_bytes
from lcprep.prevention.model import CLASS_NAMES, NLC

BUILD_KEYS = ("format", "format_version", "config", "config_fingerprint", "versions", "inputs", "datasets")
OPTIONAL_BUILD_KEYS = ("failed_inputs", "manifests")  # drives a --keep-going build dropped; manifest pins
MAX_PER_SHARD = 50  # findings kept per shard; one broken shard must not drown the report


@dataclass(frozen=True)
class Finding:
    """One problem: which dataset, which file, which sample key (may be empty), what is wrong."""

    dataset: str
    file: str
    key: str
    message: str

    def __str__(self) -> str:
        where = "/".join(p for p in (self.dataset if self.dataset != "." else "", self.file) if p)
        return f"{where or '.'}: {self.key + ': ' if self.key else ''}{self.message}"


@dataclass
class Report:
    root: str
    datasets: list[str] = field(default_factory=list)
    shards: int = 0
    samples: int = 0
    findings: list[Finding] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # valid, but worth saying (dropped drives)
    # A build root whose build did not finish: what is missing, and the command that completes it.
    incomplete: list[str] = field(default_factory=list)
    resume: str = ""

    @property
    def ok(self) -> bool:
        return not self.findings and not self.incomplete

    def summary(self) -> str:
        if self.incomplete and not self.findings:
            state = "INCOMPLETE"
        else:
            state = "OK" if self.ok else f"{len(self.findings)} problem(s)"
        return (
            f"{self.root}: {len(self.datasets)} dataset(s), {self.shards} shard(s), "
            f"{self.samples} sample(s) checked: {state}"
        )


class _HashingReader:
    """A read-only file wrapper that hashes and counts what passes through (one pass per shard)."""

    def __init__(self, f):
        self._f = f
        self.sha = hashlib.sha256()
        self.n = 0

    def read(self, size: int = -1) -> bytes:
        b = self._f.read(size)
        self.sha.update(b)
        self.n += len(b)
        return b

    def drain(self) -> None:
        while self.read(1 << 20):
            pass


def _safe_member(name: str) -> str | None:
    """Why a member name is unsafe or unusable, or None when fine."""
    if "/" in name or "\\" in name:
        return "contains a path separator"
    if ".." in name:
        return "contains '..'"
    if name.startswith(".") or "." not in name:
        return "is not KEY.EXTENSION"
    return None


def member_cap(manifest: Mapping[str, Any]) -> int:
    """The reader's member cap for this manifest's frames (lcprep.format.tar.member_cap)."""
    from lcprep.format.tar import member_cap as cap

    return cap(manifest.get("horizon"), manifest.get("size"))


def _samples(
    tar: tarfile.TarFile, report: Callable[[str, str], None], max_member_bytes: int
) -> Iterator[tuple[str, dict[str, bytes]]]:
    """(key, {extension: bytes}) per sample, in tar order, grouping members as WebDataset does.

    The reader's caps: a member over ``max_member_bytes`` or a sparse one (a few KB on disk that
    expand to GBs when read) is reported and skipped unread, so memory stays bounded."""
    key: str | None = None
    members: dict[str, bytes] = {}
    done: set[str] = set()
    for info in tar:
        why = _safe_member(info.name) if info.isreg() else "is not a regular file"
        if not why and info.issparse():
            why = "is a sparse file (refused: it expands when read)"
        if not why and info.size > max_member_bytes:
            why = f"is {info.size} bytes, over the limit of {max_member_bytes} for this manifest's frames"
        if why:
            report("", f"member {info.name!r} {why}")
            continue
        k, ext = info.name.split(".", 1)
        f = tar.extractfile(info)
        data = f.read() if f is not None else b""
        if k != key:
            if key is not None:
                yield key, members
            if k in done:
                report(k, "members of this key are not contiguous in the tar")
            key, members = k, {}
            done.add(k)
        if ext in members:
            report(k, f"member {info.name!r} appears twice")
        members[ext] = data
    if key is not None:
        yield key, members


def _check_sample(
    key: str,
    members: Mapping[str, bytes],
    shard: Mapping[str, Any],
    manifest: Mapping[str, Any],
    row: Mapping[str, Any] | None,
    report: Callable[[str, str], None],
) -> None:
    codecs = manifest.get("codecs", {})
    want = {"cls", "json", codecs.get("rgb", {}).get("member", "rgb.?"), codecs.get("flow", {}).get("member", "flow.?")}
    if set(members) != want:
        report(key, f"members {sorted(members)}, expected {sorted(want)}")
    if row is None:
        report(key, "not in samples.jsonl")
    elif row.get("status") != "written" or row.get("shard") != shard["file"]:
        report(key, f"samples.jsonl says {row.get('status')} in {row.get('shard')!r}, found in {shard['file']}")
    elif row.get("split") != shard["split"]:
        report(key, f"samples.jsonl says split {row.get('split')!r}, the shard is {shard['split']}")
    try:
        meta = json.loads(members["json"])
    except RecursionError:
        report(key, "json member unreadable: nests too deep")
        return
    except (KeyError, ValueError) as exc:
        report(key, f"json member unreadable: {exc}")
        return
    for err in schema_errors(meta, SAMPLE_SCHEMA):
        report(key, f"json: {err}")
    if schema_errors(meta, SAMPLE_SCHEMA):
        return  # reported above; its fields cannot be trusted for the checks below
    try:
        raw = {"__key__": key, **{ext: data for ext, data in members.items()}}
        # The manifest's frame count and size: image and npy headers are checked against them
        # before decoding (a JPEG header can claim 32000 x 32000 px in 100 KB).
        n, s = manifest.get("horizon"), manifest.get("size")
        sample = decode_sample(raw, size=s if isinstance(s, int) else None, n_frames=n if isinstance(n, int) else None)
    except SampleError as exc:
        report(key, f"does not decode: {exc.why}")
        return
    _agree(key, sample, meta, shard, manifest, row, report)


def _agree(key, sample, meta, shard, manifest, row, report) -> None:
    """Cross-field checks that a schema cannot express."""
    n, s = meta.get("n_frames"), manifest.get("size")
    if meta.get("key") != key:
        report(key, f"json key {meta.get('key')!r} differs from the tar key")
    if sample.rgb.shape != (n, s, s, 3):
        report(key, f"rgb shape {sample.rgb.shape}, expected {(n, s, s, 3)}")
    if not isinstance(n, int) or sample.flow.shape != (n - 1, s, s, 2):
        report(key, f"flow shape {sample.flow.shape}, expected {(n - 1 if isinstance(n, int) else '?', s, s, 2)}")
    label = sample.label
    if label != meta.get("label") or (row is not None and row.get("label") != label):
        report(key, f"labels disagree: cls {label}, json {meta.get('label')}, samples.jsonl "
                    f"{None if row is None else row.get('label')}")
    if 0 <= label < len(CLASS_NAMES) and meta.get("class_name") != CLASS_NAMES[label]:
        report(key, f"class_name {meta.get('class_name')!r} does not match label {label}")
    for field_, want in (("split", shard["split"]), ("roi_scale", manifest.get("roi_scale")),
                         ("tte", manifest.get("tte")), ("size", s), ("n_frames", manifest.get("horizon")),
                         ("horizon", manifest.get("horizon"))):
        if meta.get(field_) != want:
            report(key, f"json {field_} {meta.get(field_)!r}, expected {want!r}")
    for field_ in ("boxes", "roi_boxes", "padding_fraction"):
        if isinstance(meta.get(field_), list) and len(meta[field_]) != n:
            report(key, f"json {field_} has {len(meta[field_])} entries for {n} frames")
    first, last = meta.get("first_frame"), meta.get("last_frame")
    if isinstance(first, int) and isinstance(last, int) and last - first + 1 != n:
        report(key, f"frames {first}..{last} are not {n} frames")
    bound = manifest.get("flow", {}).get("bound")
    if meta.get("flow", {}).get("bound") != bound:
        report(key, f"json flow bound {meta.get('flow', {}).get('bound')!r}, manifest says {bound!r}")
    event, fte = event_of(meta), meta.get("frames_to_event")
    if label == NLC and (event is not None or fte != NO_FRAMES_TO_EVENT):
        report(key, "an NLC sample carries an event / frames_to_event (expected event type 0, frames_to_event -1)")
    if label != NLC:
        if event is None:
            report(key, "a lane-change sample has no event")
        elif isinstance(last, int) and fte != event.get("fe", 0) - last:
            report(key, f"frames_to_event {fte} is not event fe {event.get('fe')} - last_frame {last}")
        elif fte != meta.get("tte", 0) + meta.get("jitter", 0):
            report(key, f"frames_to_event {fte} is not tte + jitter")


def _check_shard(loc: str, name: str, shard: Mapping[str, Any], manifest, index, seen, report) -> int:
    fs, path = filesystem(join(loc, shard["file"]))
    file = shard["file"]
    count = 0

    def rep(key: str, msg: str) -> None:
        report(file, key, msg)

    try:
        with fs.open(path, "rb") as raw:
            reader = _HashingReader(raw)
            try:
                with tarfile.open(fileobj=reader, mode="r|") as tar:
                    for key, members in _samples(tar, rep, member_cap(manifest)):
                        count += 1
                        if key in seen:
                            rep(key, f"key also in {seen[key]}")
                        seen[key] = file
                        _check_sample(key, members, shard, manifest, index.get(key), rep)
            except (tarfile.TarError, EOFError, OSError) as exc:
                rep("", f"unreadable tar after {count} sample(s): {exc}")
            reader.drain()
    except FileNotFoundError:
        rep("", "listed in the manifest but missing")
        return 0
    if reader.n != shard.get("bytes"):
        rep("", f"size {reader.n} bytes, manifest says {shard.get('bytes')}")
    if reader.sha.hexdigest() != shard.get("sha256"):
        rep("", f"sha256 {reader.sha.hexdigest()}, manifest says {shard.get('sha256')}")
    if count != shard.get("samples"):
        rep("", f"holds {count} sample(s), manifest says {shard.get('samples')}")
    return count


def _check_index(loc, manifest, report) -> dict[str, dict[str, Any]]:
    entry = manifest.get("samples_index", {})
    try:
        data = read_bytes(join(loc, SAMPLES_INDEX), MAX_INDEX_BYTES)
    except MissingInputError:
        report(SAMPLES_INDEX, "", "missing")
        return {}
    if len(data) != entry.get("bytes") or hashlib.sha256(data).hexdigest() != entry.get("sha256"):
        report(SAMPLES_INDEX, "", "size or sha256 differs from the manifest's samples_index")
    try:
        rows = read_samples_index(loc)
    except LcprepError as exc:
        report(SAMPLES_INDEX, "", str(exc))
        return {}
    keys = [r["key"] for r in rows]
    if keys != sorted(set(keys)):
        report(SAMPLES_INDEX, "", "keys are not sorted and unique")
    for i, r in enumerate(rows, start=1):
        ok = (r.get("status") == "written" and {"key", "status", "split", "label", "shard"} == set(r)) or (
            r.get("status") == "skipped" and {"key", "status", "reason", "detail", "label"} == set(r)
        )
        if not ok or r.get("label") not in (0, 1, 2):
            report(SAMPLES_INDEX, r["key"], f"line {i}: unexpected row {json.dumps(r, sort_keys=True)[:120]}")
    try:
        classes, skipped = split_counts(r for r in rows if r.get("label") in (0, 1, 2))
    except KeyError as exc:
        report(SAMPLES_INDEX, "", f"a row lacks {exc}")
        return {r["key"]: r for r in rows}
    for s, counts in classes.items():
        if manifest.get("splits", {}).get(s, {}).get("classes") != counts:
            report(MANIFEST, "", f"splits.{s}.classes disagree with samples.jsonl ({counts})")
    if manifest.get("skipped") != skipped:
        report(MANIFEST, "", f"skipped disagrees with samples.jsonl ({skipped})")
    return {r["key"]: r for r in rows}


def _check_listing(loc, manifest, report) -> None:
    fs, path = filesystem(loc)
    listed = {sh.get("file") for sh in manifest.get("shards", [])}
    # A lock file or lease (lcprep.io.lock) is the lock of a pull or push there, running or killed:
    # not part of the dataset, never read as data, and removed by the next pull or push.
    known = listed | {MANIFEST, SAMPLES_INDEX} | LOCK_NAMES
    for p in sorted(fs.ls(path, detail=False)):
        name = p.rstrip("/").rsplit("/", 1)[-1]
        if name.endswith(TMP_SUFFIX):
            report(name, "", "leftover temporary file (an interrupted build?)")
        elif name.endswith(".tar") and name not in listed:
            report(name, "", "shard on disk that the manifest does not list")
        elif name not in known and not fs.isdir(p):
            report(name, "", "unexpected file in the dataset folder")


def _check_manifest_totals(manifest, report) -> None:
    shards = manifest.get("shards", [])
    for s, v in manifest.get("splits", {}).items():
        mine = [sh for sh in shards if sh.get("split") == s]
        if v.get("shards") != len(mine) or v.get("samples") != sum(sh.get("samples", 0) for sh in mine):
            report(MANIFEST, "", f"splits.{s} counts disagree with the shard list")
        if v.get("samples") != sum(v.get("classes", {}).values()):
            report(MANIFEST, "", f"splits.{s}.samples is not the sum of its classes")
    if manifest.get("total_samples") != sum(sh.get("samples", 0) for sh in shards):
        report(MANIFEST, "", "total_samples is not the sum of the shards' samples")
    for sh in shards:
        if not str(sh.get("file", "")).startswith(f"{sh.get('split')}-"):
            report(MANIFEST, "", f"shard {sh.get('file')} is listed under split {sh.get('split')}")
    for s in SPLITS:
        # Readers address a split as s-{000000..N}.tar: the numbers must run from 0 without holes.
        names = sorted(str(sh.get("file")) for sh in shards if sh.get("split") == s)
        if names and names != [shard_name(s, i) for i in range(len(names))]:
            report(MANIFEST, "", f"{s} shards are not numbered 0..{len(names) - 1}: {names[:4]}...")


def verify_dataset(
    loc: str, name: str, progress: bool = False, shards: bool = True
) -> tuple[list[Finding], int, int, dict]:
    """Findings, shards and samples checked, and the parsed manifest ({} when unreadable).

    ``shards=False``: the manifest, samples.jsonl and the folder's listing only, no shard opened
    (``lcprep push`` refuses a dataset whose manifest this rejects before uploading anything).
    """
    findings: list[Finding] = []
    per_file: dict[str, int] = {}

    def report(file: str, key: str, message: str) -> None:
        per_file[file] = per_file.get(file, 0) + 1
        if per_file[file] <= MAX_PER_SHARD:
            findings.append(Finding(name, file, key, message))
        elif per_file[file] == MAX_PER_SHARD + 1:
            findings.append(Finding(name, file, "", f"more problems in this file not listed (over {MAX_PER_SHARD})"))

    try:
        manifest = read_json(join(loc, MANIFEST))
    except LcprepError as exc:
        report(MANIFEST, "", str(exc))
        return findings, 0, 0, {}
    if not isinstance(manifest, dict):
        report(MANIFEST, "", "is not a JSON object")
        return findings, 0, 0, {}
    errors = schema_errors(manifest, MANIFEST_SCHEMA)
    for err in errors:
        report(MANIFEST, "", err)

    def stage(what: str, fn: Callable[[], Any], default: Any = None) -> Any:
        """Run one group of checks. On a schema-valid manifest it runs as is; on an invalid one
        (already reported above) a field of the wrong type stops only that group, as a finding,
        and the others still run: an ill-typed manifest is never a traceback."""
        if not errors:
            return fn()
        try:
            return fn()
        except (AttributeError, TypeError, KeyError, ValueError, IndexError) as exc:
            report(MANIFEST, "",
                   f"{what} not checked: the manifest's fields have the wrong types ({type(exc).__name__})")
            return default

    if name != "." and manifest.get("dataset") != name:
        report(MANIFEST, "", f"dataset {manifest.get('dataset')!r} but the folder is {name}")
    check_shards = shards
    listed = manifest.get("shards")
    shards = [sh for sh in (listed if isinstance(listed, list) else [])
              if isinstance(sh, dict) and "file" in sh and "split" in sh]
    stage("totals", lambda: _check_manifest_totals(manifest, report))
    index = stage("samples.jsonl", lambda: _check_index(loc, manifest, report), {})
    stage("folder listing", lambda: _check_listing(loc, manifest, report))
    if not check_shards:
        return findings, 0, 0, manifest
    seen: dict[str, str] = {}
    samples = 0
    shard_iter = shards
    if progress:
        from tqdm import tqdm

        shard_iter = tqdm(shards, desc=f"verify {name}", unit="shard", leave=False, disable=None)
    for shard in shard_iter:
        if SHARD_RE.match(str(shard["file"])) is None:
            continue  # already reported by the schema; never open a path the manifest made up
        samples += stage(f"shard {shard['file']}",
                         lambda shard=shard: _check_shard(loc, name, shard, manifest, index, seen, report), 0)
    for key, row in index.items():
        if row.get("status") == "written" and key not in seen:
            report(SAMPLES_INDEX, key, f"written to {row.get('shard')} per samples.jsonl, but in no shard")
    return findings, len(shards), samples, manifest
