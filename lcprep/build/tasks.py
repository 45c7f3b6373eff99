"""A build split statically over K tasks (Slurm arrays, k8s jobs, several machines), then merged.

``lcprep build SRC --out OUT --num-tasks K --task-index i`` plans every drive (cheap: no pixels),
cuts the same work units a local build would, and runs only units ``i, i+K, i+2K, ...`` of them,
writing their blobs and commit markers under ``OUT/.work/units``. OUT must be one folder that every
task reaches (a shared filesystem). A task that is rerun skips the units it already committed. When
its units are done, the task writes its part marker ``OUT/.work/parts/part-{i}-of-{K}.json``.

``lcprep merge OUT`` checks that all K part markers are there and agree, loads every unit's commit
marker, and packs the datasets with the very packer a local build uses: the shards, samples.jsonl,
manifests and build.json are byte-identical to a one-machine build of the same inputs and config.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from lcprep.build.options import BuildOptions
from lcprep.build.state import UNITS, BuildState, claim
from lcprep.config import BuildConfig
from lcprep.engine.local import make_engine
from lcprep.errors import ConfigError, FormatError, IntegrityError, MissingInputError
from lcprep.format.names import BUILD_JSON, STATE, WORK
from lcprep.format.store import load_manifest, read_build_json, write_build_json
from lcprep.io.atomic import sync_dir
from lcprep.io.jsonio import atomic_write_json
from lcprep.io.lock import FolderLock
from lcprep.pipeline import plan as planner
from lcprep.pipeline.blobs import BlobReader
from lcprep.pipeline.units import UnitResult, UnitSpec, load_unit, make_units
from lcprep.pipeline.windows import Skipped

from .finish import finish_datasets, gather
from .report import BuildReport, DatasetReport
from .sources import input_records, load_drives

PARTS = "parts"
PART_FORMAT = "lcprep-build-part"


@dataclass
class TaskReport:
    out: Path
    task_index: int
    num_tasks: int
    units: int  # units of this task
    units_resumed: int  # already committed by an earlier run of this task
    already_complete: bool = False
    seconds: float = 0.0


def part_path(out: str | Path, task_index: int, num_tasks: int) -> Path:
    return Path(out) / WORK / PARTS / f"part-{task_index:05d}-of-{num_tasks:05d}.json"


def task_units(units: Sequence[UnitSpec], num_tasks: int, task_index: int) -> list[UnitSpec]:
    """This task's share: every K-th unit in unit-id order, so long drives spread over tasks."""
    return sorted(units, key=lambda u: u.unit_id)[task_index::num_tasks]


def check_task(num_tasks: int, task_index: int) -> None:
    if num_tasks < 1:
        raise ConfigError(f"--num-tasks must be >= 1, got {num_tasks}")
    if not 0 <= task_index < num_tasks:
        raise ConfigError(f"--task-index must be within 0..{num_tasks - 1} for --num-tasks {num_tasks}, "
                          f"got {task_index}")


def run_task(
    sources: Sequence[str | Path],
    out: str | Path,
    config: BuildConfig,
    options: BuildOptions | None = None,
    **overrides: Any,
) -> TaskReport:
    """Run task ``options.task_index`` of ``options.num_tasks`` of the build of ``sources`` into
    ``out``; keyword ``overrides`` replace fields of ``options`` (lcprep.build.options.BuildOptions)."""
    opts = replace(options or BuildOptions(), **overrides)
    num_tasks, task_index = opts.num_tasks, opts.task_index
    if num_tasks is None or task_index is None:
        raise ConfigError("--num-tasks and --task-index go together (e.g. --num-tasks 8 --task-index 3)")
    t0 = time.perf_counter()
    check_task(num_tasks, task_index)
    config.validate()
    out = Path(out)
    drives = load_drives(sources, config)
    plans, _ = planner.plan_drives([s.drive for s in drives], config)
    state = BuildState.of(config, input_records(drives), opts.chunk_frames)
    # Tasks share OUT with each other, not with a build or a merge (lcprep.io.lock).
    lock = FolderLock(out, shared=True)
    lock.acquire()
    try:
        return _run_task(out, config, opts, drives, plans, state, t0)
    finally:
        lock.release()


def _run_task(
    out: Path, config: BuildConfig, opts: BuildOptions, drives: list, plans: dict, state: BuildState, t0: float
) -> TaskReport:
    num_tasks, task_index = int(opts.num_tasks or 0), int(opts.task_index or 0)
    report = TaskReport(out, task_index, num_tasks, 0, 0)
    state, complete = claim(out, state, resume=True, overwrite=False, shared=True)
    if complete:
        report.already_complete = True
        return report
    units_dir = out / WORK / UNITS
    units: list[UnitSpec] = []
    for s in drives:
        windows = [w for tte in config.ttes for w in plans[s.drive.name][tte].windows]
        units += make_units(s.drive, windows, config, units_dir, state.chunk_frames)
    mine = task_units(units, num_tasks, task_index)
    todo = [u for u in mine if load_unit(units_dir, u.unit_id) is None]
    report.units, report.units_resumed = len(mine), len(mine) - len(todo)
    engine = opts.engine or make_engine(opts.workers if todo else 1)
    for _ in engine.map(opts.run, todo):
        pass
    skipped = {
        str(tte): sorted((asdict(s) for dp in plans.values() for s in dp[tte].skipped), key=lambda r: r["key"])
        for tte in config.ttes
    }
    part = atomic_write_json(
        part_path(out, task_index, num_tasks),
        {
            "format": PART_FORMAT,
            "format_version": 1,
            "task_index": task_index,
            "num_tasks": num_tasks,
            "config_fingerprint": state.config_fingerprint,
            "units": [u.unit_id for u in mine],
            "all_units": sorted(u.unit_id for u in units),
            "planned_skips": skipped,
        },
    )
    sync_dir(part.parent)  # the part marker is the task's commit point
    report.seconds = time.perf_counter() - t0
    return report


