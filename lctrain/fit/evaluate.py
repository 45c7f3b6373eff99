"""Evaluation: fused predictions of a model's parts over a split, as a confusion matrix + report."""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from lcprep.errors import ConfigError
from lctrain.data.manifest import DatasetInfo, load_verified
from lctrain.data.stream import ShardStream, batches_per_epoch, make_loader
from lctrain.models.bundle import fused_probs, part_logits, part_loss, scored_logits

from . import report
from .config import FitConfig
from .device import resolve_device
from .distributed import Dist, all_sum
from .metrics import confusion_matrix
from .options import FitOptions
from .state import TrainingState


def to_device(batch: dict, device: torch.device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def autocast(device: torch.device, enabled: bool):
    if enabled and device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.float16)
    return nullcontext()


def eval_stream(info: DatasetInfo, split: str, cfg: FitConfig, opts: FitOptions,
                d: Dist) -> tuple[ShardStream | None, int]:
    """The split's stream for this rank and its worker count. With fewer shards than ranks, rank 0
    reads everything (evaluation has no gradient sync, so uneven ranks are fine)."""
    shards = info.split_shards(split)
    if not shards:
        return None, 0
    if len(shards) >= d.world_size:
        rank, world = d.rank, d.world_size
    elif d.is_main:
        rank, world = 0, 1
    else:
        return None, 0
    stream = ShardStream(info, split, _transform(cfg), shuffle=False, rank=rank, world_size=world, seed=cfg.seed,
                         decoded_cache=opts.decoded_cache, skip_bad=opts.skip_bad_samples)
    workers = min(opts.workers, len(shards) // world)
    return stream, workers


def _transform(cfg: FitConfig):
    from lctrain.data.transforms import ModelInputs

    return ModelInputs(cfg.input_spec(train=False))


def confusion(
    parts: dict[str, nn.Module],
    stream: ShardStream | None,
    workers: int,
    cfg: FitConfig,
    opts: FitOptions,
    device: torch.device,
    d: Dist,
    n_classes: int,
    desc: str = "eval",
    rows: list | None = None,
) -> np.ndarray:
    """Confusion matrix of the fused prediction over the split, summed over ranks."""
    return confusion_and_loss(parts, stream, workers, cfg, opts, device, d, n_classes, desc, rows=rows)[0]


@torch.no_grad()
def confusion_and_loss(
    parts: dict[str, nn.Module],
    stream: ShardStream | None,
    workers: int,
    cfg: FitConfig,
    opts: FitOptions,
    device: torch.device,
    d: Dist,
    n_classes: int,
    desc: str = "eval",
    loss_weight: torch.Tensor | None = None,
    rows: list | None = None,
) -> tuple[np.ndarray, float]:
    """The confusion matrix of the fused prediction and the mean loss per sample (the training
    loss: every part's loss summed, with ``loss_weight`` as in training), summed over ranks."""
    cm = torch.zeros((n_classes, n_classes), dtype=torch.int64)
    sums = torch.zeros(2, dtype=torch.float64)  # loss * samples, samples
    if stream is not None:
        for m in parts.values():
            m.eval()
        loader = make_loader(stream, cfg.batch_size, workers)
        total = batches_per_epoch(stream, cfg.batch_size, workers)
        bar = tqdm(loader, total=total, desc=desc, leave=False, disable=None if (opts.progress and d.is_main) else True)
        for batch in bar:
            batch = to_device(batch, device)
            labels = batch["label"]
            logits: list[torch.Tensor] = []
            with autocast(device, opts.amp):
                for name, m in parts.items():
                    out = part_logits(name, m, batch)
                    sums[0] += float(part_loss(name, out, labels, loss_weight)) * labels.shape[0]
                    logits += scored_logits(name, out)
            sums[1] += labels.shape[0]
            probs = fused_probs(logits).float().cpu().numpy()
            pred = probs.argmax(axis=1)
            if rows is not None:  # (key, label, probabilities) of every sample this rank read
                rows.extend(zip(batch["key"], labels.cpu().numpy().tolist(), probs.tolist(), strict=True))
            cm += torch.from_numpy(confusion_matrix(labels.cpu().numpy(), pred, n_classes))
    where = device if d.enabled and device.type == "cuda" else "cpu"
    cm = all_sum(cm.to(where), d).cpu().numpy()
    sums = all_sum(sums.to(where), d).cpu()
    return cm, float(sums[0] / max(float(sums[1]), 1.0))


def parts_from_checkpoint(state: dict, device: torch.device) -> tuple[FitConfig, dict[str, nn.Module]]:
    """The fit config and model parts of a loaded checkpoint state (TrainingState does the work)."""
    ts = TrainingState(state)
    return ts.config(), ts.parts(device)


def evaluate_checkpoint(
    ckpt: str | Path,
    dataset: str,
    out: str | Path | None = None,
    split: str = "val",
    device: str = "auto",
    workers: int = 2,
    batch_size: int | None = None,
    progress: bool = True,
    cache: str | None = None,
    decoded_cache: str | None = None,
) -> dict:
    """`lctrain eval`: the fit report (metrics, majority baseline, confusion PNG) for any dataset.

    ``out`` None writes to ``default_eval_dir`` (``eval-<dataset>-<split>/`` beside the checkpoint)."""
    dev = resolve_device(device)
    state = TrainingState.load(ckpt)
    cfg, parts = state.config(), state.parts(dev)
    cfg = cfg.with_(batch_size=batch_size or cfg.batch_size)
    opts = state.options().with_(workers=workers, progress=progress, decoded_cache=decoded_cache)
    info = load_verified(dataset, cache)
    if info.horizon < cfg.horizon:
        raise ConfigError(f"{dataset}: stores {info.horizon}-frame windows; the checkpoint was trained on "
                          f"--horizon {cfg.horizon}")
    if not info.has_split(split):
        raise ConfigError(f"{dataset}: has no samples in split {split!r} (splits: "
                          f"{sorted({s.split for s in info.shards})})")
    classes = state.classes or tuple(info.classes)
    stream, w = eval_stream(info, split, cfg, opts, Dist())
    rows: list = []
    cm = confusion(parts, stream, w, cfg, opts, dev, Dist(), len(classes), rows=rows)
    rep = report.build_report(
        cm, classes, state.train_counts or info.counts("train") or info.counts(split), cfg, opts,
        dataset=info, split=split, checkpoint=str(ckpt), epoch=state.epoch,
    )
    folder = Path(out) if out is not None else default_eval_dir(ckpt, info.name, split)
    report.write(rep, folder)
    write_predictions_csv(rows, classes, folder / PREDICTIONS_CSV)
    return rep


PREDICTIONS_CSV = "predictions.csv"


def write_predictions_csv(rows: list, classes: tuple[str, ...], path: Path) -> None:
    """Per-sample predictions, sorted by key: ``key,label,p_NLC,p_LLC,p_RLC`` (9 significant digits)."""
    from lcprep.io import atomic_write_bytes

    head = ",".join(["key", "label", *(f"p_{c}" for c in classes)])
    lines = [head] + [",".join([k, str(int(lab)), *(f"{p:.9g}" for p in probs)])
                      for k, lab, probs in sorted(rows, key=lambda r: r[0])]
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())


def default_eval_dir(ckpt: str | Path, dataset_name: str, split: str) -> Path:
    """``RUN/eval-roi-x3-tte-20-val`` for ``RUN/best.pt``: beside the run's own report, one folder
    per (dataset, split), so evaluating several datasets never overwrites the run's report.json."""
    safe = "".join(c if c.isalnum() or c in "-_." else "-" for c in dataset_name).strip("-.") or "dataset"
    return Path(ckpt).parent / f"eval-{safe}-{split}"
