"""Finished datasets: ``check`` (one dataset against everything its manifest promises), ``verify``
(a build root and its pins), ``stats`` (the class tables), ``share`` (push and pull of datasets,
a build staged locally then published), ``preview`` (sample sheets and drive frames as PNG)."""

from .check import Finding, Report, verify_dataset
from .preview import drive_frame_image, sample_sheet
from .share import TransferReport, local_copy, publish, pull, push, staging_for
from .stats import collect, format_table, table
from .verify import verify

__all__ = [
    "Finding",
    "Report",
    "TransferReport",
    "collect",
    "drive_frame_image",
    "format_table",
    "local_copy",
    "publish",
    "pull",
    "push",
    "sample_sheet",
    "staging_for",
    "table",
    "verify",
    "verify_dataset",
]