@dataclass(frozen=True)
class _Skips:
    skipped: list[Skipped]


def _read_parts(out: Path, fingerprint: str) -> list[dict[str, Any]]:
    folder = out / WORK / PARTS
    files = sorted(folder.glob("part-*-of-*.json")) if folder.is_dir() else []
    if not files:
        raise MissingInputError(f"{out}: no finished task (no {WORK}/{PARTS}/part-*.json); run the build's tasks first")
    parts = []
    for f in files:
        try:
            part = json.loads(f.read_text())
        except json.JSONDecodeError as exc:
            raise FormatError(f, exc.lineno, "", f"JSON ({exc.msg})") from None
        if not isinstance(part, dict) or part.get("format") != PART_FORMAT:
            raise FormatError(f, None, str(part)[:60], f'"format": "{PART_FORMAT}"')
        if part["config_fingerprint"] != fingerprint:
            raise ConfigError(f"{f}: written by a task with a different config than {out}'s build")
        parts.append(part)
    counts = {p["num_tasks"] for p in parts}
    if len(counts) != 1:
        raise ConfigError(f"{out}: parts of builds split {sorted(counts)} ways; every task needs the same --num-tasks")
    (k,) = counts
    have = {p["task_index"] for p in parts}
    missing = sorted(set(range(k)) - have)
    if missing:
        shown = ", ".join(str(i) for i in missing[:20]) + (" ..." if len(missing) > 20 else "")
        raise MissingInputError(f"{out}: {len(missing)} of {k} tasks have not finished (--task-index {shown}); run "
                                "them, then merge")
    if (len({json.dumps(p["all_units"]) for p in parts}) != 1
            or len({json.dumps(p["planned_skips"], sort_keys=True) for p in parts}) != 1):
        raise IntegrityError(f"{out}: the tasks planned different work (inputs changed between tasks?); rebuild")
    return sorted(parts, key=lambda p: p["task_index"])


def merge(out: str | Path) -> BuildReport:
    """Pack the datasets of a split build once all its tasks are done; writes manifests, build.json.
    Refused while a task (or a build) holds OUT."""
    out = Path(out)
    lock = FolderLock(out)
    if not out.is_dir():
        raise MissingInputError(f"{out}: no split build here ({WORK}/{STATE} missing)")
    lock.acquire()
    try:
        return _merge(out)
    finally:
        lock.release()


def _merge(out: Path) -> BuildReport:
    t0 = time.perf_counter()
    state_path = out / WORK / STATE
    if (out / BUILD_JSON).exists() and not state_path.exists():
        done = read_build_json(out)
        report = BuildReport(out=out, plan_text="", already_complete=True)
        report.datasets = [DatasetReport(d, load_manifest(out / d, schema=True)) for d in done.get("datasets", [])]
        return report
    if not state_path.exists():
        raise MissingInputError(f"{out}: no split build here ({WORK}/{STATE} missing)")
    state = BuildState.from_dict(json.loads(state_path.read_text()))
    config = state.build_config()
    if config.fingerprint() != state.config_fingerprint:
        raise IntegrityError(f"{state_path}: the recorded config does not match its fingerprint")
    parts = _read_parts(out, state.config_fingerprint)
    all_units = parts[0]["all_units"]
    units_dir = out / WORK / UNITS
    results: list[UnitResult] = []
    lost = []
    for unit_id in all_units:
        r = load_unit(units_dir, unit_id)
        if r is None:
            lost.append(unit_id)
        else:
            results.append(r)
    if lost:
        raise IntegrityError(
            f"{out}: {len(lost)} unit(s) have no commit marker though their task finished "
            f"({', '.join(lost[:5])}); rerun their tasks"
        )
    report = BuildReport(out=out, plan_text="", units=len(all_units), units_resumed=len(all_units))
    report.frames_decoded += sum(r.frames for r in results)
    entries, failed = gather(results, state.datasets)
    skips = parts[0]["planned_skips"]
    inputs = state.inputs
    reader = BlobReader(units_dir)
    try:
        report.datasets += finish_datasets(
            out, config, lambda tte: {"*": {tte: _Skips([Skipped(**s) for s in skips[str(tte)]])}}, entries, failed,
            inputs, reader, True)
    finally:
        reader.close()
    write_build_json(out, config, inputs, state.datasets)
    shutil.rmtree(out / WORK, ignore_errors=True)
    sync_dir(out)
    report.seconds = time.perf_counter() - t0
    return report
