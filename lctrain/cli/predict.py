"""`lctrain predict`: run a checkpoint over whole drives (every vehicle, every frame)."""

from __future__ import annotations

import click

from lcprep.clikit import (
    MAX_COUNT,
    MAX_FRAME,
    MAX_HORIZON,
    MAX_OFFSET,
    MAX_SIZE,
    MAX_TTE,
    MAX_WORKERS,
    FloatIn,
    IntIn,
    OutPath,
    RoiOption,
)


@click.command("predict", short_help="Predict every vehicle at every frame of drives.")
@click.argument("checkpoint", type=click.Path(dir_okay=False))
@click.argument("drives", nargs=-1, required=True, metavar="DRIVE_OR_ROOT...")
@click.option("--out", required=True, type=OutPath(),
              help="Folder for predictions.parquet, predict.json and one MCAP per drive.")
@click.option("--stride", type=IntIn(1, MAX_FRAME), default=1, show_default=True,
              help="Predict at every STRIDE-th frame (frames that are multiples of it).")
@click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda or cuda:N.")
@click.option("--batch-size", type=IntIn(1, MAX_COUNT), default=None,
              help="Windows per forward pass; defaults to the training batch size.")
@click.option("--workers", type=IntIn(1, MAX_WORKERS), default=1, show_default=True,
              help="Processes the drives are spread over (each loads the checkpoint once).")
@click.option("--threads", type=IntIn(0, MAX_WORKERS), default=0, show_default=True,
              help="Torch threads per process (0: torch's default in-process, cores / workers with --workers).")
@click.option("--eval", "evaluate", is_flag=True,
              help="Run `lctrain anticipation` on the predictions right after (into OUT/anticipation).")
@click.option("--lookahead", type=FloatIn(min=0, min_open=True, max=MAX_TTE / 10), default=4.0, show_default=True,
              help="With --eval (and for the MCAP's episode texts): seconds before fe an episode may start.")
@click.option("--threshold", type=FloatIn(min=0, max=1, min_open=True), default=None,
              help="Class rule for episodes: LLC/RLC when p >= T (default: argmax).")
@click.option("--no-mcap", is_flag=True, help="Skip the per-drive MCAP files.")
@click.option("--manifest", type=click.Path(dir_okay=False), default=None,
              help="manifest.json of the training dataset, for checkpoints that do not record it.")
@click.option("--roi", type=RoiOption(), default=None,
              help="Only checked: the ROI scale the training dataset used (refused if different).")
@click.option("--size", type=IntIn(8, MAX_SIZE), default=None, help="Only checked, like --roi.")
@click.option("--horizon", type=IntIn(2, MAX_HORIZON), default=None, help="Only checked, like --roi.")
@click.option("--flow", "flow_algorithm", type=click.Choice(["farneback", "dis"]), default=None,
              help="Only checked, like --roi.")
@click.option("--flow-bound", type=FloatIn(min=0, min_open=True, max=MAX_SIZE), default=None,
              help="Only checked, like --roi.")
@click.option("--jpeg-quality", type=IntIn(1, 100), default=None, help="Only checked, like --roi.")
@click.option("--frame-offset", type=IntIn(-MAX_OFFSET, MAX_OFFSET), default=None, help="Only checked, like --roi.")
@click.option("--quiet", is_flag=True, help="No per-drive progress lines.")
def command(checkpoint, drives, out, stride, device, batch_size, workers, threads, evaluate, lookahead, threshold,
            no_mcap, manifest, roi, size, horizon, flow_algorithm, flow_bound, jpeg_quality, frame_offset,
            quiet) -> None:
    """Predict lane changes with CHECKPOINT at every frame of every vehicle of the drives.

    Inputs are made exactly as the checkpoint's training dataset made them (ROI scale, size, flow,
    quantisation, JPEG round trip), read from the dataset manifest the checkpoint recorded; an
    option here that says otherwise is refused.

    \b
    Example:
      lctrain predict runs/disjoint/best.pt demo/drives/RECORD1/DRIVE1 --out demo/pred --eval
    """
    from lctrain.predict.sweep import predict

    asked = {"--roi": roi, "--size": size, "--horizon": horizon, "--flow": flow_algorithm,
             "--flow-bound": flow_bound, "--jpeg-quality": jpeg_quality, "--frame-offset": frame_offset}
    rep = predict(checkpoint, list(drives), out, stride=stride, device=device, batch_size=batch_size,
                  workers=workers, mcap=not no_mcap, manifest=manifest, asked=asked, evaluate=evaluate,
                  lookahead_s=lookahead, threshold=threshold, threads=threads, progress=not quiet)
    rate = rep.rows / rep.seconds if rep.seconds > 0 else 0.0
    click.echo(f"predicted {rep.rows} vehicle-frames over {len(rep.drives)} drive(s) in {rep.seconds:.1f} s "
               f"({rate:.1f}/s) -> {rep.out / 'predictions.parquet'}")
    if rep.anticipation is not None:
        from lctrain.anticipation.report import summary_line

        click.echo(summary_line(rep.anticipation))
