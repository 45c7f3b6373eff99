"""The fit configuration, recorded whole in every checkpoint and report."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from lcprep.errors import ConfigError

from .bundle import MODELS, ModelConfig, PretrainedSpec
from .transforms import InputSpec

# Fields that may change on --resume without changing what the run computes.
RESUME_MAY_CHANGE = frozenset({"dataset", "out", "epochs", "device", "resume", "progress", "cache", "tensorboard"})


@dataclass(frozen=True)
class FitConfig:
    dataset: str
    out: str
    model: str = "disjoint"
    horizon: int = 20
    epochs: int = 10
    batch_size: int = 16
    lr: float = 1e-2
    optimizer: str = "sgd"  # sgd (momentum) | adamw
    momentum: float = 0.9
    weight_decay: float = 5e-4
    device: str = "auto"
    workers: int = 2
    class_weights: str = "none"  # none | auto (inverse frequency of the training split)
    seed: int = 0
    width: float = 1.0
    resnet_layers: tuple[int, ...] = (3, 4, 6, 3)
    flow_fields: int = 10
    frames: int = 5
    dropout: float = 0.5
    spatial_frame: str = "last"
    flow_scale: float = 1.0
    augment: bool = True
    crop_scale_min: float = 0.66
    flip: bool = True
    shuffle_buffer: int = 64
    pretrained_rgb: str | None = None
    pretrained_flow: str | None = None
    flow_from_rgb: bool = False
    amp: bool = True  # only ever used on CUDA
    resume: bool = False
    progress: bool = True
    cache: str | None = None  # where shards of a dataset URL are fetched to (None: a temp folder)
    tensorboard: bool = False  # also log each epoch's scalars to OUT/tensorboard/

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ConfigError(f"--model {self.model!r}: choose from {', '.join(MODELS)}")
        if self.optimizer not in ("sgd", "adamw"):
            raise ConfigError(f"--optimizer {self.optimizer!r}: choose sgd or adamw")
        if self.class_weights not in ("none", "auto"):
            raise ConfigError(f"--class-weights {self.class_weights!r}: choose none or auto")
        if self.epochs < 1 or self.batch_size < 1 or self.workers < 0:
            raise ConfigError("--epochs and --batch-size must be at least 1, --workers at least 0")
        if not 0 < self.crop_scale_min <= 1:
            raise ConfigError(f"--crop-scale-min {self.crop_scale_min}: choose a value in (0, 1]")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["resnet_layers"] = list(self.resnet_layers)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> FitConfig:
        known = {f.name for f in fields(cls)}
        d = {k: v for k, v in d.items() if k in known}
        if "resnet_layers" in d:
            d["resnet_layers"] = tuple(d["resnet_layers"])
        return cls(**d)

    def with_(self, **changes) -> FitConfig:
        return replace(self, **changes)

    def model_config(self, num_classes: int = 3, input_size: int = 112) -> ModelConfig:
        return ModelConfig(
            self.model, num_classes, self.flow_fields, self.width, tuple(self.resnet_layers), self.dropout,
            input_size=input_size,
        )

    def input_spec(self, train: bool) -> InputSpec:
        return InputSpec(
            model=self.model,
            horizon=self.horizon,
            flow_fields=self.flow_fields,
            frames=self.frames,
            spatial_frame=self.spatial_frame,
            flow_scale=self.flow_scale,
            augment=train and self.augment,
            crop_scale=(self.crop_scale_min, 1.0),
            flip=self.flip,
        )

    def pretrained(self) -> PretrainedSpec:
        return PretrainedSpec(self.pretrained_rgb, self.pretrained_flow, self.flow_from_rgb)


def resume_conflicts(saved: FitConfig, now: FitConfig) -> list[str]:
    a, b = saved.to_dict(), now.to_dict()
    return sorted(k for k in a if k not in RESUME_MAY_CHANGE and a[k] != b.get(k))
