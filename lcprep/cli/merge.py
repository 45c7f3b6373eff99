"""`lcprep merge OUT`: join the tasks of a statically split build (thin layer over lcprep.build.tasks)."""

from __future__ import annotations

import click


def echo_task(report, out: str) -> None:
    """What `lcprep build ... --num-tasks K --task-index i` says when its task is done."""
    if report.already_complete:
        click.echo(f"{out} already holds this build, merged; nothing to do")
        return
    click.echo(
        f"task {report.task_index} of {report.num_tasks}: {report.units} work units done "
        f"({report.units_resumed} kept from an earlier run) in {report.seconds:.1f} s; "
        f"once every task is done: lcprep merge {out}"
    )


@click.command(
    "merge",
    epilog="""\b
Examples:
  # a Slurm array of 8 tasks over a shared filesystem, then one merge
  sbatch --array=0-7 --wrap 'lcprep build /data/prevention --out /shared/lc --roi x3 --tte 20 \\
      --num-tasks 8 --task-index $SLURM_ARRAY_TASK_ID'
  lcprep merge /shared/lc
""",
)
@click.argument("out", type=click.Path(exists=True, file_okay=False))
def command(out: str) -> None:
    """Join the parts of a build split with --num-tasks/--task-index into the final datasets.

    Checks that every task finished, then packs shards, samples.jsonl, manifest.json and
    build.json exactly as a one-machine build would (byte-identical output).
    """
    from lcprep.build import format_summary
    from lcprep.build.tasks import merge

    click.echo(format_summary(merge(out)))
