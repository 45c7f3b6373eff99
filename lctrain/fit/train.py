"""`lctrain fit`: train a model kind on a dataset, epoch by epoch, with exact resume.

Per epoch: train every part on the training split (the disjoint streams each with their own
loss and optimiser), evaluate the fused prediction on the validation split, append the epoch to
metrics.jsonl, write last.pt (and best.pt when validation macro-F1 improves). At the end the best
checkpoint is evaluated again into report.json, confusion.png and curves.png.

Determinism: weights are initialised from --seed; shard/sample order and augmentation depend on
(seed, epoch, sample key) only, dropout on (seed, epoch, rank); so resuming after epoch k gives the
same weights as an uninterrupted run (same device, same --workers and number of processes).
"""

from __future__ import annotations

import json
import logging
import random
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel as DDP
from tqdm import tqdm

from lcprep.errors import ConfigError, IntegrityError
from lcprep.io import atomic_write_bytes
from lctrain.data.manifest import DatasetInfo, load_verified
from lctrain.data.stream import ShardStream, batches_per_epoch, make_loader
from lctrain.data.transforms import ModelInputs
from lctrain.models.bundle import (
    build_parts,
    fused_probs,
    load_weights,
    part_logits,
    part_loss,
    scored_logits,
)

from . import checkpoint, report, tblog
from .config import FitConfig, from_record, lr_factor, record, resume_conflicts
from .device import resolve_device
from .distributed import Dist, all_sum, barrier, setup, teardown
from .evaluate import autocast, confusion, confusion_and_loss, eval_stream, to_device
from .metrics import confusion_matrix, majority_baseline, summarise
from .options import FitOptions
from .state import TrainingState

log = logging.getLogger(__name__)


def class_weights(counts: list[int]) -> list[float]:
    """Inverse frequency N / (K n_c); a class absent from training gets weight 0."""
    n, k = sum(counts), len(counts)
    return [n / (k * c) if c else 0.0 for c in counts]


def init_from(parts: dict[str, nn.Module], path: str, model: str) -> str:
    """Load weights from another run's checkpoint (its optimiser state and epochs are not taken):
    of the same model, every part (a TTE curriculum: the TTE-0 run's weights start the TTE-20 run);
    for ``model`` fused, a run of its clip net or of trajectory starts that branch (a late fusion
    of experts trained alone)."""
    state = checkpoint.load(path)
    source = FitConfig.from_dict(state["config"]).model
    if source == model:
        for n, m in parts.items():
            checkpoint.restore_into(m, state["parts"].get(n), f"model part {n!r} (--init-from {path})")
        return f"weights from {path} (epoch {int(state['epoch'])})"
    fused = parts.get("fused")
    branch = {"trajectory": "trajectory", getattr(fused, "visual_kind", None): "visual"}.get(source)
    if fused is None or branch is None:
        raise ConfigError(f"--init-from {path}: a {source} run cannot start a {model} run (the same model, "
                          f"or for fused its clip net's or trajectory's)")
    checkpoint.restore_into(getattr(fused, branch), state["parts"].get(source),
                            f"the fused model's {branch} branch (--init-from {path})")
    return f"{branch} branch from {path} (epoch {int(state['epoch'])})"


def make_optimizer(cfg: FitConfig, params) -> torch.optim.Optimizer:
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _write_history(history: list[dict], path: Path) -> None:
    # Rewritten whole each epoch so a resumed run never duplicates or loses lines.
    data = "".join(json.dumps(h, sort_keys=True) + "\n" for h in history).encode()
    atomic_write_bytes(path, data, durable=False)


