"""lcprep: PREVENTION drives to verified WebDataset shards of lane-change samples. Needs no torch."""

from lcprep._version import __version__

__all__ = ["__version__"]
