"""MCAP export of drives and dataset samples for Foxglove.

``lcprep.mcap.drive.export_drive`` and ``lcprep.mcap.samples.export_samples`` are the entry points;
``lcprep.mcap.overlay`` holds the pure geometry shared with ``lcprep.datasets.preview``. This package is
deliberately empty at import time so ``lcprep.datasets.preview`` can use the overlays without loading protobuf.
"""