class Trainer:
    def __init__(self, cfg: FitConfig, opts: FitOptions, info: DatasetInfo, device: torch.device, d: Dist):
        self.cfg, self.opts, self.info, self.device, self.d = cfg, opts, info, device, d
        self.classes = info.classes
        self.train_counts = info.counts("train")
        # What always answering the training split's majority class scores on the validation split
        # (drawn on curves.png beside the model's scores).
        val = info.counts("val")
        self.val_baseline = majority_baseline(self.train_counts, np.diag(val), self.classes) if any(val) else None
        _seed_all(cfg.seed)
        self.parts = build_parts(cfg.model_config(len(self.classes), info.size))
        self.notes = load_weights(self.parts, cfg.pretrained()) if not opts.resume else []
        if not opts.resume:
            self.notes += [init_from(self.parts, path, cfg.model) for path in cfg.init_from]
        for m in self.parts.values():
            m.to(device)
        self.optimizers = {n: make_optimizer(cfg, m.parameters()) for n, m in self.parts.items()}
        use_amp = opts.amp and device.type == "cuda"
        self.scalers = {n: torch.amp.GradScaler("cuda", enabled=use_amp) for n in self.parts}
        self.wrapped: dict[str, nn.Module] = {
            n: (DDP(m, device_ids=[device.index] if device.type == "cuda" else None) if d.enabled else m)
            for n, m in self.parts.items()
        }
        w = class_weights(self.train_counts) if cfg.class_weights == "auto" else None
        self.loss_weight = torch.tensor(w, dtype=torch.float32, device=device) if w else None
        self.train_stream = ShardStream(
            info, "train", ModelInputs(cfg.input_spec(train=True)), seed=cfg.seed,
            shuffle=True, shuffle_buffer=cfg.shuffle_buffer, rank=d.rank, world_size=d.world_size,
            decoded_cache=opts.decoded_cache, skip_bad=opts.skip_bad_samples,
        )
        self.val_stream, self.val_workers = eval_stream(info, "val", cfg, opts, d)
        self.history: list[dict] = []
        self.best = -1.0
        self.start_epoch = 0

    # -- state ---------------------------------------------------------------------------------
    def state(self, epoch: int) -> dict:
        return {
            "epoch": epoch + 1,  # epochs completed
            "config": record(self.cfg, self.opts),
            "classes": list(self.classes),
            "input_size": self.info.size,
            "train_counts": self.train_counts,
            "dataset": self.info.name,
            "manifest_sha256": self.info.sha256,
            "dataset_manifest": self.info.doc,  # what `lctrain predict` makes its inputs from
            "parts": {n: m.state_dict() for n, m in self.parts.items()},
            "optimizers": {n: o.state_dict() for n, o in self.optimizers.items()},
            "scalers": {n: s.state_dict() for n, s in self.scalers.items()},
            "history": self.history,
            "best_macro_f1": self.best,
            "rng": checkpoint.rng_state(),
            "notes": self.notes,
            "versions": report.versions(),
        }

    def restore(self, state: TrainingState) -> None:
        if state.manifest_sha256 != self.info.sha256:
            raise IntegrityError(
                f"the checkpoint was trained on a dataset whose manifest sha256 is {state.manifest_sha256[:12]}..., "
                f"this dataset's is {self.info.sha256[:12]}...: resume on the same dataset"
            )
        for n, m in self.parts.items():
            checkpoint.restore_into(m, state.part_state("parts", n), f"model part {n!r}")
            checkpoint.restore_into(self.optimizers[n], state.part_state("optimizers", n), f"the {n!r} optimiser")
            checkpoint.restore_into(self.scalers[n], state.part_state("scalers", n), f"the {n!r} AMP scaler")
        self.history = state.history
        self.best = state.best_macro_f1
        self.start_epoch = state.epoch
        self.notes = state.notes
        checkpoint.set_rng_state(state.rng)

    # -- one epoch -----------------------------------------------------------------------------
    def train_epoch(self, epoch: int) -> dict:
        cfg, opts, dev = self.cfg, self.opts, self.device
        # Dropout (and DataLoader worker seeds) draw from torch's RNG: reseeding it per (seed,
        # epoch, rank) makes every epoch reproducible on its own, so a resumed run (DDP included)
        # repeats exactly what an uninterrupted one does. Masks differ between ranks.
        torch.manual_seed(cfg.seed * 1_000_003 + epoch * 1009 + self.d.rank + 1)
        self.train_stream.set_epoch(epoch)
        for m in self.parts.values():
            m.train()
        loader = make_loader(self.train_stream, cfg.batch_size, opts.workers)
        total = batches_per_epoch(self.train_stream, cfg.batch_size, opts.workers)
        k = len(self.classes)
        sums = {n: torch.zeros((), dtype=torch.float64) for n in self.parts}
        seen = torch.zeros((), dtype=torch.float64)
        cm = np.zeros((k, k), dtype=np.int64)
        bar = tqdm(loader, total=total, desc=f"epoch {epoch + 1}/{cfg.epochs}", file=sys.stderr,
                   disable=None if (opts.progress and self.d.is_main) else True)
        with self._join():
            for step, batch in enumerate(bar):
                # The rate is a pure function of the run's progress (no scheduler state), so a
                # resumed run sets the same rates as an uninterrupted one.
                lr = cfg.lr * lr_factor(cfg.lr_schedule, (epoch + step / max(total, 1)) / cfg.epochs)
                for opt in self.optimizers.values():
                    for group in opt.param_groups:
                        group["lr"] = lr
                batch = to_device(batch, dev)
                labels = batch["label"]
                logits_all: list[torch.Tensor] = []
                for n, m in self.wrapped.items():
                    with autocast(dev, opts.amp):
                        logits = part_logits(n, m, batch)
                    loss = part_loss(n, logits, labels, self.loss_weight, cfg.appearance_loss_weight)
                    opt = self.optimizers[n]
                    opt.zero_grad(set_to_none=True)
                    self.scalers[n].scale(loss).backward()
                    self.scalers[n].step(opt)
                    self.scalers[n].update()
                    sums[n] += float(loss.detach()) * labels.shape[0]
                    logits_all += [x.detach() for x in scored_logits(n, logits)]
                seen += labels.shape[0]
                pred = fused_probs(logits_all).argmax(1).cpu().numpy()
                cm += confusion_matrix(labels.cpu().numpy(), pred, k)
                bar.set_postfix(loss=f"{sum(float(s) for s in sums.values()) / float(seen):.3f}")
        totals = all_sum(torch.stack([seen, *sums.values()]).to(self._reduce_device()), self.d).cpu()
        cm = all_sum(torch.from_numpy(cm).to(self._reduce_device()), self.d).cpu().numpy()
        n_seen = float(totals[0])
        out = {"samples": int(n_seen), "loss": float(totals[1:].sum() / max(n_seen, 1))}
        if opts.skip_bad_samples:  # every sample is read once per epoch: the rest were skipped
            out["skipped_bad_samples"] = self.info.split_samples("train") - int(n_seen)
        if len(self.parts) > 1:
            out["loss_parts"] = {n: float(totals[i + 1] / max(n_seen, 1)) for i, n in enumerate(self.parts)}
        s = summarise(cm, self.classes)
        out.update({key: s[key] for key in ("accuracy", "balanced_accuracy", "macro_f1")})
        return out

    def _reduce_device(self) -> torch.device:
        return self.device if self.d.enabled and self.device.type == "cuda" else torch.device("cpu")

    def _join(self):
        if not self.d.enabled:
            from contextlib import nullcontext

            return nullcontext()
        from torch.distributed.algorithms.join import Join

        # Ranks may hold different numbers of samples (whole shards per reader): Join shadows
        # the collectives of ranks that ran out, so every sample is still used exactly once.
        return Join(list(self.wrapped.values()))

    def validate(self) -> dict | None:
        if self.val_stream is None and not self.info.has_split("val"):
            return None
        cm, loss = confusion_and_loss(self.parts, self.val_stream, self.val_workers, self.cfg, self.opts, self.device,
                                      self.d, len(self.classes), desc="val", loss_weight=self.loss_weight)
        s = summarise(cm, self.classes)
        extra = ({"skipped_bad_samples": self.info.split_samples("val") - int(s["samples"])}
                 if self.opts.skip_bad_samples else {})
        return {key: s[key] for key in ("samples", "accuracy", "balanced_accuracy", "macro_f1")} | {
            "loss": loss, "confusion_matrix": s["confusion_matrix"]
        } | extra


