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
import logging
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lcprep.build.options import BuildOptions
from lcprep.build.state import INPUTS, UNITS, WORK, BuildState, claim
from lcprep.config import BuildConfig
from lcprep.engine.local import Engine, Failure, UnitsFailed, make_engine
from lcprep.errors import ConfigError, DriveError, LcprepError, MissingInputError
from lcprep.format import manifest as mf
from lcprep.io import inputs as remote_inputs
from lcprep.io.lock import LOCK_NAMES, out_lock
from lcprep.io.store import LocalStore, Store, local_cache_for, open_store
from lcprep.io.urls import join
from lcprep.pipeline import plan as planner
from lcprep.pipeline.blobs import BlobReader, Entry
from lcprep.pipeline.pack import layout, pack, remove_markers
from lcprep.pipeline.units import UnitResult, UnitSpec, load_unit, make_units
from lcprep.prevention.model import Drive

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
    pushed: Any = None  # lcprep.datasets.share.TransferReport of a build staged locally, then pushed
    undistort: dict[str, dict[str, Any]] = field(default_factory=dict)  # drive -> decision

    def records(self) -> list[dict[str, Any]]:
        from lcprep.datasets.stats import dataset_record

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


# ------------------------------------------------------------------------------ inputs


@dataclass
class Source:
    drive: Drive
    root: str  # the SRC argument it was found under (input paths are recorded relative to it)
    undistort: Any = None  # lcprep.prevention.UndistortDecision of the drive's frames

    def record(self) -> dict[str, Any]:
        """The drive's entry in build.json's and the manifests' ``inputs``."""
        return mf.input_record(self.drive.files, self.root, facts=drive_facts(self.drive, self.undistort))


def drive_facts(drive: Drive, undistort: Any) -> dict[str, Any]:
    """What the reader decided about a drive's odd parts, recorded with its files."""
    return {
        "undistort": None if undistort is None else undistort.to_dict(),
        "ids": {"negative_rows": drive.negative_id_rows, "zero_rows": drive.zero_id_rows},
        "odd_event_rows": sum(1 for e in drive.events if e.odd),
        "partial_frame_bytes": drive.partial_frame_bytes,
    }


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
                # Decided once per drive, before any unit: every chunk then cuts the same pixels.
                decision = prevention.decide_undistort(drive, config.undistort)
            except LcprepError as exc:
                if failed is None:
                    raise
                failed.append((files, str(src), str(exc)))
                continue
            found.append(Source(drive, str(src), decision))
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
    return [s.record() for s in sources]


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
    options: BuildOptions | None = None,
    **overrides: Any,
) -> BuildReport:
    """Build every (scale, TTE) dataset of ``config`` from the drives under ``sources`` into ``out``.

    ``options`` says how (lcprep.build.options.BuildOptions); keyword ``overrides`` replace its fields
    (``build(src, out, cfg, workers=1)``). ``sources`` may be fsspec URLs
    (``s3://bucket/prevention``): see :mod:`lcprep.io.inputs`.
    ``keep_going``: a drive that fails for good (at opening, or in any of its units after the
    engine's retries) is dropped and reported in ``BuildReport.failed_inputs`` (and in every
    manifest and build.json as ``failed_inputs``); the datasets are written from the other drives.
    """
    opts = dataclasses.replace(options or BuildOptions(), **overrides)
    t0 = time.perf_counter()
    config.validate()
    store = open_store(out)
    out = store.root if isinstance(store, LocalStore) else store.location
    report = BuildReport(out=out, plan_text="", dry_run=opts.dry_run)
    # OUT is held from the first write there (the input cache, else the claim) to the end.
    lock = out_lock(store)
    try:
        return _locked_build(sources, store, out, config, opts, report, t0, lock)
    finally:
        lock.release()


