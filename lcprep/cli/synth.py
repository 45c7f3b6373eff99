"""`lcprep synth OUT`: write synthetic PREVENTION drives (the demo's and the tests' input)."""

from __future__ import annotations

from collections import Counter

import click

from lcprep.clikit import MAX_FRAME, MAX_SEED, FloatIn, IntIn, OutPath
from lcprep.prevention.model import LLC_TYPE, RLC_TYPE


@click.command(name="synth")
@click.argument("out", type=OutPath())
@click.option("--records", type=IntIn(1, 1000), default=1, show_default=True,
              help="Records to write (RECORD1..R).")
@click.option("--drives", type=IntIn(1, 1000), default=2, show_default=True,
              help="Drives per record (DRIVE1..D).")
@click.option("--frames", type=IntIn(1, MAX_FRAME), default=400, show_default=True,
              help="Frames per drive (10 fps).")
@click.option("--seed", type=IntIn(0, MAX_SEED), default=0, show_default=True,
              help="Same seed and options give byte-identical files.")
@click.option("--raw", is_flag=True,
              help="Also write the toolkit layout: video_camera1.raw (8-bit BayerBG) and "
                   "detection_camera1/, logs/ beside processed_data/ (1.15 MB per frame).")
@click.option("--vehicles", type=FloatIn(min=0.5, max=1000), default=8.0, show_default=True,
              help="Traffic density: mean vehicles within detection range, all lanes.")
@click.option("--lc-rate", type=FloatIn(min=0.0, max=1000), default=12.0, show_default=True,
              help="Wanted lane changes per vehicle-minute in view (gaps permitting).")
@click.option("--lanes", type=IntIn(2, 5), default=3, show_default=True,
              help="Lanes of the one-way highway.")
@click.option("--trucks", type=FloatIn(0.0, 1.0), default=0.2, show_default=True,
              help="Share of trucks (category 8) among vehicles.")
@click.option("--distractors", type=FloatIn(0.0, 1.0), default=0.3, show_default=True,
              help="Share of vehicles that blink once while keeping their lane.")
@click.option("--mp4", "mp4", type=click.Choice(("undistorted", "distorted")), default="undistorted",
              show_default=True,
              help="What the mp4 shows: the ideal image the labels live in, or the camera's image "
                   "through the lens (as the raw video always does).")
@click.option("--no-distortion", is_flag=True,
              help="A pinhole camera: zero distortion coefficients (raw and mp4 then agree).")
@click.option("--no-texture", is_flag=True,
              help="Flat-shaded road, verges and rails (no texture moving with the ego).")
@click.option("--odd-rows", is_flag=True,
              help="Add label rows outside the documented values: an event of type 7, one with "
                   "blinker 2, detections repeated under id 0 and under a negative id.")
@click.option("--overwrite", is_flag=True, help="Replace drives that already exist under OUT.")
@click.option("--quiet", is_flag=True, help="No progress bar and no summary.")
def command(out: str, records: int, drives: int, frames: int, seed: int, raw: bool,
            vehicles: float, lc_rate: float, lanes: int, trucks: float, distractors: float,
            mp4: str, no_distortion: bool, no_texture: bool, odd_rows: bool,
            overwrite: bool, quiet: bool) -> None:
    """Write synthetic PREVENTION drives under OUT in the dataset's web layout
    (RECORDr/DRIVEd/video_camera1.mp4 + processed_data/detection_camera1/*.txt), with
    calibration files in RECORDr/. Vehicles on a multi-lane highway change lanes (labelled in
    lane_changes.txt exactly as the dataset writes it) and blink; detections carry contours.

    \b
    Example:
      lcprep synth demo/drives
      lcprep synth /tmp/drives --records 2 --drives 3 --frames 1200 --seed 7 --raw
      lcprep info demo/drives/RECORD1/DRIVE1
    """
    from lcprep.synth import SynthConfig, generate

    extra = {"distortion": (0.0,) * 5} if no_distortion else {}
    cfg = SynthConfig(frames=frames, vehicles=vehicles, lc_rate=lc_rate, lanes=lanes,
                      truck_share=trucks, distractor_prob=distractors,
                      mp4_distorted=mp4 == "distorted", texture=not no_texture, odd_rows=odd_rows,
                      **extra)
    result = generate(out, records=records, drives=drives, frames=frames, seed=seed, raw=raw,
                      config=cfg, overwrite=overwrite, progress=not quiet)
    if quiet:
        return
    total: Counter[int] = Counter()
    for d in result:
        types = Counter(e.type for e in d.events)
        total.update(types)
        click.echo(f"{d.path}: {d.n_frames} frames, {len(d.tracks)} tracks, "
                   f"{types[LLC_TYPE]} LLC, {types[RLC_TYPE]} RLC")
    click.echo(f"{len(result)} drive(s): {total[LLC_TYPE]} LLC, {total[RLC_TYPE]} RLC events")
