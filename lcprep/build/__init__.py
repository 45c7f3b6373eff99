"""Orchestration: how a build runs (options), its claim of OUT (state), its inputs (sources), the
local build, the end of each dataset (finish), what it reports (report), the tasks of a statically
split build and their merge (tasks), and the route every way of running a build takes (route)."""

from .finish import finish_dataset, skipped_row
from .local import build
from .options import BuildOptions
from .report import BuildReport, DatasetReport, format_plan, format_summary
from .route import run_build
from .sources import Source, input_records, load_drives
from .state import BuildState, claim
from .tasks import TaskReport, merge, run_task

__all__ = [
    "BuildOptions",
    "BuildReport",
    "BuildState",
    "DatasetReport",
    "Source",
    "TaskReport",
    "build",
    "claim",
    "finish_dataset",
    "format_plan",
    "format_summary",
    "input_records",
    "load_drives",
    "merge",
    "run_build",
    "run_task",
    "skipped_row",
]
