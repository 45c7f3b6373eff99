"""Every way ``lcprep build`` runs, behind one call: into a folder or a URL directly, built in a
local staging folder and then pushed to a URL, or one task of a statically split build.

The command line (lcprep/cli/build.py) maps its options onto a BuildConfig and BuildOptions and
calls :func:`run_build`; library callers get the same routing and the same refusals.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from lcprep.build.options import BuildOptions
from lcprep.build.tasks import TaskReport, run_task
from lcprep.config import BuildConfig
from lcprep.datasets.share import publish, staging_for
from lcprep.errors import ConfigError
from lcprep.io.inputs import is_remote
from lcprep.io.store import is_remote_out

from .local import build
from .report import BuildReport


def run_build(
    sources: Sequence[str | Path], out: str | Path, config: BuildConfig, options: BuildOptions
) -> BuildReport | TaskReport:
    """Build ``config`` from ``sources`` into ``out`` as ``options`` say; a TaskReport for one task
    of a static split (``num_tasks``/``task_index``: then ``lcprep merge OUT``), else a BuildReport
    (with ``pushed`` set when it was built in ``staging`` and pushed to the URL ``out``)."""
    split = options.num_tasks is not None or options.task_index is not None
    remote_out = is_remote_out(out)
    if remote_out and split:
        raise ConfigError("--num-tasks/--task-index need --out on a folder every task reaches, not a URL")
    if not remote_out and options.staging is not None:
        raise ConfigError("--staging is for --out on an object store (s3://, gs://, ...)")
    if split:
        if options.keep_going or any(is_remote(s) for s in sources):
            raise ConfigError("--num-tasks/--task-index take local SRC folders and no --keep-going")
        return run_task(list(sources), out, config, options)
    if remote_out and options.staging is not None:
        # Explicit staging: build in that folder, then push the finished build, manifests last.
        staged, remove_staging = staging_for(str(out), options.staging)
        report = build(list(sources), staged, config, options)
        if not options.dry_run:
            report.pushed = publish(staged, str(out), remove_staging, progress=options.progress)
        return report
    return build(list(sources), out, config, options)
