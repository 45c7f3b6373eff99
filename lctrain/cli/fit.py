"""`lctrain fit`: train a model on a dataset (or the dataset of a build root --roi/--tte pick)."""

from __future__ import annotations

import click

from lcprep.clikit import (
    MAX_COUNT,
    MAX_HORIZON,
    MAX_SEED,
    MAX_SIZE,
    MAX_TTE,
    MAX_WORKERS,
    FloatIn,
    IntIn,
    OutPath,
    RoiOption,
)
from lctrain import MODELS


def _layers(ctx, param, value: str) -> tuple[int, ...]:
    try:
        layers = tuple(int(x) for x in value.split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r}: expected four comma-separated integers like 3,4,6,3") from None
    if len(layers) != 4 or min(layers) < 1:
        raise click.BadParameter(f"{value!r}: expected four positive integers like 3,4,6,3")
    return layers


# Options that set how one run trains, shared by `fit` and `grid` (grid sets model, horizon, seed
# and the run folder per cell).
TRAINING_OPTIONS = [
    click.option("--epochs", type=IntIn(1, MAX_COUNT), default=10, show_default=True,
                 help="Passes over the training split."),
    click.option("--batch-size", type=IntIn(1, MAX_COUNT), default=16, show_default=True,
                 help="Samples per optimiser step, per process."),
    click.option("--lr", type=FloatIn(min=0, min_open=True), default=1e-3, show_default=True,
                 help="Learning rate (the start of --lr-schedule; for --optimizer sgd, 1e-3 is the paper "
                      "recipe's 1e-2 at batch 256 scaled to batch 16)."),
    click.option("--lr-schedule", type=click.Choice(["constant", "cosine"]), default="constant", show_default=True,
                 help="cosine: the rate falls from --lr to 0 over the run (per step), so the last epochs settle."),
    click.option("--optimizer", type=click.Choice(["adamw", "sgd"]), default="adamw", show_default=True,
                 help="adamw: decoupled weight decay (fits from scratch in few epochs; docs/training.md); "
                      "sgd: momentum 0.9."),
    click.option("--weight-decay", type=FloatIn(min=0), default=5e-4, show_default=True,
                 help="L2 weight decay (0 = none)."),
    click.option("--device", default="auto", show_default=True, help="auto (CUDA if present), cpu, cuda, cuda:N."),
    click.option("--workers", type=IntIn(0, MAX_WORKERS), default=2, show_default=True,
                 help="DataLoader workers per process (each reads whole shards)."),
    click.option("--class-weights", type=click.Choice(["none", "auto"]), default="none", show_default=True,
                 help="auto: inverse class frequency of the training split in the loss."),
    click.option("--width", type=FloatIn(min=0, min_open=True, max=16), default=1.0, show_default=True,
                 help="Scale every layer's width (1.0 = the paper's nets)."),
    click.option("--resnet-layers", default="3,4,6,3", show_default=True, callback=_layers,
                 help="Units per ResNet stage (multiplier)."),
    click.option("--flow-fields", type=IntIn(1, MAX_HORIZON), default=10, show_default=True,
                 help="L: flow fields per stack (2L channels)."),
    click.option("--frames", type=IntIn(1, MAX_HORIZON), default=5, show_default=True,
                 help="T: frames per clip for the multiplier net."),
    click.option("--clip-frames", type=IntIn(1, MAX_HORIZON), default=8, show_default=True,
                 help="T of framepool, r2plus1d and fused: the horizon's last T frames (a 1.5 Hz lamp is "
                      "lit in 3-4 of 7)."),
    click.option("--fused-visual", type=click.Choice(["framepool", "r2plus1d"]), default="framepool", show_default=True,
                 help="The clip net of --model fused (joined to the trajectory MLP by --fusion)."),
    click.option("--fusion", type=click.Choice(["evidence", "sum"]), default="evidence", show_default=True,
                 help="--model fused: add the two branches' logits (sum), or add to the trajectory MLP's logits only "
                      "the clip net's evidence for a lane change, its margin over NLC where positive (evidence: a "
                      "clip without a visible lamp leaves the kinematic call as it is)."),
    click.option("--clip-pool", type=click.Choice(["global", "grid", "grid-halves"]), default="grid-halves",
                 show_default=True,
                 help="framepool (alone or fused): after the max over time, max over the whole map, or over each cell "
                      "of a 3x3 grid (keeps which side a lamp is lit on); grid-halves: each half of the clip apart "
                      "(which way the vehicle drifts)."),
    click.option("--init-from", type=click.Path(dir_okay=False, exists=True), multiple=True,
                 help="Start from this checkpoint's weights: a run of the same model (e.g. the TTE-0 run's best.pt, a "
                      "TTE curriculum), or for --model fused a run of its clip net and one of trajectory (give the "
                      "option once for each)."),
    click.option("--dropout", type=FloatIn(0, 1, max_open=True), default=None,
                 help="Dropout before the classifier(s) [default: 0.5 for CNN-M, 0.8 for the multiplier "
                      "(official st-resnet)]."),
    click.option("--cnn-init", type=click.Choice(["kaiming", "pytorch"]), default="kaiming", show_default=True,
                 help="CNN-M weights: He/Kaiming-normal (fan-in, ReLU), or PyTorch's default (too small for a deep net "
                      "without batch norm)."),
    click.option("--st-pool", type=click.Choice(["time-first", "space-first"]), default="time-first", show_default=True,
                 help="Multiplier head: max over time then spatial average (official st-resnet), or the reverse "
                      "(Biparva's port)."),
    click.option("--appearance-loss-weight", type=FloatIn(0, None), default=1.0, show_default=True,
                 help="Multiplier loss: W x CE(appearance) + CE(motion); 1 as the official st-resnet, 0.75 "
                      "as Biparva's port."),
    click.option("--crop-scale-min", type=FloatIn(0, 1, min_open=True), default=0.8, show_default=True,
                 help="Augmentation: crop side uniform in [this, 1] x S, centred on the vehicle (the ROI's centre)."),
    click.option("--max-shift", type=IntIn(0, MAX_SIZE), default=4, show_default=True,
                 help="Augmentation: pixels the crop may move off the centre in x and y (>= the size S: "
                      "anywhere in the image)."),
    click.option("--spatial-frame", type=click.Choice(["last", "random"]), default="last", show_default=True,
                 help="Spatial stream frame while training (evaluation always uses the last)."),
    click.option("--flow-scale", type=FloatIn(min=0, min_open=True), default=1.0, show_default=True,
                 help="Divide mean-subtracted flow (pixels) by this."),
    click.option("--no-augment", is_flag=True, help="Disable the centred scale jitter, shift and flip."),
    click.option("--shuffle-buffer", type=IntIn(1, MAX_COUNT), default=64, show_default=True,
                 help="Encoded samples held per reader for shuffling (1 = shards shuffled, samples not)."),
    click.option("--pretrained-rgb", "--pretrained", "pretrained_rgb", type=click.Path(dir_okay=False),
                 help="torchvision-style state_dict: ResNet-50 for the multiplier's appearance stream, R(2+1)D-18 "
                      "(e.g. Kinetics-400, --width 1) for r2plus1d and fused --fused-visual r2plus1d."),
    click.option("--pretrained-flow", type=click.Path(dir_okay=False),
                 help="ResNet-50 state_dict with a 2L-channel conv1 for the motion stream."),
    click.option("--flow-from-rgb", is_flag=True,
                 help="Cross-modality init: motion conv1 = mean of the RGB conv1 filters, replicated."),
    click.option("--no-amp", is_flag=True, help="Full precision on CUDA (AMP is never used on CPU)."),
    click.option("--quiet", is_flag=True, help="No progress bars."),
    click.option("--tensorboard", is_flag=True,
                 help="Also log each epoch's scalars to OUT/tensorboard/ (needs the [tensorboard] extra)."),
    click.option("--cache", type=click.Path(file_okay=False), default=None,
                 help="For a dataset URL (s3://, https://): fetch shards here, kept between runs "
                      "(default: a temp folder)."),
    click.option("--skip-bad-samples", is_flag=True,
                 help="Skip a sample that fails its checks (one line each, counted per epoch) instead of stopping."),
    click.option("--decoded-cache", type=click.Path(file_okay=False), default=None,
                 help="Keep decoded frames and flow codes here (memory-mapped, on local disk), decoded "
                      "once, shared by runs."),
]


