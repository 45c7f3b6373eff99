"""What a fit computes (the model, its inputs, the optimiser, augmentation, seed), as opposed to
how it runs (lctrain.fit.options.FitOptions); both are recorded, as one dict, in every checkpoint
and report."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from lcprep.errors import ConfigError
from lctrain.data.transforms import InputSpec
from lctrain.models.bundle import CLIP_MODELS, DEFAULT_DROPOUT, MODELS, ModelConfig, PretrainedSpec
from lctrain.models.cnn_m import INITS
from lctrain.models.multiplier import POOLS
from lctrain.models.video import CLIP_POOLS, FUSIONS, VISUAL_NETS

from .options import FitOptions

# Recorded fields that may change on --resume: the options that leave the computed numbers as
# they are, and epochs (more of them continue the run). The other options (workers: the order
# samples arrive in; AMP; skipping bad samples) and every other config field may not.
RESUME_MAY_CHANGE = frozenset({"dataset", "out", "epochs", "device", "resume", "progress", "cache", "tensorboard",
                               "decoded_cache"})


LR_SCHEDULES = ("constant", "cosine")


def lr_factor(schedule: str, progress: float) -> float:
    """The learning rate's multiplier at ``progress`` (epochs done / epochs, in [0, 1))."""
    return 1.0 if schedule == "constant" else 0.5 * (1.0 + math.cos(math.pi * progress))


