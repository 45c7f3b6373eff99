"""``lcprep build`` as a library: config -> plan -> units -> extract -> pack -> manifests.

Order of events, and what a crash at any point leaves behind:

1. Every drive is found, parsed and planned. Bad input fails here, before OUT is touched.
2. ``OUT/.work/state.json`` records config, inputs and chunking (what ``--resume`` must match).
3. Units run on the engine; each writes its blob, then its commit marker, under ``OUT/.work/units``.
   A resumed build loads finished units' markers and runs only the rest.
4. Per dataset, shards are written atomically (kept on resume when their marker and sha256 match),
   then samples.jsonl, then manifest.json, last.
5. ``OUT/build.json`` is written after every manifest; it marks the build finished. ``.work`` goes.

Nothing appears under a final name before it is complete, and the final bytes depend only on the
inputs and the config: not on ``--workers``, chunking, or whether the build was resumed.

OUT may be a URL (``s3://bucket/prefix``): everything above happens there directly, through
:mod:`lcprep.io.store` (each object is written to a local temp file, then uploaded whole; markers
after what they vouch for). Workers upload their units to ``OUT/.work/units``, the packer reads
them back with ranged requests and uploads each shard; ``--resume`` asks the URL what is committed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lcprep.config import BuildConfig
from lcprep.engine import Engine, make_engine
from lcprep.errors import ConfigError, DriveError, LcprepError, MissingInputError
from lcprep.format import manifest as mf
from lcprep.format.sample import FLOW_CODECS, RGB_CODECS
from lcprep.io.lock import LOCK_NAMES, out_lock
from lcprep.io.store import LocalStore, Store, local_cache_for, open_store, remove_temp_files
from lcprep.pipeline.blobs import BlobReader, Entry
from lcprep.pipeline.flow import default_params
from lcprep.pipeline.pack import layout, pack, remove_markers
from lcprep.pipeline.units import (
    DEFAULT_CHUNK_FRAMES,
    UnitResult,
    UnitSpec,
    load_unit,
    make_units,
    run_unit,
)
from lcprep.prevention.model import Drive

WORK = ".work"
STATE = "state.json"
INPUTS = "inputs"  # OUT/.work/inputs: local cache of drives read from a URL

log = logging.getLogger(__name__)


@dataclass
class DatasetReport:
    name: str
    manifest: dict[str, Any]
    shards_kept: int = 0
    manifest_bytes: bytes = b""  # exactly as written: build.json pins their sha256


@dataclass
class BuildReport:
    out: Path | str  # a folder, or the URL the build was written to
    plan_text: str
    dry_run: bool = False
    already_complete: bool = False
    failed_inputs: list[dict[str, str]] = field(default_factory=list)  # drives dropped (--keep-going)
    warnings: list[str] = field(default_factory=list)  # drives' warning-level problems, one line each
    videos_fetched: int = 0  # remote SRC: videos copied into the input cache by this run
    units: int = 0
    units_resumed: int = 0
    frames_decoded: int = 0
    flows: int = 0
    crops: int = 0
    seconds: float = 0.0
    datasets: list[DatasetReport] = field(default_factory=list)

    def records(self) -> list[dict[str, Any]]:
        from lcprep.stats import dataset_record

        return [dataset_record(d.manifest) for d in self.datasets]

    def empty_datasets(self) -> list[str]:
        """Datasets with no sample at all (the CLI exits non-zero unless --allow-empty)."""
        return [d.name for d in self.datasets if not d.manifest.get("total_samples")]

    def dataset_warnings(self) -> list[str]:
        """What a user should not miss: an empty dataset, a split with no samples or with no
        lane change (a model trained or scored there learns or says nothing about LLC/RLC)."""
        out = []
        for rec in self.records():
            name = rec["dataset"]
            if not rec["total_samples"]:
                out.append(f"{name}: no samples written (every window skipped or none planned; see skip columns)")
                continue
            for split in mf.SPLITS:
                info = rec["splits"].get(split, {})
                classes = info.get("classes", {})
                if not info.get("samples"):
                    out.append(f"{name}: the {split} split has no samples")
                elif not (classes.get("LLC", 0) + classes.get("RLC", 0)):
                    out.append(f"{name}: the {split} split has no lane changes (NLC only)")
        return out


# ------------------------------------------------------------------------------ checks


def check_build_config(config: BuildConfig) -> None:
    """What the extractor and packer need of a config (the planner checks its own part)."""
    problems = []
    if not config.scales or any(s not in (1, 2, 3, 4) for s in config.scales):
        problems.append(f"--roi: scales must be among x1, x2, x3, x4, got {list(config.scales)}")
    if len(set(config.scales)) != len(config.scales):
        problems.append(f"--roi: scales repeat: {list(config.scales)}")
    if config.size < 8:
        problems.append(f"--size must be >= 8, got {config.size}")
    if config.rgb_codec not in RGB_CODECS:
        problems.append(f"--rgb-codec must be one of {', '.join(RGB_CODECS)}, got {config.rgb_codec!r}")
    if config.flow_codec not in FLOW_CODECS:
        problems.append(f"--flow-codec must be one of {', '.join(FLOW_CODECS)}, got {config.flow_codec!r}")
    if not 1 <= config.jpeg_quality <= 100:
        problems.append(f"--jpeg-quality must be within 1..100, got {config.jpeg_quality}")
    if not config.flow.bound > 0:
        problems.append(f"--flow-bound must be > 0, got {config.flow.bound}")
    if config.shard_max_samples < 1 or config.shard_max_bytes < 1 or config.min_shards < 1:
        problems.append("--shard-max-samples, --shard-max-bytes and --min-shards must be >= 1")
    try:
        known = default_params(config.flow.algorithm)
    except ConfigError as exc:
        problems.append(str(exc))
    else:
        extra = sorted(set(config.flow.params) - set(known))
        if extra:
            problems.append(f"--flow-param: {', '.join(extra)} not a parameter of {config.flow.algorithm}")
    if problems:
        raise ConfigError("; ".join(problems))


def config_difference(old: Mapping[str, Any], new: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Human lines ``horizon: 40 (in OUT) != 20 (now)`` for every differing leaf."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        name = f"{prefix}{k}"
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_difference(a, b, name + ".")
        elif a != b:
            out.append(f"{name}: {json.dumps(a)} (in OUT) != {json.dumps(b)} (now)")
    return out


# ------------------------------------------------------------------------------ inputs


@dataclass
class Source:
    drive: Drive
    root: str  # the SRC argument it was found under (input paths are recorded relative to it)


def load_drives(
    sources: Sequence[str | Path], config: BuildConfig, failed: list[tuple[Any, str, str]] | None = None
) -> list[Source]:
    """Find and parse every drive under the SRC arguments (strict: errors name file and line).

    With ``failed`` (a list, ``--keep-going``), a drive that cannot be opened (corrupt video, bad
    label file) is appended to it as ``(DriveFiles, root, error)`` instead of stopping the build.

    A drive with a problem that ``lcprep info`` calls an error (events on unknown tracks, event
    frames out of order, a video too small to be one) is refused like a malformed file
    (:func:`check_drive`): its windows would be silently wrong or missing. Warnings go into the
    build's report (``drive_warnings``), which the CLI prints.
    """
    from lcprep import prevention

    if not sources:
        raise MissingInputError("no SRC given: name at least one drive, record or root folder")
    found: list[Source] = []
    for src in sources:
        for files in prevention.find_drives(src):
            try:
                drive = prevention.open_drive(files, frame_offset=config.frame_offset)
                check_drive(drive)
            except LcprepError as exc:
                if failed is None:
                    raise
                failed.append((files, str(src), str(exc)))
                continue
            found.append(Source(drive, str(src)))
    found.sort(key=lambda s: (s.drive.files.record, s.drive.files.drive, s.drive.name))
    return found


def check_drive(drive: Drive) -> None:
    """DriveError (one line) when the drive has error-level problems, as ``lcprep info`` shows them."""
    errors = [p for p in drive.problems if p.level == "error"]
    if errors:
        listed = "; ".join(f"{p.code}: {p.message}" for p in errors)
        raise DriveError(
            f"{drive.files.drive_dir}: {listed} (lcprep info lists the drive's problems; fix the drive's files, "
            "or pass --keep-going to build without this drive)"
        )


def drive_warnings(sources: Sequence[Source]) -> list[str]:
    """One line per warning-level problem of each drive (``lcprep info`` has the details)."""
    return [f"{s.drive.name}: {p.code}: {p.message}" for s in sources for p in s.drive.problems if p.level == "warning"]


def input_records(sources: Sequence[Source]) -> list[dict[str, Any]]:
    return [mf.input_record(s.drive.files, s.root) for s in sources]


def _check_out_target(out: Path) -> None:
    """Refuse a non-empty OUT folder that holds no build before the input cache is written into it."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is not a folder; choose a new or empty --out folder")
    if (
        out.exists()
        and any(p.name not in LOCK_NAMES for p in out.iterdir())
        and not (out / mf.BUILD_JSON).exists()
        and not (out / WORK).is_dir()
    ):
        raise ConfigError(f"{out} is not empty and holds no lcprep build; choose a new or empty --out folder")