def training_options(fn):
    for opt in reversed(TRAINING_OPTIONS):
        fn = opt(fn)
    return fn


def config_kwargs(opts: dict) -> dict:
    """FitConfig keyword arguments (what the fit computes) from the TRAINING_OPTIONS values."""
    return dict(
        epochs=opts["epochs"], batch_size=opts["batch_size"], lr=opts["lr"], optimizer=opts["optimizer"],
        lr_schedule=opts["lr_schedule"],
        weight_decay=opts["weight_decay"], class_weights=opts["class_weights"], width=opts["width"],
        resnet_layers=opts["resnet_layers"], flow_fields=opts["flow_fields"], frames=opts["frames"],
        clip_frames=opts["clip_frames"], clip_pool=opts["clip_pool"], fused_visual=opts["fused_visual"],
        fusion=opts["fusion"],
        init_from=opts["init_from"], dropout=opts["dropout"], cnn_init=opts["cnn_init"], st_pool=opts["st_pool"],
        appearance_loss_weight=opts["appearance_loss_weight"], crop_scale_min=opts["crop_scale_min"],
        max_shift=opts["max_shift"], spatial_frame=opts["spatial_frame"], flow_scale=opts["flow_scale"],
        augment=not opts["no_augment"],
        shuffle_buffer=opts["shuffle_buffer"], pretrained_rgb=opts["pretrained_rgb"],
        pretrained_flow=opts["pretrained_flow"], flow_from_rgb=opts["flow_from_rgb"],
    )


