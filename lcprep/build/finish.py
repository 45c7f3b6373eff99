"""The end of a build, per dataset: shards packed, samples.jsonl (written and skipped windows), then
manifest.json last; the local build and the merge of a split build both finish datasets here."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from lcprep.config import BuildConfig
from lcprep.format.manifest import parse_manifest
from lcprep.format.names import MANIFEST, dataset_name
from lcprep.format.records import written_row
from lcprep.format.store import write_manifest
from lcprep.io.store import Store, open_store
from lcprep.io.urls import join
from lcprep.pipeline.blobs import BlobReader, Entry
from lcprep.pipeline.pack import layout, pack, remove_markers
from lcprep.pipeline.units import UnitResult
from lcprep.pipeline.windows import Skipped

from .report import DatasetReport


def skipped_row(skipped: Skipped) -> dict[str, Any]:
    """samples.jsonl row of a window the planner or the extractor skipped."""
    return {
        "key": skipped.key,
        "status": "skipped",
        "reason": skipped.reason,
        "detail": skipped.detail,
        "label": int(skipped.label),
    }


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
        rows += [written_row(e.key, e.split, e.label, p.file) for e in p.entries]
    rows += failed
    for dp in plans.values():
        rows += [skipped_row(s) for s in dp[tte].skipped]
    if before_publish is not None:
        before_publish()
    write_manifest(
        folder, config=config, scale=scale, tte=tte, inputs=inputs, shards=infos, rows=rows, failed_inputs=failed_inputs
    )
    remove_markers(folder)
    folder.sync()
    data = folder.read_bytes(MANIFEST) or b""
    return DatasetReport(name, parse_manifest(data, join(folder.location, MANIFEST)), kept)


def gather(
    results: Iterable[UnitResult], datasets: Sequence[str]
) -> tuple[dict[str, list[Entry]], dict[str, list[dict[str, Any]]]]:
    """Each dataset's packed-sample entries and failed-window rows from the units' results, in unit
    order (what a local build and the merge of a split build both pack)."""
    entries: dict[str, list[Entry]] = {d: [] for d in datasets}
    failed: dict[str, list[dict[str, Any]]] = {d: [] for d in datasets}
    for r in sorted(results, key=lambda r: r.unit_id):
        for e in r.entries:
            entries[e.dataset].append(e)
        for ds, sk in r.failed:
            failed[ds].append(skipped_row(sk))
    return entries, failed


def finish_datasets(
    out: str | Path | Store,
    config: BuildConfig,
    plans_of: Callable[[int], Mapping[str, Any]],
    entries: Mapping[str, list[Entry]],
    failed: Mapping[str, list[dict[str, Any]]],
    inputs: list[dict[str, Any]],
    reader: BlobReader,
    resume: bool,
    **kw: Any,
) -> list[DatasetReport]:
    """:func:`finish_dataset` for every (scale, TTE) dataset of ``config``, in order; ``plans_of(tte)``
    gives the plans whose skipped windows are listed (keyword arguments go to each call)."""
    done = []
    for scale in config.scales:
        for tte in config.ttes:
            name = dataset_name(scale, tte)
            done.append(finish_dataset(out, name, scale, tte, config, plans_of(tte), entries[name], failed[name],
                                       inputs, reader, resume, **kw))
    return done
