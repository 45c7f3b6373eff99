"""`lcprep info DRIVE`: what a drive holds and what is wrong with it."""

from __future__ import annotations

import json
import sys

import click
from tqdm import tqdm

from lcprep.clikit import MAX_OFFSET, IntIn
from lcprep.prevention import (
    NEGATIVE_ID_POLICIES,
    VEHICLE_CATEGORIES,
    decide_undistort,
    decide_undistort_drives,
    find_drives,
    open_drive,
)
from lcprep.prevention.summary import format_summary, summarize


@click.command(name="info")
@click.argument("drive", type=click.Path(path_type=str))
@click.option("--json", "as_json", is_flag=True, help="Print one stable JSON document.")
@click.option(
    "--frame-offset",
    type=IntIn(-MAX_OFFSET, MAX_OFFSET),
    default=0,
    show_default=True,
    help="Video frame = label frame + offset.",
)
@click.option(
    "--negative-ids",
    type=click.Choice(NEGATIVE_ID_POLICIES),
    default="abs",
    show_default=True,
    help="Negative track ids: fold with abs(), drop the rows, or keep them as their own tracks.",
)
@click.option(
    "--all-categories", is_flag=True, help="Build tracks of every category, not only vehicles."
)
@click.option(
    "--undistort",
    type=click.Choice(("auto", "on", "off")),
    default="auto",
    show_default=True,
    help="Report whether frames would be undistorted (auto scores contours against edges of "
    "sampled frames, as decoded and undistorted).",
)
@click.option("--count-frames", is_flag=True, help="Decode the mp4 to count frames exactly (slow).")
@click.option(
    "--no-video",
    is_flag=True,
    help="Do not open the video, which may then be absent (no checks against its end).",
)
def command(
    drive: str,
    as_json: bool,
    frame_offset: int,
    negative_ids: str,
    all_categories: bool,
    undistort: str,
    count_frames: bool,
    no_video: bool,
) -> None:
    """Summarise PREVENTION drive(s): frames, duration, resolution, tracks, detections, events per
    type, blinker use, skipped rows and consistency problems with counts.

    DRIVE is a drive folder (RECORDr/DRIVEd), a record folder or a root holding records; each
    drive gets its own block.

    \b
    Example:
      lcprep info demo/drives/RECORD1/DRIVE1
      lcprep info demo/drives --json > drives.json
    """
    files = find_drives(drive, require_video=not no_video)
    opened, decisions = [], []
    for f in tqdm(files, desc="drives", unit="drive", file=sys.stderr, disable=True if len(files) < 2 else None):
        d = open_drive(
            f,
            frame_offset=frame_offset,
            negative_ids=negative_ids,
            categories=None if all_categories else VEHICLE_CATEGORIES,
            probe_video=not no_video,
            count_frames=count_frames,
        )
        opened.append(d)
        decisions.append(None if no_video else decide_undistort(d, undistort))
    if not no_video:  # as the build does: an undecided drive takes its record's pooled evidence
        decisions = decide_undistort_drives(opened, undistort, decisions=decisions)
    summaries = [summarize(d, dec) for d, dec in zip(opened, decisions, strict=True)]
    if as_json:
        click.echo(json.dumps({"drives": summaries}, indent=2, sort_keys=False))
    else:
        click.echo("\n\n".join(format_summary(s) for s in summaries))
