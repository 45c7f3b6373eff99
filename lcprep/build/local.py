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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lcprep.build.options import BuildOptions
from lcprep.build.state import INPUTS, UNITS, BuildState, claim
from lcprep.config import BuildConfig
from lcprep.engine.local import Engine, Failure, UnitsFailed, make_engine
from lcprep.errors import ConfigError, LcprepError
from lcprep.format.names import BUILD_JSON, WORK
from lcprep.format.records import input_record
from lcprep.format.store import load_manifest, read_build_json, write_build_json
from lcprep.io import inputs as remote_inputs
from lcprep.io.lock import LOCK_NAMES, out_lock
from lcprep.io.store import LocalStore, Store, local_cache_for, open_store
from lcprep.pipeline import plan as planner
from lcprep.pipeline.blobs import BlobReader
from lcprep.pipeline.units import UnitResult, UnitSpec, load_unit, make_units

from .finish import finish_datasets, gather
from .report import BuildReport, DatasetReport, format_plan
from .sources import drive_warnings, load_drives

log = logging.getLogger(__name__)


def _check_out_target(out: Path) -> None:
    """Refuse a non-empty OUT folder that holds no build before the input cache is written into it."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out} is not a folder; choose a new or empty --out folder")
    if (
        out.exists()
        and any(p.name not in LOCK_NAMES for p in out.iterdir())
        and not (out / BUILD_JSON).exists()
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
    report.plan_text = format_plan(summary)
    report.warnings = drive_warnings(drives)
    if opts.dry_run:
        return report

    # Every drive found is an input, a dropped one too: a rerun compares the very same list.
    every = [(s.drive.files, s.record()) for s in drives] + [
        (files, input_record(files, root)) for files, root, _ in load_failed]
    every.sort(key=lambda fr: (fr[0].record, fr[0].drive, fr[0].name))
    inputs = [rec for _, rec in every]
    failed_inputs = {files.name: error for files, _, error in load_failed}
    lock.acquire()  # a second build into this OUT is refused here, naming this one
    state, complete = claim(
        store, BuildState.of(config, inputs, opts.chunk_frames), resume=opts.resume, overwrite=opts.overwrite
    )
    if complete:
        report.already_complete = True
        report.failed_inputs = list(read_build_json(store.location).get("failed_inputs", []))
        report.datasets = [DatasetReport(d, load_manifest(store.child(d).location, schema=True))
                           for d in state.datasets]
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
    for r in results:  # resumed units too: their markers keep the count of the run that decoded them
        if int(r.stats.get("decoder_errors", 0)):
            report.decoder_errors[r.drive] = report.decoder_errors.get(r.drive, 0) + int(r.stats["decoder_errors"])
    for r in results:
        if not r.resumed:
            report.frames_decoded += r.frames
            report.flows += int(r.stats.get("flows", 0))
            report.crops += int(r.stats.get("crops", 0))

    entries, failed = gather(results, state.datasets)
    kept_plans = {name: p for name, p in plans.items() if name not in failed_inputs}

    reader = BlobReader(units_dir)
    packing = _bar(opts.progress, sum(len(v) for v in entries.values()), f"pack ({len(entries)} dataset(s))", "sample")
    try:
        report.datasets += finish_datasets(store, config, lambda tte: kept_plans, entries, failed, inputs, reader,
                                           opts.resume, failed_inputs=report.failed_inputs,
                                           progress=packing.update if packing is not None else None,
                                           before_publish=lock.check)
    finally:
        reader.close()
        if packing is not None:
            packing.close()
    # build.json after every manifest: it marks the build finished. Never under a lost lease.
    lock.check()
    write_build_json(store, config, inputs, state.datasets, failed_inputs=report.failed_inputs,
                        manifests={d.name: d.manifest.data for d in report.datasets})
    store.remove_tree(WORK)
    store.sync()
    report.seconds = time.perf_counter() - t0
    return report