def _locked_build(
    sources: Sequence[str | Path], store: Store, out: Path | str, config: BuildConfig, opts: BuildOptions,
    report: BuildReport, t0: float, lock: Any,
) -> BuildReport:
    engine = opts.engine
    fetches: dict[str, Any] = {}
    scratch = None
    if any(remote_inputs.is_remote(s) for s in sources):
        if opts.dry_run:  # a plan needs the videos' frame counts: a throw-away cache
            scratch = tempfile.TemporaryDirectory(prefix="lcprep-inputs-")
            cache = Path(scratch.name)
        elif store.remote:  # videos are decoded from local files: the cache stays on this machine
            lock.acquire()  # the cache is this OUT's too
            cache = local_cache_for(store.location) / INPUTS
        else:
            _check_out_target(out)
            lock.acquire()
            cache = out / WORK / INPUTS
        engine = engine or make_engine(opts.workers)
        try:
            sources, fetches = _materialise(sources, cache, engine, opts.progress, report)
        except BaseException:
            if scratch is not None:
                scratch.cleanup()
            raise
    try:
        report = _build(sources, store, config, dataclasses.replace(opts, engine=engine), report, t0, fetches, lock)
    finally:
        if scratch is not None:
            scratch.cleanup()
    if store.remote and not opts.dry_run:
        shutil.rmtree(local_cache_for(store.location), ignore_errors=True)  # the build is finished
    return report


@dataclass(frozen=True)
class _Attempt:
    """A unit run that reports a permanent failure as data (``--keep-going``), so the engine goes
    on with the other units. Worker deaths still reach the engine, which retries them."""

    fn: Callable[[UnitSpec], UnitResult]

    def __call__(self, spec: UnitSpec) -> UnitResult | Failure:
        try:
            return self.fn(spec)
        except LcprepError as exc:
            return Failure(spec.unit_id, str(exc))