def options_kwargs(opts: dict) -> dict:
    """FitOptions keyword arguments (how the fit runs) from the TRAINING_OPTIONS values."""
    return dict(
        device=opts["device"], workers=opts["workers"], amp=not opts["no_amp"], progress=not opts["quiet"],
        cache=opts["cache"], tensorboard=opts["tensorboard"], decoded_cache=opts["decoded_cache"],
        skip_bad_samples=opts["skip_bad_samples"],
    )


@click.command("fit", short_help="Train a model on a dataset.")
@click.argument("dataset")
@click.option("--roi", type=RoiOption(), default=None,
              help="With a build root holding several datasets: its ROI scale (x3).")
@click.option("--tte", type=IntIn(0, MAX_TTE), default=None,
              help="With a build root holding several datasets: its TTE.")
@click.option("--model", type=click.Choice(MODELS), default="disjoint", show_default=True,
              help="disjoint two-stream CNN-M, ST multiplier ResNet-50, one stream alone, the box-trajectory baseline, "
                   "a clip net (framepool: 2D CNN max-pooled over space and time; r2plus1d: R(2+1)D-18), or fused "
                   "(a clip net + the trajectory MLP).")
@click.option("--horizon", type=IntIn(2, MAX_HORIZON), default=20, show_default=True,
              help="Observation horizon: the last N frames of each stored window.")
@click.option("--out", required=True, type=OutPath(), help="Run folder: checkpoints, metrics.jsonl, report.json, PNGs.")
@click.option("--resume", is_flag=True, help="Continue the run in --out from its last.pt.")
@click.option("--seed", type=IntIn(0, MAX_SEED), default=0, show_default=True,
              help="Seeds weights, sample order, augmentation and dropout.")
@training_options
def command(dataset, roi, tte, model, horizon, out, resume, seed, **opts) -> None:
    """Train a model on DATASET: a folder or URL holding manifest.json and shards, or a build root
    (`lcprep build --out`) with one dataset, or several and --roi/--tte to pick one.

    \b
    Example:
      lctrain fit shards/ --model disjoint --epochs 30 --out runs/disjoint
      lctrain fit shards/ --roi x3 --tte 20 --model disjoint --horizon 20 --out runs/disjoint
      lctrain fit s3://bucket/lc/roi-x3/tte-20 --cache ~/.cache/lcprep --out runs/disjoint
      torchrun --nproc-per-node 2 -m lctrain fit shards/roi-x3/tte-20 --model multiplier --out runs/st
    """
    from lctrain.data.buildroot import resolve
    from lctrain.fit.config import FitConfig
    from lctrain.fit.distributed import is_main_process
    from lctrain.fit.options import FitOptions
    from lctrain.fit.report import format_table
    from lctrain.fit.train import fit

    dataset = resolve(dataset, roi, tte)
    cfg = FitConfig(model=model, horizon=horizon, seed=seed, **config_kwargs(opts))
    rep = fit(cfg, FitOptions(dataset=dataset, out=out, resume=resume, **options_kwargs(opts)))
    if is_main_process():  # under torchrun, one table
        click.echo(format_table(rep))
