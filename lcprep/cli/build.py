"""`lcprep build`: a thin layer over lcprep.build.local.build."""

from __future__ import annotations

import click

from lcprep.clikit import (
    MAX_BYTES,
    MAX_COUNT,
    MAX_FRAME,
    MAX_HORIZON,
    MAX_OFFSET,
    MAX_SEED,
    MAX_SIZE,
    MAX_TTE,
    MAX_WORKERS,
    FloatIn,
    IntIn,
    OutPath,
    RoiOption,
)
from lcprep.config import BuildConfig, FlowConfig
from lcprep.errors import ConfigError

_D = BuildConfig()
EXIT_FAILED_INPUTS = 3  # --keep-going: datasets written, but some drives were dropped
EXIT_EMPTY = 4  # a dataset holds no sample (written, but useless); --allow-empty accepts it


def _int_list(text: str, option: str) -> tuple[int, ...]:
    values = []
    for part in text.split(","):
        try:
            values.append(int(part.strip()))
        except ValueError:
            raise ConfigError(f"{option}: expected a comma-separated list like 20 or 0,10,20, got {text!r}") from None
    return tuple(values)


# Options named differently from their BuildConfig field, or not a field of it.
_RENAMED = {"roi": "scales", "tte": "ttes"}
_FLOW = ("flow", "flow_bound", "flow_param")


def config_from_options(o: dict) -> BuildConfig:
    """The BuildConfig of the command-line options (the library takes only the config).

    An option named like a BuildConfig field sets it (comma lists for tuple fields), so a new
    config field needs only its click option below."""
    from lcprep.pipeline.flow import parse_flow_params

    values = {}
    for name, value in o.items():
        if name in _FLOW:
            continue
        key = _RENAMED.get(name, name)
        default = getattr(_D, key)
        if isinstance(default, tuple) and not isinstance(value, tuple):
            value = _int_list(value, "--" + name.replace("_", "-"))
        values[key] = value
    params = parse_flow_params(o["flow_param"], o["flow"])
    return BuildConfig(**values, flow=FlowConfig(algorithm=o["flow"], params=params, bound=o["flow_bound"]))


def _csv(values) -> str:
    return ",".join(str(v) for v in values)


@click.command(
    "build",
    context_settings={"max_content_width": 100},
    epilog="""\b
Examples:
  lcprep build demo/drives --out demo/shards --roi x3 --tte 20
  lcprep build /data/prevention --out shards --roi x1,x2,x3,x4 --tte 0,10,20 --workers 8
  lcprep build /data/prevention --out shards --roi x3 --tte 20 --dry-run
  lcprep build demo/drives --out demo/shards-bb --roi x2 --tte 20 --mark-target --roi-anchor last   # Liang et al. 2022
  lcprep build /data/prevention --out shards --roi x3 --tte 20 --resume   # after an interruption
  lcprep build /data/prevention --out shards --engine ray --ray-address auto
  lcprep build /data/prevention --out s3://my-bucket/lc --roi x3 --tte 20   # written there directly
  lcprep build /data/prevention --out s3://my-bucket/lc --roi x3 --tte 20 --resume   # continue at the URL
  lcprep build s3://fleet/prevention --out shards --roi x3 --tte 20   # drives read from a URL
  lcprep build /data/prevention --out shards --keep-going   # drop drives that fail; exit 3 if any did
  lcprep build /data/prevention --out /shared/shards --num-tasks 8 --task-index 3 && lcprep merge /shared/shards
""",
)
@click.argument("src", nargs=-1, required=True, type=click.Path())
@click.option("--out", "-o", required=True, type=OutPath(), help="Output folder (OUT).")
@click.option("--roi", type=RoiOption(multiple=True), default=_csv(f"x{s}" for s in _D.scales), show_default=True,
              help="ROI scales, e.g. x3 or x1,x2,x3,x4.")
@click.option("--tte", default=_csv(_D.ttes), show_default=True, help="Times to event in frames, e.g. 20 or 0,10,20.")
@click.option("--horizon", type=IntIn(2, MAX_HORIZON), default=_D.horizon, show_default=True,
              help="Frames per window (observation horizon).")
@click.option("--size", type=IntIn(8, MAX_SIZE), default=_D.size, show_default=True,
              help="Side S of the stored square crops.")
@click.option("--jitter", type=IntIn(0, MAX_TTE), default=_D.jitter, show_default=True,
              help="Extra positives ending up to J frames earlier.")
@click.option("--max-gap", type=IntIn(0, MAX_TTE), default=_D.max_gap, show_default=True,
              help="Missing detections filled by interpolation.")
@click.option("--nlc-stride", type=IntIn(1, MAX_FRAME), default=_D.nlc_stride, show_default=True,
              help="Frames between NLC window ends on a track.")
@click.option("--nlc-per-track", type=IntIn(0, MAX_COUNT), default=_D.nlc_per_track, show_default=True,
              help="Cap of NLC windows per track and TTE (0 = none).")