def fit(cfg: FitConfig, opts: FitOptions) -> dict:
    """Train ``cfg`` as ``opts`` say; returns the final report (also written under opts.out; the
    command line prints its table)."""
    device = resolve_device(opts.device)
    d = setup(device)
    if device.type == "cuda" and d.enabled:
        device = torch.device("cuda", d.local_rank)
        torch.cuda.set_device(device)
    try:
        return _fit(cfg, opts, device, d)
    finally:
        teardown(d)


def _fit(cfg: FitConfig, opts: FitOptions, device: torch.device, d: Dist) -> dict:
    out = Path(opts.out)
    if opts.tensorboard:
        tblog.require()
    info = load_verified(opts.dataset, opts.cache)
    log.debug("dataset %s: %d train / %d val samples in %d shards; device %s, %d process(es)", info.name,
              info.split_samples("train"), info.split_samples("val"), len(info.shards), device, d.world_size)
    if not info.has_split("train"):
        raise ConfigError(f"{opts.dataset}: the manifest lists no training samples")
    cfg.input_spec(True).validate(info.horizon)
    last = out / "last.pt"
    saved = None
    if opts.resume:
        saved = TrainingState.load(last)
        conflicts = resume_conflicts(from_record(saved.config_dict), (cfg, opts))
        if conflicts:
            raise ConfigError(f"--resume: {last} was trained with different {', '.join(conflicts)}; use "
                              "the same options")
    elif last.exists():
        raise ConfigError(f"{out} already holds a run (last.pt): pass --resume to continue it or choose another --out")
    if d.is_main:
        out.mkdir(parents=True, exist_ok=True)
    barrier(d)
    trainer = Trainer(cfg, opts, info, device, d)
    if saved is not None:
        trainer.restore(saved)
        if trainer.start_epoch >= cfg.epochs and d.is_main:
            log.warning("%s already finished epoch %d; raise --epochs to train more", last, trainer.start_epoch)
    tb = tblog.open_writer(out) if opts.tensorboard and d.is_main else None
    try:
        _epochs(cfg, trainer, d, out, last, tb)
    finally:
        if tb is not None:
            tb.close()
    return final_report(cfg, opts, info, device, d, out)


