"""`lctrain eval`: evaluate a checkpoint on a split of a dataset."""

from __future__ import annotations

import click

from lcprep.clikit import MAX_COUNT, MAX_TTE, MAX_WORKERS, IntIn, OutPath, RoiOption


@click.command("eval", short_help="Evaluate a checkpoint on a split of a dataset.")
@click.argument("checkpoint", type=click.Path(dir_okay=False))
@click.argument("dataset")
@click.option("--out", default=None, type=OutPath(),
              help="Folder for report.json and confusion.png (default: eval-DATASET-SPLIT beside the checkpoint).")
@click.option("--split", type=click.Choice(["train", "val"]), default="val", show_default=True,
              help="Split of DATASET to evaluate.")
@click.option("--device", default="auto", show_default=True, help="auto (CUDA if present), cpu, cuda, cuda:N.")
@click.option("--workers", type=IntIn(0, MAX_WORKERS), default=2, show_default=True,
              help="DataLoader workers (each reads whole shards).")
@click.option("--batch-size", type=IntIn(1, MAX_COUNT), default=None, help="Defaults to the training batch size.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--cache", type=click.Path(file_okay=False), default=None, help="For a dataset URL: fetch shards here.")
@click.option("--roi", type=RoiOption(), default=None,
              help="With a build root holding several datasets: its ROI scale (x3).")
@click.option("--tte", type=IntIn(0, MAX_TTE), default=None,
              help="With a build root holding several datasets: its TTE.")
@click.option("--decoded-cache", type=click.Path(file_okay=False), default=None,
              help="Read decoded frames and flow codes from this cache (filled on first use).")
def command(checkpoint, dataset, out, split, device, workers, batch_size, quiet, cache, roi, tte,
            decoded_cache) -> None:
    """Evaluate CHECKPOINT (a run's best.pt or last.pt) on a split of DATASET (a dataset folder or
    URL, or a build root with one dataset, or several and --roi/--tte to pick one).

    Prints the report; report.json and confusion.png go to --out, by default to
    eval-<dataset>-<split>/ in the checkpoint's run folder.

    \b
    Example:
      lctrain eval runs/disjoint/best.pt shards/roi-x3/tte-10
      lctrain eval runs/disjoint/best.pt shards/roi-x3/tte-10 --out runs/disjoint/eval-tte10
      lctrain eval runs/disjoint/best.pt shards/ --roi x3 --tte 10 --out runs/disjoint/eval-tte10
    """
    from lctrain.data.buildroot import resolve
    from lctrain.fit.evaluate import default_eval_dir, evaluate_checkpoint
    from lctrain.fit.report import format_table

    rep = evaluate_checkpoint(checkpoint, resolve(dataset, roi, tte), out, split, device, workers, batch_size,
                              progress=not quiet, cache=cache, decoded_cache=decoded_cache)
    click.echo(format_table(rep))
    click.echo(f"written to {out or default_eval_dir(checkpoint, rep['dataset'], split)}", err=True)
