"""How a fit runs, as opposed to what it computes (lctrain.fit.config.FitConfig): the dataset it
reads and the run folder it writes, the device, data-loading workers, AMP, resume, progress, the
caches and the TensorBoard log. Recorded with the config in every checkpoint and report."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from lcprep.errors import ConfigError


@dataclass(frozen=True)
class FitOptions:
    dataset: str  # a dataset folder or URL (manifest.json and shards)
    out: str  # the run folder: checkpoints, metrics.jsonl, report.json, PNGs
    device: str = "auto"
    workers: int = 2  # DataLoader worker processes per rank
    amp: bool = True  # only ever used on CUDA
    resume: bool = False
    progress: bool = True
    cache: str | None = None  # where shards of a dataset URL are fetched to (None: a temp folder)
    tensorboard: bool = False  # also log each epoch's scalars to OUT/tensorboard/
    decoded_cache: str | None = None  # lctrain.data.decoded_cache folder (None: decode the shards every epoch)
    skip_bad_samples: bool = False  # a sample that fails its checks: stop (default) or skip and count

    def __post_init__(self) -> None:
        if self.workers < 0:
            raise ConfigError("--workers must be at least 0")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> FitOptions:
        """The options of a recorded fit (lctrain.fit.config.record): the config's keys are left out."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})

    def with_(self, **changes) -> FitOptions:
        return replace(self, **changes)
