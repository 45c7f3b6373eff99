"""`lctrain eval`: evaluate a checkpoint on a split of a dataset."""

from __future__ import annotations

import click


@click.command("eval")
@click.argument("checkpoint", type=click.Path(dir_okay=False))
@click.argument("dataset")
@click.option("--out", required=True, help="Folder for report.json and confusion.png.")
@click.option("--split", default="val", show_default=True)
@click.option("--device", default="auto", show_default=True)
@click.option("--workers", type=int, default=2, show_default=True)
@click.option("--batch-size", type=int, default=None, help="Defaults to the training batch size.")
@click.option("--quiet", is_flag=True)
@click.option("--cache", type=click.Path(file_okay=False), default=None, help="For a dataset URL: fetch shards here.")
def command(checkpoint, dataset, out, split, device, workers, batch_size, quiet, cache) -> None:
    """Evaluate CHECKPOINT (a run's best.pt or last.pt) on a split of DATASET.

    \b
    Example:
      lctrain eval runs/disjoint/best.pt shards/roi-x3/tte-10 --out runs/disjoint/eval-tte10
    """
    from lctrain.evaluate import evaluate_checkpoint
    from lctrain.report import format_table

    rep = evaluate_checkpoint(checkpoint, dataset, out, split, device, workers, batch_size, progress=not quiet,
                              cache=cache)
    click.echo(format_table(rep))
