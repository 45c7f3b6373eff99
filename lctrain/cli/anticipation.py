"""`lctrain anticipation`: how early a predictions table anticipates the labelled lane changes."""

from __future__ import annotations

import click

from lcprep.clikit import MAX_TTE, FloatIn, OutPath


@click.command("anticipation", short_help="How early predictions anticipate lane changes.")
@click.argument("predictions", type=click.Path(exists=True))
@click.argument("drives", nargs=-1, required=True, metavar="DRIVE_OR_ROOT...")
@click.option("--out", required=True, type=OutPath(),
              help="Folder for report.json, report.md and the two curves (PNG).")
@click.option("--lookahead", type=FloatIn(min=0, min_open=True, max=MAX_TTE / 10), default=4.0, show_default=True,
              help="Seconds before the event frame fe an episode may start to anticipate it.")
@click.option("--threshold", type=FloatIn(min=0, max=1, min_open=True), default=None,
              help="Rows are LLC/RLC when p >= T (default: argmax).")
def command(predictions, drives, out, lookahead, threshold) -> None:
    """Evaluate PREDICTIONS (a predictions.parquet, or the folder of `lctrain predict`) against the
    lane_changes.txt of the drives: recall, anticipation time, wrong direction, false alarms/hour.

    Any table with the columns drive, track_id, frame, p_NLC, p_LLC, p_RLC will do, so models
    trained elsewhere can be measured the same way.

    \b
    Example:
      lctrain anticipation demo/pred demo/drives/RECORD1/DRIVE1 --out demo/pred/anticipation
    """
    from lctrain.anticipation.report import run, summary_line

    rep = run(predictions, list(drives), out, lookahead, threshold)
    click.echo(summary_line(rep))
