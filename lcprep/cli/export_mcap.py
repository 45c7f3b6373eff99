"""`lcprep export-mcap`: a drive or dataset samples -> one MCAP file for Foxglove."""

from __future__ import annotations

from pathlib import Path

import click

from lcprep.clikit import (
    MAX_COUNT,
    MAX_FRAME,
    MAX_OFFSET,
    MAX_SIZE,
    FloatIn,
    IntIn,
    OutPath,
    RoiOption,
)
from lcprep.errors import ConfigError
from lcprep.mcap.flowviz import DEFAULT_MAX_MAGNITUDE
from lcprep.mcap.timeline import CLOCKS

EPILOG = """\b
Examples:
  lcprep export-mcap demo/drives/RECORD1/DRIVE1 --out demo/r1d1.mcap --start 0 --end 199 --roi x3
  lcprep export-mcap demo/shards/roi-x3/tte-20 --out demo/samples.mcap --class LLC --limit 5
  lcprep export-mcap demo/shards --out one.mcap --keys r1d1-v000003-e000151-f000131
\b
Open the file in Foxglove (app.foxglove.dev or the desktop app): Open local file; see
docs/inspect.md for the panels and topics.
"""


def _keys(values: tuple[str, ...]) -> list[str]:
    return [k for v in values for k in v.replace(",", " ").split() if k]


@click.command(epilog=EPILOG, short_help="Export a drive or dataset samples to MCAP for Foxglove.")
@click.argument("source", type=click.Path(path_type=Path))
@click.option("--out", "out", required=True, type=OutPath(folder=False, path_type=Path),
              help="MCAP file to write (appears only when complete).")
@click.option("--start", type=IntIn(0, MAX_FRAME), help="Drive: first label frame (default: first of the video).")
@click.option("--end", type=IntIn(0, MAX_FRAME), help="Drive: last label frame, inclusive (default: last).")
@click.option("--roi", "roi", type=RoiOption(), default="x3", show_default=True,
              help="Drive: ROI scale drawn around each vehicle (x1..x4).")
@click.option("--clock", type=click.Choice(CLOCKS), default="auto", show_default=True,
              help="Drive: log times from the frame index at 10 Hz, or the camera log's t_0.")
@click.option("--frame-offset", type=IntIn(-MAX_OFFSET, MAX_OFFSET), default=0, show_default=True,
              help="Drive: video frame = label frame + offset.")
@click.option("--undistort", type=click.Choice(["auto", "on", "off"]), default="auto", show_default=True,
              help="Drive: lens undistortion of the frames (auto decides from the data, as build).")
@click.option("--keys", multiple=True, help="Dataset: sample keys (repeat, or comma-separated).")
@click.option("--limit", type=IntIn(1, MAX_COUNT), help="Dataset: the first N samples (in key order).")
@click.option("--class", "class_name", help="Dataset: only samples of this class (NLC/LLC/RLC).")
@click.option("--flow-scale", type=FloatIn(min=0.0, min_open=True, max=MAX_SIZE), default=DEFAULT_MAX_MAGNITUDE,
              show_default=True,
              help="Dataset: flow magnitude (px/frame) shown at full brightness, for every frame.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def command(source: Path, out: Path, start, end, roi, clock, frame_offset, undistort, keys, limit,
            class_name, flow_scale, quiet) -> None:
    """Write SOURCE (a drive folder, a dataset folder or a build root) as an MCAP file.

    A drive gives /camera/image, /camera/annotations (contours, boxes, ROI squares, track ids,
    lane changes), /events and /events/lane_change. A dataset gives, per sample on its own stretch
    of the timeline, /sample/rgb, /sample/annotations, /sample/flow, /sample/label and /events.
    """
    from lcprep.mcap.dataset import is_dataset_path

    keys_list = _keys(keys)
    if is_dataset_path(source):
        drive_opts = {"--start": start, "--end": end, "--frame-offset": frame_offset or None,
                      "--undistort": None if undistort == "auto" else undistort}
        given = [k for k, v in drive_opts.items() if v is not None]
        if given:
            raise ConfigError(f"{', '.join(given)} apply to drives; {source} is a dataset")
        from lcprep.mcap.dataset import open_dataset, select
        from lcprep.mcap.samples import export_samples

        ds = open_dataset(source)
        entries = select(ds, keys_list, limit, class_name)
        res = export_samples(ds, entries, out, flow_scale=flow_scale, progress=not quiet)
        click.echo(f"wrote {out}: {len(res.keys)} samples of {ds.name} "
                   f"({out.stat().st_size / 1e6:.1f} MB)")
        return
    if keys_list or limit is not None or class_name is not None:
        raise ConfigError(f"--keys/--limit/--class apply to datasets; {source} is not one "
                          "(no manifest.json or build.json)")
    from lcprep.mcap.drive import export_drive, resolve_range
    from lcprep.prevention import decide_undistort_drives, open_drive
    from lcprep.prevention.undistort import format_decision

    drive = open_drive(source, frame_offset=frame_offset)
    scale = roi
    resolve_range(drive, start, end)  # a bad range is refused before any frame is decoded
    (decision,) = decide_undistort_drives([drive], undistort)  # an undecided drive: by its record
    res = export_drive(drive, out, start=start, end=end, roi_scale=scale, clock=clock,
                       progress=not quiet, undistort=decision.apply)
    bad = f", {len(res.unreadable)} unreadable frames skipped" if res.unreadable else ""
    click.echo(f"wrote {out}: {drive.name} frames {res.first}..{res.last}, {res.images} images, "
               f"{res.events} event marks{bad} ({out.stat().st_size / 1e6:.1f} MB)")
    click.echo(f"undistort {drive.name}: {format_decision(decision.to_dict())}")
