"""How a build runs, as opposed to what it builds (lcprep.config.BuildConfig): workers, engine,
resume, progress, staging, static split. Nothing here changes a byte of the output."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from lcprep.pipeline.units import DEFAULT_CHUNK_FRAMES, UnitResult, UnitSpec, run_unit


@dataclass(frozen=True)
class BuildOptions:
    workers: int | None = None  # local worker processes (None: all cores, 1: in this process)
    resume: bool = False  # continue an unfinished build in OUT (same config and inputs)
    overwrite: bool = False  # replace a build in OUT made with another config
    dry_run: bool = False  # plan only: BuildReport.plan_text, nothing written
    chunk_frames: int = DEFAULT_CHUNK_FRAMES  # frames per work unit
    progress: bool = False  # progress bars on stderr
    engine: Any = None  # an lcprep.engine.local.Engine (e.g. lcprep.engine.ray's); None: local processes
    run: Callable[[UnitSpec], UnitResult] = run_unit  # what a unit does (tests inject failures)
    keep_going: bool = False  # drop a drive that fails for good instead of stopping
    staging: str | None = None  # with OUT at a URL: build in this folder, then push it there
    num_tasks: int | None = None  # static split: this build is task task_index of num_tasks
    task_index: int | None = None
