"""`lctrain eval`: evaluate a checkpoint on a split of a dataset."""

from __future__ import annotations

import click


@click.command("eval", short_help="Evaluate a checkpoint on a split of a dataset.")
@click.argument("checkpoint", type=click.Path(dir_okay=False))
@click.argument("dataset")
@click.option("--out", default=None, type=click.Path(file_okay=False),
              help="Folder for report.json and confusion.png (default: eval-DATASET-SPLIT beside the checkpoint).")
@click.option("--split", type=click.Choice(["train", "val"]), default="val", show_default=True, help="Split of DATASET to evaluate.")
@click.option("--device", default="auto", show_default=True, help="auto (CUDA if present), cpu, cuda, cuda:N.")
@click.option("--workers", type=click.IntRange(min=0), default=2, show_default=True, help="DataLoader workers (each reads whole shards).")
@click.option("--batch-size", type=click.IntRange(min=1), default=None, help="Defaults to the training batch size.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--cache", type=click.Path(file_okay=False), default=None, help="For a dataset URL: fetch shards here.")
def command(checkpoint, dataset, out, split, device, workers, batch_size, quiet, cache) -> None:
    """Evaluate CHECKPOINT (a run's best.pt or last.pt) on a split of DATASET.

    Prints the report; report.json and confusion.png go to --out, by default to
    eval-<dataset>-<split>/ in the checkpoint's run folder.

    \b
    Example:
      lctrain eval runs/disjoint/best.pt shards/roi-x3/tte-10
      lctrain eval runs/disjoint/best.pt shards/roi-x3/tte-10 --out runs/disjoint/eval-tte10
    """
    from lctrain.evaluate import default_eval_dir, evaluate_checkpoint
    from lctrain.report import format_table

    rep = evaluate_checkpoint(checkpoint, dataset, out, split, device, workers, batch_size, progress=not quiet,
                              cache=cache)
    click.echo(format_table(rep))
    click.echo(f"written to {out or default_eval_dir(checkpoint, rep['dataset'], split)}", err=True)