def _materialise(
    sources: Sequence[str | Path], cache: Path, engine: Engine, progress: bool, report: BuildReport
) -> tuple[list[str], dict[str, Any]]:
    """Mirror remote SRCs into ``cache`` (small files by the driver, videos by the engine's
    workers). Returns the SRC list with each URL replaced by its local mirror, and cached video
    path -> RemoteFile, so that a unit re-checks (if need be refetches) its video on the worker
    that decodes it: a stat where the cache is shared with the driver."""
    from lcprep.io import inputs as remote_inputs

    local: list[str] = []
    remote: list[remote_inputs.RemoteSource] = []
    for src in sources:
        if remote_inputs.is_remote(src):
            rs = remote_inputs.discover(str(src), cache)
            remote.append(rs)
            local.append(rs.root)
        else:
            local.append(str(src))
    remote_inputs.fetch_small(remote)
    videos = [v for rs in remote for v in rs.videos]
    bar = None
    if progress and videos:
        from tqdm import tqdm

        bar = tqdm(total=len(videos), desc="fetch videos", unit="video", file=sys.stderr, leave=False, disable=None)
    try:
        for _url, fetched in engine.map(remote_inputs.fetch_video, videos):
            report.videos_fetched += int(fetched)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return local, {str(Path(v.local).resolve()): v for v in videos}