@click.option("--nlc-margin", type=IntIn(0, MAX_FRAME), default=_D.nlc_margin, show_default=True,
              help="Frames kept clear of events around NLC windows.")
@click.option("--event-types", default=_csv(_D.event_types), show_default=True, help="Event types that make positives.")
@click.option("--categories", default=_csv(_D.categories), show_default=True, help="Vehicle categories kept.")
@click.option("--split-by", type=click.Choice(["track", "drive"]), default=_D.split_by, show_default=True,
              help="Group kept on one side of the split.")
@click.option("--val-fraction", type=FloatIn(0.0, 1.0), default=_D.val_fraction, show_default=True,
              help="Fraction of groups in val.")
@click.option("--seed", type=IntIn(0, MAX_SEED), default=_D.seed, show_default=True,
              help="Seed of the split and the shard order.")
@click.option("--frame-offset", type=IntIn(-MAX_OFFSET, MAX_OFFSET), default=_D.frame_offset, show_default=True,
              help="Video frame = label frame + offset.")
@click.option("--undistort", type=click.Choice(["auto", "on", "off"]), default=_D.undistort, show_default=True,
              help="Lens undistortion before cropping: auto decides per drive (contours against edges of sampled "
                   "frames; raw video is undistorted).")
@click.option("--undistort-interp", type=click.Choice(["linear", "cubic"]), default=_D.undistort_interp,
              show_default=True,
              help="The undistorting remap's kernel: linear (about 1.1x the build's CPU without undistortion, the "
                   "same pixels on every OpenCV) or cubic (the toolkit's pixels under OpenCV 4.x, about 1.3x; crops "
                   "48-60 dB from linear's). Recorded only when cubic.")
@click.option("--roi-anchor", type=click.Choice(["vehicle", "last"]), default=_D.roi_anchor, show_default=True,
              help="Where a window's ROI is cut: vehicle (the paper's: around each frame's box, the vehicle stays "
                   "centred) or last (one ROI for the whole window, around the last frame's box, same scale, so the "
                   "vehicle's drift stays visible; flow then includes its own motion). Recorded only when not vehicle.")
@click.option("--mark-target", is_flag=True, default=_D.mark_target,
              help="Draw the target's box into each RGB frame: a green (0,255,0) outline, max(1, round(S/56)) px "
                   "thick (2 at S=112), inside the box's edges in ROI coordinates (Liang et al. 2022's RGB+BB input); "
                   "flow stays unmarked. Recorded only when used.")
@click.option("--positives-with-other-events", type=click.Choice(["keep", "skip"]),
              default=_D.positives_with_other_events, show_default=True,
              help="A positive window holding another lane change of the vehicle: keep it (listed in "
                   "other_events) or skip it.")
@click.option("--rgb-codec", type=click.Choice(["jpg", "png", "npy"]), default=_D.rgb_codec, show_default=True,
              help="RGB member codec (jpg is lossy).")
@click.option("--flow-codec", type=click.Choice(["npy", "png"]), default=_D.flow_codec, show_default=True,
              help="Flow member codec.")
@click.option("--jpeg-quality", type=IntIn(1, 100), default=_D.jpeg_quality, show_default=True,
              help="JPEG quality of rgb.jpg.")
@click.option("--jpeg-sampling", type=click.Choice(["444", "420"]), default=_D.jpeg_sampling, show_default=True,
              help="Chroma subsampling of rgb.jpg (4:4:4 keeps the turn indicators' colour; docs/performance.md).")
@click.option("--flow", type=click.Choice(["farneback", "dis"]), default=_D.flow.algorithm, show_default=True,
              help="Optical flow algorithm.")
@click.option("--flow-bound", type=FloatIn(min=0.0, min_open=True, max=MAX_SIZE), default=_D.flow.bound,
              show_default=True, help="Flow quantisation bound in pixels.")
@click.option("--flow-param", multiple=True, metavar="K=V",
              help="Flow parameter override, e.g. winsize=21 (repeatable).")
@click.option("--shard-max-samples", type=IntIn(1, MAX_COUNT), default=_D.shard_max_samples, show_default=True,
              help="Samples per shard at most.")
@click.option("--shard-max-bytes", type=IntIn(1, MAX_BYTES), default=_D.shard_max_bytes, show_default=True,
              help="Bytes per shard at most.")
@click.option("--min-shards", type=IntIn(1, MAX_COUNT), default=_D.min_shards, show_default=True,
              help="Shards per split at least (given enough samples).")
@click.option("--workers", "-j", type=IntIn(0, MAX_WORKERS), default=0, show_default=True,
              help="Local worker processes (0 = all cores, 1 = in-process).")
@click.option("--chunk-frames", default=None, type=IntIn(1, MAX_FRAME),
              help="Frames per work unit (does not change the output).")
