"""TensorBoard scalars of each epoch (``lctrain fit --tensorboard``), from the metrics.jsonl record.

Optional: needs the ``tensorboard`` package (the [tensorboard] extra). metrics.jsonl
stays the record of the run; the event files under RUN/tensorboard/ are a view of it for people
who watch runs in TensorBoard (``tensorboard --logdir runs``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lcprep.errors import needs_extra

# metrics.jsonl keys drawn, per part (train, val)
SCALARS = ("loss", "accuracy", "balanced_accuracy", "macro_f1")


def require() -> None:
    """Fail before training starts when --tensorboard cannot be honoured."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        raise needs_extra("--tensorboard", "tensorboard", "tensorboard") from None


def open_writer(run: str | Path) -> Any:
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(Path(run) / "tensorboard"))


def scalars(record: dict) -> dict[str, float]:
    """``{"loss/train": ..., "macro_f1/val": ..., "lr": ...}`` of one metrics.jsonl line."""
    out: dict[str, float] = {}
    for part in ("train", "val"):
        values = record.get(part) or {}
        for key in SCALARS:
            if values.get(key) is not None:
                out[f"{key}/{part}"] = float(values[key])
    if record.get("lr") is not None:
        out["lr"] = float(record["lr"])
    return out


def log_epoch(writer: Any, record: dict) -> None:
    for tag, value in scalars(record).items():
        writer.add_scalar(tag, value, global_step=int(record["epoch"]))
    writer.flush()
