"""What an online predictor sees of a drive: every window it would read, cut and extracted exactly
as a build of the same config cuts its samples (``lctrain predict`` is the user).

The public entry for "cut and extract the windows of a drive for a recipe": the planner's sweep
(:func:`lcprep.pipeline.plan.sweep_drive`: every track, every frame on the stride) and the
extractor over the drive's frames, with the config's ROI size limit, ROI anchor, box mark and
undistortion, so a window the build would skip is skipped here too.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from lcprep.config import BuildConfig
from lcprep.pipeline.extract import Extracted, ExtractStats, Failed, extract, max_roi_side
from lcprep.pipeline.flow import flow_function
from lcprep.pipeline.windows import Window
from lcprep.prevention.model import Drive


def extract_windows(
    drive: Drive, windows: Sequence[Window], config: BuildConfig, scale: int, stats: ExtractStats | None = None,
    *, undistort: bool | None = None, flow: bool = True,
) -> Iterator[Extracted | Failed]:
    """The windows of a parsed drive at ROI scale ``scale``, extracted as a build of ``config`` does
    (one sequential decode over the frames they span), in the order windows finish. ``stats`` is
    filled while the iterator is consumed. ``undistort``: the drive's decision when the caller has
    made it already (None: decided here). ``flow`` False: no flow is computed (a reader that reads
    none; each field then holds the zero field's codes, ``lcprep.pipeline.extract``)."""
    from lcprep.prevention import decide_undistort, drive_region_undistorter

    # The build's own per-drive rule (its config's --undistort mode): a raw drive is cut from
    # undistorted frames, as a build's samples are; only the pixels the crops read.
    if undistort is None:
        undistort = decide_undistort(drive, config.undistort).apply
    if not windows:
        return iter(())
    start = min(w.first for w in windows)
    stop = max(w.last for w in windows) + 1
    return _extract_counted(drive, start, stop, stats, windows, (scale,), config.size,
                            flow_function(config.flow) if flow else None,
                            config.flow.bound, stats, max_side=max_roi_side(drive.width, drive.height),
                            roi_anchor=config.roi_anchor, mark=config.mark_target,
                            undistort=drive_region_undistorter(drive, config.undistort_interp) if undistort else None)


def _extract_counted(drive: Drive, start: int, stop: int, stats: ExtractStats | None, *args,
                     **kwargs) -> Iterator[Extracted | Failed]:
    """``extract`` over the drive's frames start..stop-1, with libav's lines kept off the terminal
    and counted into ``stats.decoder_errors`` as the frames are consumed."""
    from lcprep.prevention import iter_frames
    from lcprep.prevention.avlog import AvLog

    avlog = AvLog(str(drive.files.video))
    try:
        yield from extract(iter_frames(drive, start, stop, avlog=avlog), *args, **kwargs)
    finally:
        if stats is not None:
            stats.decoder_errors += avlog.errors
        avlog.close()
