"""Anticipation: episodes of a prediction table scored against the labelled lane changes, and the
report (`lctrain anticipation`) written from them."""

from .report import run, summary_line
from .score import (
    CLASSES,
    COLUMNS,
    PROB_COLUMNS,
    Evaluation,
    Event,
    Predictions,
    episodes,
    evaluate,
    events_of,
    read_predictions,
    row_classes,
)

__all__ = [
    "CLASSES",
    "COLUMNS",
    "Evaluation",
    "Event",
    "PROB_COLUMNS",
    "Predictions",
    "episodes",
    "evaluate",
    "events_of",
    "read_predictions",
    "row_classes",
    "run",
    "summary_line",
]