# ------------------------------------------------------------------------------ OUT state


def _datasets(config: BuildConfig) -> list[str]:
    return [mf.dataset_name(s, t) for s in config.scales for t in config.ttes]


def _clear(store: Store, datasets: Iterable[str]) -> None:
    for d in datasets:
        store.remove_tree(d, prune_parent=True)
    store.remove(mf.BUILD_JSON)
    _clear_work(store.child(WORK))


def _clear_work(work: Store) -> None:
    # The input cache of a remote SRC survives: it holds the same objects whatever the config.
    for name in work.names():
        if name != INPUTS:
            work.remove_tree(name)


def _holds_other_than_work(store: Store) -> bool:
    return any(
        n != WORK or set(store.child(WORK).names()) - {INPUTS} for n in store.names() if n not in LOCK_NAMES
    )


def prepare_out(
    out: str | Path, config: BuildConfig, inputs: list[dict[str, Any]], chunk_frames: int, resume: bool,
    overwrite: bool,
) -> tuple[dict[str, Any], bool]:
    """Check OUT (a folder or a URL) against this build; returns (state, finished-and-identical)."""
    store = open_store(out)
    state = {
        "config": mf.plain(config.to_dict()),
        "config_fingerprint": config.fingerprint(),
        "inputs": mf.plain(inputs),
        "chunk_frames": chunk_frames,
        "datasets": _datasets(config),
    }
    state_name = f"{WORK}/{STATE}"
    finished = store.size(mf.BUILD_JSON) is not None
    old_state = None if finished else store.read_bytes(state_name)
    if finished:
        done = mf.read_build_json(store.location)
        same = done.get("config_fingerprint") == state["config_fingerprint"] and done.get("inputs") == state["inputs"]
        if same and not overwrite:
            # The same build again (with or without --resume) is a no-op, as rerunning a finished
            # job should be; --overwrite forces the work. A build killed between build.json and
            # its clean-up leaves .work behind: remove it.
            store.remove_tree(WORK)
            return state, True
        if not same and not overwrite:
            diff = config_difference(done.get("config", {}), state["config"])
            if done.get("inputs") != state["inputs"]:
                diff.append("inputs differ (drives or file contents)")
            raise ConfigError(
                f"{out} holds a finished build with a different config ({'; '.join(diff[:4])}); "
                "pass --overwrite to replace it"
            )
        _clear(store, done.get("datasets", []))
    elif old_state is not None:
        old = json.loads(old_state)
        same = old.get("config_fingerprint") == state["config_fingerprint"]
        if resume:
            if not same:
                diff = config_difference(old.get("config", {}), state["config"])
                raise ConfigError(f"--resume: the unfinished build in {out} has a different config: {'; '.join(diff)}")
            if old.get("inputs") != state["inputs"]:
                raise ConfigError(f"--resume: the inputs changed since the unfinished build in {out} started")
            state["chunk_frames"] = int(old.get("chunk_frames", chunk_frames))
            if not store.remote:  # an object store holds no temp objects: uploads are whole or absent
                remove_temp_files(out)
            return state, False
        if not same and not overwrite:
            diff = config_difference(old.get("config", {}), state["config"])
            raise ConfigError(
                f"{out} holds an unfinished build with a different config ({'; '.join(diff[:4])}); "
                "pass --resume with the same options, or --overwrite"
            )
        _clear(store, old.get("datasets", []))
    elif _holds_other_than_work(store):
        raise ConfigError(f"{out} is not empty and holds no lcprep build; choose a new or empty --out folder")
    store.makedirs(f"{WORK}/units")
    store.write_bytes(state_name, mf.json_bytes(state))
    store.sync(WORK)
    store.sync()
    return state, False