def _epochs(cfg: FitConfig, trainer: Trainer, d: Dist, out: Path, last: Path, tb) -> None:
    for epoch in range(trainer.start_epoch, cfg.epochs):
        record = {"epoch": epoch + 1, "train": trainer.train_epoch(epoch), "val": trainer.validate(),
                  "lr": cfg.lr}
        trainer.history.append(record)
        score = record["val"]["macro_f1"] if record["val"] else record["train"]["macro_f1"]
        improved = score > trainer.best
        if improved:
            trainer.best = score
        if d.is_main:
            state = trainer.state(epoch)
            checkpoint.save(last, state)
            if improved:
                checkpoint.keep_as(last, out / "best.pt")
            _write_history(trainer.history, out / "metrics.jsonl")
            if report.plots_available():
                report.write_png(report.curves_png(trainer.history, trainer.val_baseline), out / "curves.png")
            v = record["val"]
            msg = f"epoch {epoch + 1}: train loss {record['train']['loss']:.4f}"
            skipped = record["train"].get("skipped_bad_samples", 0) + (v or {}).get("skipped_bad_samples", 0)
            if skipped:
                msg += f", skipped {skipped} bad sample(s)"
            if v:
                msg += (f", val acc {v['accuracy']:.3f} bal.acc {v['balanced_accuracy']:.3f} "
                        f"macro-F1 {v['macro_f1']:.3f}")
            log.info(msg + (" (best)" if improved else ""))
            if tb is not None:
                tblog.log_epoch(tb, record)
        barrier(d)


def final_report(cfg: FitConfig, opts: FitOptions, info: DatasetInfo, device: torch.device, d: Dist, out: Path) -> dict:
    """Evaluate best.pt on the validation split (the training split when there is none)."""
    best = out / "best.pt"
    state = TrainingState.load(best if best.exists() else out / "last.pt")
    parts = state.parts(device)
    split = "val" if info.has_split("val") else "train"
    stream, workers = eval_stream(info, split, cfg, opts, d)
    cm = confusion(parts, stream, workers, cfg, opts, device, d, len(info.classes), desc=f"report [{split}]")
    rep = report.build_report(cm, info.classes, info.counts("train"), cfg, opts, dataset=info, split=split,
                              checkpoint=str(best), epoch=state.epoch)
    rep["notes"] = state.notes
    if d.is_main:
        report.write(rep, out)
    return rep