def _build(
    sources: Sequence[str | Path], store: Store, config: BuildConfig, opts: BuildOptions, report: BuildReport,
    t0: float, fetches: Mapping[str, Any], lock: Any,
) -> BuildReport:
    load_failed: list[tuple[Any, str, str]] = []
    drives = load_drives(sources, config, load_failed if opts.keep_going else None)
    report.undistort = {s.drive.name: s.undistort.to_dict() for s in drives if s.undistort is not None}
    plans, summary = planner.plan_drives([s.drive for s in drives], config)
    report.plan_text = planner.format_plan(summary)
    report.warnings = drive_warnings(drives)
    if opts.dry_run:
        return report

    # Every drive found is an input, a dropped one too: a rerun compares the very same list.
    every = [(s.drive.files, s.record()) for s in drives] + [
        (files, mf.input_record(files, root)) for files, root, _ in load_failed]
    every.sort(key=lambda fr: (fr[0].record, fr[0].drive, fr[0].name))
    inputs = [rec for _, rec in every]
    failed_inputs = {files.name: error for files, _, error in load_failed}
    lock.acquire()  # a second build into this OUT is refused here, naming this one
    state, complete = claim(
        store, BuildState.of(config, inputs, opts.chunk_frames), resume=opts.resume, overwrite=opts.overwrite
    )
    if complete:
        report.already_complete = True
        report.failed_inputs = list(mf.read_build_json(store.location).get("failed_inputs", []))
        report.datasets = [DatasetReport(d, mf.read_manifest(store.child(d).location)) for d in state.datasets]
        report.seconds = time.perf_counter() - t0
        return report
    # A URL here: every worker uploads its unit blobs and markers to OUT/.work/units directly.
    units_dir = store.child(WORK, UNITS).location
    units: list[UnitSpec] = []
    for s in drives:
        windows = [w for tte in config.ttes for w in plans[s.drive.name][tte].windows]
        made = make_units(s.drive, windows, config, units_dir, state.chunk_frames,
                          undistort=bool(s.undistort is not None and s.undistort.apply))
        fetch = fetches.get(str(Path(s.drive.files.video).resolve())) if s.drive.files.video else None
        units += [dataclasses.replace(u, video_fetch=fetch) for u in made] if fetch else made
    report.units = len(units)
    log.debug("%d drive(s), %d work unit(s) of up to %d frames", len(drives), len(units), state.chunk_frames)

    results: list[UnitResult] = []
    todo: list[UnitSpec] = []
    for u in units:
        done = load_unit(units_dir, u.unit_id) if opts.resume else None
        if done is not None:
            results.append(done)
        else:
            todo.append(u)
    report.units_resumed = len(results)
    if opts.resume:
        log.debug("resume: %d unit(s) kept from an earlier run, %d to run", len(results), len(units) - len(results))
    spans = {u.unit_id: u.stop - u.start for u in units}
    drive_of = {u.unit_id: u.drive.name for u in units}
    # One bar over every unit of every drive (frames, so the ETA weighs long units right); units
    # kept from an earlier run count as done from the start.
    bar = _bar(opts.progress, sum(spans.values()), f"build ({len(drives)} drive(s), {len(units)} unit(s))", "frame")
    if bar is not None:
        bar.update(sum(spans[r.unit_id] for r in results))
    engine = opts.engine or make_engine(opts.workers if todo else 1)
    unit_failures: list[Failure] = []
    try:
        for r in engine.map(_Attempt(opts.run) if opts.keep_going else opts.run, todo):
            if isinstance(r, Failure):
                unit_failures.append(r)
                log.warning("unit %s failed: %s", r.unit, r.error)
                continue
            results.append(r)
            log.debug("unit %s done: %d frames decoded, %d samples", r.unit_id, r.frames, len(r.entries))
            if bar is not None:
                bar.update(spans[r.unit_id])
    except UnitsFailed as exc:  # units whose worker died for good (any engine)
        if not opts.keep_going:
            raise
        unit_failures += exc.failures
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

    entries: dict[str, list[Entry]] = {d: [] for d in state.datasets}
    failed: dict[str, list[dict[str, Any]]] = {d: [] for d in state.datasets}
    for r in sorted(results, key=lambda r: r.unit_id):
        for e in r.entries:
            entries[e.dataset].append(e)
        for ds, sk in r.failed:
            failed[ds].append(mf.skipped_row(sk))
    kept_plans = {name: p for name, p in plans.items() if name not in failed_inputs}

    reader = BlobReader(units_dir)
    packing = _bar(opts.progress, sum(len(v) for v in entries.values()), f"pack ({len(entries)} dataset(s))", "sample")
    try:
        for scale in config.scales:
            for tte in config.ttes:
                name = mf.dataset_name(scale, tte)
                report.datasets.append(
                    finish_dataset(store, name, scale, tte, config, kept_plans, entries[name], failed[name], inputs,
                                    reader, opts.resume, failed_inputs=report.failed_inputs,
                                    progress=packing.update if packing is not None else None,
                                    before_publish=lock.check)
                )
    finally:
        reader.close()
        if packing is not None:
            packing.close()
    # build.json after every manifest: it marks the build finished. Never under a lost lease.
    lock.check()
    mf.write_build_json(store, config, inputs, state.datasets, failed_inputs=report.failed_inputs,
                        manifests={d.name: d.manifest_bytes for d in report.datasets})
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
    before_publish: Callable[[], None] | None = None,
) -> DatasetReport:
    """Pack one dataset into ``out/name`` (a folder or a URL): shards, then samples.jsonl, then
    manifest.json last, each committed (renamed or uploaded whole) before the next.
    ``progress(n)`` is called with the samples of each shard packed (or kept);
    ``before_publish()`` right before the manifest is written (the OUT lock's check: a build
    that lost its lease raises there and publishes nothing)."""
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
    if before_publish is not None:
        before_publish()
    mf.write_manifest(
        folder, config=config, scale=scale, tte=tte, inputs=inputs, shards=infos, rows=rows, failed_inputs=failed_inputs
    )
    remove_markers(folder)
    folder.sync()
    data = folder.read_bytes(mf.MANIFEST) or b""
    return DatasetReport(name, mf.parse_manifest(data, join(folder.location, mf.MANIFEST)).raw, kept, data)


def format_summary(report: BuildReport) -> str:
    """The table printed at the end of a build: samples per split and class, skips, time."""
    from lcprep.datasets.stats import format_table

    head = f"built {len(report.datasets)} dataset(s) in {report.out}"
    if report.already_complete:
        head = f"{report.out} already holds this build; nothing to do"
    lines = [head, format_table(report.records())]
    lines += [f"warning: {w}" for w in report.dataset_warnings()]
    from lcprep.prevention.undistort import format_decision

    lines += [f"undistort {name}: {format_decision(d)}" for name, d in sorted(report.undistort.items())]
    lines.append(
        f"units: {report.units} ({report.units_resumed} kept from an earlier run); "
        f"frames decoded: {report.frames_decoded}; crops: {report.crops}; flow fields: {report.flows}; "
        f"time: {report.seconds:.1f} s"
    )
    return "\n".join(lines)