@dataclass(frozen=True)
class FitConfig:
    model: str = "disjoint"
    horizon: int = 20
    epochs: int = 10
    batch_size: int = 16
    lr: float = 1e-3  # with AdamW; for SGD, 1e-3 is Simonyan & Zisserman's 1e-2 at batch 256 scaled to batch 16
    # adamw | sgd (momentum). AdamW by measurement: from scratch on a few hundred windows, SGD at
    # lr 1e-3 left the spatial stream at the class prior for 15 epochs and the temporal stream
    # too until epoch ~13, where AdamW at 1e-3 fitted both (docs/training.md, "Optimiser").
    optimizer: str = "adamw"
    # constant | cosine (per step, from lr to 0 over the run: the last epochs settle, where a
    # constant rate leaves a small clip net's validation score swinging by 0.1-0.2 between epochs)
    lr_schedule: str = "constant"
    momentum: float = 0.9
    weight_decay: float = 5e-4
    class_weights: str = "none"  # none | auto (inverse frequency of the training split)
    seed: int = 0
    width: float = 1.0
    resnet_layers: tuple[int, ...] = (3, 4, 6, 3)
    flow_fields: int = 10
    frames: int = 5
    clip_frames: int = 8  # T of the clip models (framepool, r2plus1d, fused): the horizon's last T frames
    fused_visual: str = "framepool"  # the fused model's clip net
    # How fused joins its branches: the clip net's evidence for a lane change added to the
    # trajectory MLP's logits (models/video.evidence_fusion), or the sum of both logits. evidence by
    # the anticipation study (docs/training.md, "seventh recipe"): at TTE 20 about half the
    # lane-change windows show no lit lamp, and a sum let the clip net vote the kinematics down there.
    fusion: str = "evidence"
    # framepool (alone or fused): models/video.CLIP_POOLS; grid-halves by the anticipation study
    # (docs/training.md): where a lamp is lit, and which way the vehicle drifts
    clip_pool: str = "grid-halves"
    # Checkpoints whose weights start this run: one of the same model (a TTE curriculum), or for
    # fused, runs of its branches (its clip net's, trajectory's): a late fusion of trained experts.
    init_from: tuple[str, ...] = ()
    dropout: float | None = None  # None: the model's default (DEFAULT_DROPOUT), recorded resolved
    cnn_init: str = "kaiming"  # kaiming | pytorch: CNN-M's weight initialisation
    st_pool: str = "time-first"  # time-first (official st-resnet) | space-first (Biparva's port)
    appearance_loss_weight: float = 1.0  # multiplier: w CE(appearance) + CE(motion)
    spatial_frame: str = "last"
    flow_scale: float = 1.0
    augment: bool = True
    crop_scale_min: float = 0.8
    max_shift: int = 4
    flip: bool = True
    shuffle_buffer: int = 64
    pretrained_rgb: str | None = None
    pretrained_flow: str | None = None
    flow_from_rgb: bool = False

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"--model {self.model!r}: choose from {', '.join(MODELS)}")
        if self.optimizer not in ("sgd", "adamw"):
            raise ConfigError(f"--optimizer {self.optimizer!r}: choose sgd or adamw")
        if self.class_weights not in ("none", "auto"):
            raise ConfigError(f"--class-weights {self.class_weights!r}: choose none or auto")
        if self.epochs < 1 or self.batch_size < 1:
            raise ConfigError("--epochs and --batch-size must be at least 1")
        if not 0 < self.crop_scale_min <= 1:
            raise ConfigError(f"--crop-scale-min {self.crop_scale_min}: choose a value in (0, 1]")
        if self.max_shift < 0:
            raise ConfigError(f"--max-shift {self.max_shift}: choose 0 or more pixels")
        if self.cnn_init not in INITS:
            raise ConfigError(f"--cnn-init {self.cnn_init!r}: choose from {', '.join(INITS)}")
        if self.st_pool not in POOLS:
            raise ConfigError(f"--st-pool {self.st_pool!r}: choose from {', '.join(POOLS)}")
        if self.appearance_loss_weight < 0:
            raise ConfigError(f"--appearance-loss-weight {self.appearance_loss_weight}: choose 0 or more")
        if self.fused_visual not in VISUAL_NETS:
            raise ConfigError(f"--fused-visual {self.fused_visual!r}: choose from {', '.join(VISUAL_NETS)}")
        if self.fusion not in FUSIONS:
            raise ConfigError(f"--fusion {self.fusion!r}: choose from {', '.join(FUSIONS)}")
        if isinstance(self.init_from, str | None):  # one path, as the Python API took it before
            object.__setattr__(self, "init_from", (self.init_from,) if self.init_from else ())
        if self.lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"--lr-schedule {self.lr_schedule!r}: choose from {', '.join(LR_SCHEDULES)}")
        if self.clip_pool not in CLIP_POOLS:
            raise ConfigError(f"--clip-pool {self.clip_pool!r}: choose from {', '.join(CLIP_POOLS)}")
        if self.model in CLIP_MODELS and self.clip_frames < CLIP_POOLS[self.clip_pool][1]:
            raise ConfigError(f"--clip-pool {self.clip_pool} cuts the clip into {CLIP_POOLS[self.clip_pool][1]} spans: "
                              f"--clip-frames {self.clip_frames} is too few (give more, or --clip-pool grid)")
        if self.clip_frames < 1:
            raise ConfigError("--clip-frames must be at least 1")
        if self.dropout is not None and not 0 <= self.dropout < 1:
            raise ConfigError(f"--dropout {self.dropout}: choose a value in [0, 1)")

    @property
    def dropout_used(self) -> float:
        """--dropout, or the model's default when it was not given (kept None in the config, so
        ``with_(model=...)`` picks the new model's default)."""
        return DEFAULT_DROPOUT[self.model] if self.dropout is None else self.dropout

    def to_dict(self) -> dict:
        """The config's part of the record (lctrain.fit.config.record adds the options)."""
        d = asdict(self)
        d["resnet_layers"] = list(self.resnet_layers)
        d["dropout_used"] = self.dropout_used  # recorded for readers; from_dict ignores it
        # Options of the clip models are recorded only where they act (a run of any other model
        # records the config it did before they existed: same bytes); from_dict fills the defaults.
        if self.model not in CLIP_MODELS:
            del d["clip_frames"], d["fused_visual"]
        elif self.model != "fused":
            del d["fused_visual"]
        if self.model != "fused" or self.fusion == "sum":
            del d["fusion"]  # recorded where it acts, unless sum: a record without it is a run from before it
        if self.model not in CLIP_MODELS or self.clip_pool == "global":
            del d["clip_pool"]  # a run from before --clip-pool: the same bytes
        if self.lr_schedule == "constant":
            del d["lr_schedule"]  # recorded only when used: runs from before it keep their bytes
        if not self.init_from:
            del d["init_from"]
        else:  # one path as a string: the record of a run from before several were allowed
            d["init_from"] = self.init_from[0] if len(self.init_from) == 1 else list(self.init_from)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> FitConfig:
        """The config of a record (a checkpoint's or report's "config"): the options' keys are left out."""
        known = {f.name for f in fields(cls)}
        d = {k: v for k, v in d.items() if k in known}
        if "resnet_layers" in d:
            d["resnet_layers"] = tuple(d["resnet_layers"])
        if "init_from" in d:
            d["init_from"] = (d["init_from"],) if isinstance(d["init_from"], str) else tuple(d["init_from"] or ())
        d.setdefault("clip_pool", "global")  # absent: global (recorded for every other value; runs from before it)
        d.setdefault("fusion", "sum")  # absent: sum (runs from before --fusion, and every run of it)
        return cls(**d)

    def with_(self, **changes) -> FitConfig:
        return replace(self, **changes)

    def model_config(self, num_classes: int = 3, input_size: int = 112) -> ModelConfig:
        return ModelConfig(
            self.model, num_classes, self.flow_fields, self.width, tuple(self.resnet_layers), self.dropout_used,
            input_size=input_size, horizon=self.horizon, cnn_init=self.cnn_init, st_pool=self.st_pool,
            appearance_loss_weight=self.appearance_loss_weight, fused_visual=self.fused_visual,
            clip_pool=self.clip_pool, fusion=self.fusion,
        )

    def input_spec(self, train: bool) -> InputSpec:
        return InputSpec(
            model=self.model,
            horizon=self.horizon,
            flow_fields=self.flow_fields,
            frames=self.frames,
            clip_frames=self.clip_frames,
            spatial_frame=self.spatial_frame,
            flow_scale=self.flow_scale,
            augment=train and self.augment,
            crop_scale=(self.crop_scale_min, 1.0),
            max_shift=self.max_shift,
            flip=self.flip,
        )

    def pretrained(self) -> PretrainedSpec:
        return PretrainedSpec(self.pretrained_rgb, self.pretrained_flow, self.flow_from_rgb)