# ------------------------------------------------------------------------------ build


def _bar(enabled: bool, total: int, desc: str, unit: str):
    """A tqdm bar on stderr, or None. tqdm's disable=None turns it off when stderr is not a
    terminal (a log file, CI), so only people watching see bars."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True, disable=None)


def build(
    sources: Sequence[str | Path],
    out: str | Path,
    config: BuildConfig,
    *,
    workers: int | None = None,
    resume: bool = False,
    overwrite: bool = False,
    dry_run: bool = False,
    chunk_frames: int = DEFAULT_CHUNK_FRAMES,
    progress: bool = False,
    engine: Engine | None = None,
    run: Callable[[UnitSpec], UnitResult] = run_unit,
    keep_going: bool = False,
) -> BuildReport:
    """Build every (scale, TTE) dataset of ``config`` from the drives under ``sources`` into ``out``.

    ``sources`` may be fsspec URLs (``s3://bucket/prevention``): see :mod:`lcprep.io.inputs`.
    ``keep_going``: a drive that fails for good (at opening, or in any of its units after the
    engine's retries) is dropped and reported in ``BuildReport.failed_inputs`` (and in every
    manifest and build.json as ``failed_inputs``); the datasets are written from the other drives.
    """
    t0 = time.perf_counter()
    check_build_config(config)
    from lcprep.pipeline import plan as planner

    planner.check_config(config)
    store = open_store(out)
    out = store.root if isinstance(store, LocalStore) else store.location
    report = BuildReport(out=out, plan_text="", dry_run=dry_run)
    fetches: dict[str, Any] = {}
    scratch = None
    # OUT is held from the first write there (the input cache, else prepare_out) to the end.
    lock = out_lock(store)
    try:
        return _locked_build(sources, store, out, config, report, t0, workers, resume, overwrite, dry_run,
                             chunk_frames, progress, engine, run, keep_going, fetches, scratch, lock)
    finally:
        lock.release()


def _locked_build(sources, store, out, config, report, t0, workers, resume, overwrite, dry_run, chunk_frames,
                  progress, engine, run, keep_going, fetches, scratch, lock) -> BuildReport:
    from lcprep.io import inputs as remote_inputs

    if any(remote_inputs.is_remote(s) for s in sources):
        if dry_run:  # a plan needs the videos' frame counts: a throw-away cache
            scratch = tempfile.TemporaryDirectory(prefix="lcprep-inputs-")
            cache = Path(scratch.name)
        elif store.remote:  # videos are decoded from local files: the cache stays on this machine
            lock.acquire()  # the cache is this OUT's too
            cache = local_cache_for(store.location) / INPUTS
        else:
            _check_out_target(out)
            lock.acquire()
            cache = out / WORK / INPUTS
        engine = engine or make_engine(workers)
        try:
            sources, fetches = _materialise(sources, cache, engine, progress, report)
        except BaseException:
            if scratch is not None:
                scratch.cleanup()
            raise
    try:
        report = _build(sources, store, config, report, t0, workers, resume, overwrite, dry_run,
                        chunk_frames, progress, engine, run, keep_going, fetches, lock)
    finally:
        if scratch is not None:
            scratch.cleanup()
    if store.remote and not dry_run:
        shutil.rmtree(local_cache_for(store.location), ignore_errors=True)  # the build is finished
    return report


@dataclass(frozen=True)
class _Attempt:
    """A unit run that reports a permanent failure as data (``--keep-going``), so the engine goes
    on with the other units. Worker deaths still reach the engine, which retries them."""

    fn: Callable[[UnitSpec], UnitResult]

    def __call__(self, spec: UnitSpec) -> UnitResult | tuple[str, str, str]:
        try:
            return self.fn(spec)
        except LcprepError as exc:
            return ("failed", spec.unit_id, str(exc))


def _build(sources, store, config, report, t0, workers, resume, overwrite, dry_run, chunk_frames,
           progress, engine, run, keep_going, fetches, lock) -> BuildReport:
    from lcprep.pipeline import plan as planner

    load_failed: list[tuple[Any, str, str]] = []
    drives = load_drives(sources, config, load_failed if keep_going else None)
    plans, summary = planner.plan_drives([s.drive for s in drives], config)
    report.plan_text = planner.format_plan(summary)
    report.warnings = drive_warnings(drives)
    if dry_run:
        return report

    # Every drive found is an input, a dropped one too: a rerun compares the very same list.
    every = [(s.drive.files, s.root) for s in drives] + [(files, root) for files, root, _ in load_failed]
    every.sort(key=lambda fr: (fr[0].record, fr[0].drive, fr[0].name))
    inputs = [mf.input_record(files, root) for files, root in every]
    failed_inputs = {files.name: error for files, _, error in load_failed}
    lock.acquire()  # a second build into this OUT is refused here, naming this one
    state, complete = prepare_out(store.location, config, inputs, chunk_frames, resume, overwrite)
    if complete:
        report.already_complete = True
        report.failed_inputs = list(mf.read_build_json(store.location).get("failed_inputs", []))
        report.datasets = [DatasetReport(d, mf.read_manifest(store.child(d).location)) for d in state["datasets"]]
        report.seconds = time.perf_counter() - t0
        return report
    # A URL here: every worker uploads its unit blobs and markers to OUT/.work/units directly.
    units_dir = store.child(WORK, "units").location
    units: list[UnitSpec] = []
    for s in drives:
        windows = [w for tte in config.ttes for w in plans[s.drive.name][tte].windows]
        made = make_units(s.drive, windows, config, units_dir, int(state["chunk_frames"]))
        fetch = fetches.get(str(Path(s.drive.files.video).resolve())) if s.drive.files.video else None
        units += [dataclasses.replace(u, video_fetch=fetch) for u in made] if fetch else made
    report.units = len(units)
    log.debug("%d drive(s), %d work unit(s) of up to %d frames", len(drives), len(units), int(state["chunk_frames"]))

    results: list[UnitResult] = []
    todo: list[UnitSpec] = []
    for u in units:
        done = load_unit(units_dir, u.unit_id) if resume else None
        if done is not None:
            results.append(done)
        else:
            todo.append(u)
    report.units_resumed = len(results)
    if resume:
        log.debug("resume: %d unit(s) kept from an earlier run, %d to run", len(results), len(units) - len(results))
    spans = {u.unit_id: u.stop - u.start for u in units}
    drive_of = {u.unit_id: u.drive.name for u in units}
    # One bar over every unit of every drive (frames, so the ETA weighs long units right); units
    # kept from an earlier run count as done from the start.
    bar = _bar(progress, sum(spans.values()), f"build ({len(drives)} drive(s), {len(units)} unit(s))", "frame")
    if bar is not None:
        bar.update(sum(spans[r.unit_id] for r in results))
    engine = engine or make_engine(workers if todo else 1)
    unit_failures: list[tuple[str, str]] = []
    try:
        for r in engine.map(_Attempt(run) if keep_going else run, todo):
            if isinstance(r, tuple):
                unit_failures.append((r[1], r[2]))
                log.warning("unit %s failed: %s", r[1], r[2])
                continue
            results.append(r)
            log.debug("unit %s done: %d frames decoded, %d samples", r.unit_id, r.frames, len(r.entries))
            if bar is not None:
                bar.update(spans[r.unit_id])
    except LcprepError as exc:
        failures = getattr(exc, "failures", None)  # the Ray engine's UnitsFailed: dead workers
        if not keep_going or failures is None:
            raise
        unit_failures += list(failures)
    finally:
        if bar is not None:
            bar.close()
    for unit_id, error in sorted(unit_failures):
        failed_inputs.setdefault(drive_of.get(unit_id, unit_id), f"unit {unit_id}: {error}")
    report.failed_inputs = [{"drive": d, "error": e} for d, e in sorted(failed_inputs.items())]
    results = [r for r in results if r.drive not in failed_inputs]
    for r in results:
        if not r.resumed:
            report.frames_decoded += r.frames
            report.flows += int(r.stats.get("flows", 0))
            report.crops += int(r.stats.get("crops", 0))

    entries: dict[str, list[Entry]] = {d: [] for d in state["datasets"]}
    failed: dict[str, list[dict[str, Any]]] = {d: [] for d in state["datasets"]}
    for r in sorted(results, key=lambda r: r.unit_id):
        for e in r.entries:
            entries[e.dataset].append(e)
        for ds, sk in r.failed:
            failed[ds].append(mf.skipped_row(sk))
    kept_plans = {name: p for name, p in plans.items() if name not in failed_inputs}

    reader = BlobReader(units_dir)
    packing = _bar(progress, sum(len(v) for v in entries.values()), f"pack ({len(entries)} dataset(s))", "sample")
    try:
        for scale in config.scales:
            for tte in config.ttes:
                name = mf.dataset_name(scale, tte)
                report.datasets.append(
                    finish_dataset(store, name, scale, tte, config, kept_plans, entries[name], failed[name], inputs,
                                    reader, resume, failed_inputs=report.failed_inputs,
                                    progress=packing.update if packing is not None else None)
                )
    finally:
        reader.close()
        if packing is not None:
            packing.close()
    # build.json after every manifest: it marks the build finished.
    record = mf.build_record(config, inputs, state["datasets"], failed_inputs=report.failed_inputs,
                             manifests={d.name: d.manifest_bytes for d in report.datasets})
    store.write_bytes(mf.BUILD_JSON, mf.json_bytes(record))
    store.remove_tree(WORK)
    store.sync()
    report.seconds = time.perf_counter() - t0
    return report


def finish_dataset(
    out: str | Path | Store,
    name: str,
    scale: int,
    tte: int,
    config: BuildConfig,
    plans: Mapping[str, Any],
    entries: list[Entry],
    failed: list[dict[str, Any]],
    inputs: list[dict[str, Any]],
    reader: BlobReader,
    resume: bool,
    failed_inputs: Sequence[Mapping[str, str]] = (),
    progress: Callable[[int], None] | None = None,
) -> DatasetReport:
    """Pack one dataset into ``out/name`` (a folder or a URL): shards, then samples.jsonl, then
    manifest.json last, each committed (renamed or uploaded whole) before the next.
    ``progress(n)`` is called with the samples of each shard packed (or kept)."""
    folder = open_store(out).child(*name.split("/"))
    folder.makedirs()
    shard_plans = layout(entries, config.seed, config.shard_max_samples, config.shard_max_bytes, config.min_shards)
    wanted = {p.file for p in shard_plans}
    for file in folder.names():
        if file.endswith(".tar") and file not in wanted:  # left by an attempt that was planned differently
            folder.remove(file)
    infos, kept = pack(folder, shard_plans, reader, resume=resume, progress=progress)
    rows: list[dict[str, Any]] = []
    for p in shard_plans:
        rows += [mf.written_row(e.key, e.split, e.label, p.file) for e in p.entries]
    rows += failed
    for dp in plans.values():
        rows += [mf.skipped_row(s) for s in dp[tte].skipped]
    index_bytes = mf.samples_index_bytes(rows)
    folder.write_bytes(mf.SAMPLES_INDEX, index_bytes)
    index = {"file": mf.SAMPLES_INDEX, "bytes": len(index_bytes), "sha256": hashlib.sha256(index_bytes).hexdigest()}
    manifest = mf.build_manifest(
        config=config, scale=scale, tte=tte, inputs=inputs, shards=infos, rows=rows, samples_index=index,
        failed_inputs=failed_inputs,
    )
    manifest_bytes = mf.json_bytes(manifest)
    folder.write_bytes(mf.MANIFEST, manifest_bytes)
    remove_markers(folder)
    folder.sync()
    return DatasetReport(name, mf.read_manifest(folder.location), kept, manifest_bytes)


def format_summary(report: BuildReport) -> str:
    """The table printed at the end of a build: samples per split and class, skips, time."""
    from lcprep.stats import format_table

    head = f"built {len(report.datasets)} dataset(s) in {report.out}"
    if report.already_complete:
        head = f"{report.out} already holds this build; nothing to do"
    lines = [head, format_table(report.records())]
    lines += [f"warning: {w}" for w in report.dataset_warnings()]
    lines.append(
        f"units: {report.units} ({report.units_resumed} kept from an earlier run); "
        f"frames decoded: {report.frames_decoded}; crops: {report.crops}; flow fields: {report.flows}; "
        f"time: {report.seconds:.1f} s"
    )
    return "\n".join(lines)

