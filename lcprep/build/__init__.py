"""Orchestration: how a build runs (options), its claim of OUT (state), the local build, the tasks of
a statically split build and their merge, and the route every way of running a build takes."""

from .local import BuildReport, DatasetReport, build, format_summary, load_drives
from .options import BuildOptions
from .route import run_build
from .state import BuildState, claim
from .tasks import TaskReport, merge, run_task

__all__ = [
    "BuildOptions",
    "BuildReport",
    "BuildState",
    "DatasetReport",
    "TaskReport",
    "build",
    "claim",
    "format_summary",
    "load_drives",
    "merge",
    "run_build",
    "run_task",
]