# The record keeps the key order of the one FitConfig there was before the options had a class of
# their own (checkpoints store it in insertion order, and their bytes are pinned): the dataset and run
# folder first, each other option after the config field it followed, a new option at the end.
_RECORD_HEAD = ("dataset", "out")
_RECORDED_AFTER = {
    "weight_decay": ("device", "workers"),
    "flow_from_rgb": ("amp", "resume", "progress", "cache", "tensorboard", "decoded_cache", "skip_bad_samples"),
}


def record(config: FitConfig, options: FitOptions) -> dict:
    """The fit as checkpoints and reports record it: one flat dict of the config and the options."""
    opts = options.to_dict()
    d = {k: opts.pop(k) for k in _RECORD_HEAD}
    for k, v in config.to_dict().items():
        d[k] = v
        d.update((o, opts.pop(o)) for o in _RECORDED_AFTER.get(k, ()))
    return d | opts


def from_record(d: dict) -> tuple[FitConfig, FitOptions]:
    return FitConfig.from_dict(d), FitOptions.from_dict(d)


def resume_conflicts(saved: tuple[FitConfig, FitOptions], now: tuple[FitConfig, FitOptions]) -> list[str]:
    """The recorded fields of ``saved`` that ``now`` changes and a resumed run may not."""
    a, b = record(*saved), record(*now)
    may = RESUME_MAY_CHANGE - ({"epochs"} if saved[0].lr_schedule != "constant" else set())  # it spans the epochs
    return sorted(k for k in a if k not in may and a[k] != b.get(k))