@click.option("--engine", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="Where work units run: local processes, or Ray tasks (pip install 'lcprep[ray]').")
@click.option("--ray-address", default=None, metavar="ADDRESS",
              help="Ray cluster to join (auto, ray://host:10001); default: a local Ray.")
@click.option("--num-tasks", type=IntIn(1, MAX_COUNT), default=None,
              help="Static split: this build is one of K tasks (then run lcprep merge OUT).")
@click.option("--task-index", type=IntIn(0, MAX_COUNT), default=None,
              help="Static split: which task this is, 0..K-1 (e.g. $SLURM_ARRAY_TASK_ID).")
@click.option("--staging", type=OutPath(), default=None,
              help="With --out s3://...: build in this local folder, then push (default: write to the URL directly).")
@click.option("--keep-going", is_flag=True, help="A drive that fails for good is dropped and reported; the others' "
                                                 "datasets are written (exit code 3).")
@click.option("--resume", is_flag=True, help="Continue an interrupted build in OUT (same options).")
@click.option("--overwrite", is_flag=True, help="Replace a build in OUT made with other options.")
@click.option("--dry-run", is_flag=True,
              help="Print the plan (windows per class, split, scale, TTE; skips) and write nothing.")
@click.option("--quiet", "-q", is_flag=True,
              help="No progress bars (they are off anyway when stderr is not a terminal).")
@click.option("--allow-empty", is_flag=True, help=f"Exit 0 when a dataset has no samples (default: exit {EXIT_EMPTY}).")
def command(src, out, workers, chunk_frames, resume, overwrite, dry_run, quiet, engine, ray_address, num_tasks,
            task_index, staging, keep_going, allow_empty, **options) -> None:
    """Build WebDataset shards of ROI clips, optical flow and lane-change labels.

    SRC are drive, record or root folders of PREVENTION drives, local or at a URL (s3://, gs://,
    file://; videos are fetched by the workers into OUT/.work/inputs). Every drive is decoded once
    for all requested ROI scales and TTEs; OUT gets one dataset per (scale, TTE) under
    OUT/roi-x{k}/tte-{t}/ and OUT/build.json.

    OUT may be an object store URL (s3://bucket/prefix, gs://...): workers upload their units to
    OUT/.work/ there and the packer each finished shard, manifests and build.json last; --resume
    continues from what is committed at the URL. --staging DIR builds locally, then pushes.

    With --keep-going, a drive that fails for good is dropped, named with its error, and recorded
    as failed_inputs in every manifest and build.json; the exit code is then 3.

    The summary warns about a dataset or split without samples and a split without lane changes;
    a dataset without any sample makes the exit code 4 (--allow-empty: 0).
    """
    from lcprep.build import format_summary
    from lcprep.build.options import BuildOptions
    from lcprep.build.route import run_build
    from lcprep.build.tasks import TaskReport
    from lcprep.pipeline.units import DEFAULT_CHUNK_FRAMES

    config = config_from_options(options)
    unit_engine = None
    if engine == "ray":
        from lcprep.engine.ray import make_ray_engine

        unit_engine = make_ray_engine(ray_address, workers or None)
    elif ray_address:
        raise ConfigError("--ray-address needs --engine ray")
    opts = BuildOptions(
        workers=workers or None,
        resume=resume,
        overwrite=overwrite,
        dry_run=dry_run,
        chunk_frames=chunk_frames or DEFAULT_CHUNK_FRAMES,
        progress=not quiet,
        engine=unit_engine,
        keep_going=keep_going,
        staging=staging,
        num_tasks=num_tasks,
        task_index=task_index,
    )
    try:
        report = run_build(list(src), out, config, opts)
    finally:
        if unit_engine is not None:
            unit_engine.close()  # the local Ray this build started, and its reaper
    if isinstance(report, TaskReport):
        from lcprep.cli.merge import echo_task

        echo_task(report, out)
        return
    for line in report.warnings:
        click.echo(f"lcprep: warning: {line}", err=True)
    if dry_run:
        click.echo(report.plan_text)
        return
    click.echo(format_summary(report))
    if report.pushed is not None:
        pushed = report.pushed
        click.echo(f"pushed to {out}: {len(pushed.copied)} files, {len(pushed.skipped)} already there")
    empty = report.empty_datasets()
    if empty and not allow_empty:
        click.echo(f"lcprep: error: {', '.join(empty)}: no samples written; check --tte, --horizon and the "
                   "skip columns above, or pass --allow-empty", err=True)
        raise SystemExit(EXIT_EMPTY)
    if report.failed_inputs:
        for f in report.failed_inputs:
            click.echo(f"lcprep: failed drive {f['drive']}: {f['error']}", err=True)
        click.echo(
            f"lcprep: {len(report.failed_inputs)} drive(s) failed and were left out; "
            "the datasets hold the other drives (failed_inputs in build.json)",
            err=True,
        )
        raise SystemExit(EXIT_FAILED_INPUTS)
