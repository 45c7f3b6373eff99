"""Training: the fit config (what a fit computes) and options (how it runs), the trainer and
evaluator, checkpoints, reports and metrics, devices, distributed runs and the TensorBoard log."""

from .config import FitConfig, from_record, record, resume_conflicts
from .device import resolve_device
from .evaluate import default_eval_dir, evaluate_checkpoint, parts_from_checkpoint
from .metrics import confusion_matrix, majority_baseline, summarise
from .options import FitOptions
from .report import format_table, versions
from .state import TrainingState
from .train import Trainer, fit

__all__ = [
    "FitConfig",
    "FitOptions",
    "Trainer",
    "TrainingState",
    "confusion_matrix",
    "default_eval_dir",
    "evaluate_checkpoint",
    "fit",
    "from_record",
    "format_table",
    "majority_baseline",
    "parts_from_checkpoint",
    "record",
    "resolve_device",
    "resume_conflicts",
    "summarise",
    "versions",
]
