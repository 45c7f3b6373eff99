"""`lcprep preview`: a contact-sheet PNG of one sample, or one annotated drive frame."""

from __future__ import annotations

from pathlib import Path

import click

from lcprep.clikit import MAX_FRAME, MAX_OFFSET, MAX_SIZE, FloatIn, IntIn, OutPath, RoiOption
from lcprep.errors import ConfigError
from lcprep.mcap.flowviz import DEFAULT_MAX_MAGNITUDE

EPILOG = """\b
Examples:
  lcprep preview demo/shards/roi-x3/tte-20 r1d1-v000003-e000151-f000131 --out sample.png
  lcprep preview demo/shards KEY --out small.png --tile 56
  lcprep preview demo/drives/RECORD1/DRIVE1 --frame 140 --out frame.png --roi x3
"""


@click.command(epilog=EPILOG, short_help="Write a PNG of one sample (contact sheet) or one drive frame.")
@click.argument("source", type=click.Path(path_type=Path))
@click.argument("key", required=False)
@click.option("--out", "out", required=True, type=OutPath(folder=False, path_type=Path),
              help="PNG file to write.")
@click.option("--frame", type=IntIn(0, MAX_FRAME), help="Drive: the label frame to draw.")
@click.option("--roi", "roi", type=RoiOption(), default="x3", show_default=True,
              help="Drive: ROI scale drawn (x1..x4).")
@click.option("--frame-offset", type=IntIn(-MAX_OFFSET, MAX_OFFSET), default=0, show_default=True,
              help="Drive: video frame = label frame + offset.")
@click.option("--undistort", type=click.Choice(["auto", "on", "off"]), default="auto", show_default=True,
              help="Drive: lens undistortion of the frames (auto decides from the data, as build).")
@click.option("--columns", type=IntIn(1, 1000), default=10, show_default=True, help="Sample: tiles per row.")
@click.option("--tile", type=IntIn(8, MAX_SIZE), help="Sample: tile side in pixels (default: the stored size).")
@click.option("--flow-scale", type=FloatIn(min=0.0, min_open=True, max=MAX_SIZE), default=DEFAULT_MAX_MAGNITUDE,
              show_default=True,
              help="Sample: flow magnitude (px/frame) shown at full brightness.")
def command(source: Path, key, out: Path, frame, roi, frame_offset, undistort, columns, tile,
            flow_scale) -> None:
    """Draw KEY of the dataset SOURCE (RGB frames over their flow, with a header), or, when SOURCE
    is a drive, its frame --frame with every vehicle's contour, box, ROI square and id."""
    from lcprep.datasets.preview import write_png
    from lcprep.mcap.dataset import is_dataset_path

    if columns < 1 or (tile is not None and tile < 8):
        raise ConfigError("--columns must be >= 1 and --tile >= 8")
    if is_dataset_path(source):
        if key is None:
            raise ConfigError(f"{source} is a dataset: give the KEY of the sample to preview")
        if frame is not None:
            raise ConfigError("--frame applies to drives; give a drive folder")
        from lcprep.datasets.preview import sample_sheet
        from lcprep.mcap.dataset import decode_entry, iter_raw, open_dataset, select

        ds = open_dataset(source)
        ((_, raw),) = list(iter_raw(ds, select(ds, keys=[key])))
        sheet = sample_sheet(decode_entry(ds, raw), columns=columns, tile=tile, flow_scale=flow_scale)
        write_png(out, sheet)
        click.echo(f"wrote {out}: {key} ({sheet.shape[1]}x{sheet.shape[0]})")
        return
    if key is not None:
        raise ConfigError(f"{source} is not a dataset (no manifest.json or build.json); "
                          "for a drive use --frame F")
    if frame is None:
        raise ConfigError("give --frame F to preview a drive frame")
    from lcprep.datasets.preview import drive_frame_image
    from lcprep.mcap.drive import resolve_range
    from lcprep.prevention import decide_undistort_drives, open_drive, read_frame

    drive = open_drive(source, frame_offset=frame_offset)
    resolve_range(drive, frame, frame)  # a clear error for a frame outside the video
    (decision,) = decide_undistort_drives([drive], undistort)  # an undecided drive: by its record
    img = drive_frame_image(drive, frame, read_frame(drive, frame, undistort=decision.apply),
                            roi)
    write_png(out, img)
    state = "undistorted" if decision.apply else "as decoded"
    click.echo(f"wrote {out}: {drive.name} frame {frame} ({img.shape[1]}x{img.shape[0]}, {state})")
