"""A checkpoint's training state, typed: the one reader of the fields a checkpoint holds.

Train (resume, the final report), evaluate, predict and the recipe read checkpoints through
:class:`TrainingState` instead of string keys of the raw state; :mod:`lctrain.fit.checkpoint`
stays the container (how the state is stored and checked), this module what the state means.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from lcprep.errors import ConfigError, IntegrityError
from lctrain.models.bundle import build_parts

from . import checkpoint
from .config import FitConfig
from .options import FitOptions

if TYPE_CHECKING:  # the recipe type, for the signature only
    from lctrain.data.recipe import Recipe


@dataclass(frozen=True)
class TrainingState:
    raw: dict[str, Any]  # the state as lctrain.fit.checkpoint.load returns it
    where: str = "checkpoint"  # how errors name it (its path)

    @classmethod
    def load(cls, path: str | Path) -> TrainingState:
        return cls(checkpoint.load(path), str(path))

    @property
    def epoch(self) -> int:
        """Epochs completed."""
        return int(self.raw.get("epoch", 0))

    @property
    def classes(self) -> tuple[str, ...]:
        return tuple(self.raw.get("classes", ()))

    @property
    def input_size(self) -> int:
        return int(self.raw.get("input_size", 112))

    @property
    def config_dict(self) -> dict[str, Any]:
        return self.raw["config"]

    @property
    def manifest_sha256(self) -> str:
        return str(self.raw.get("manifest_sha256", ""))

    @property
    def dataset_manifest(self) -> Any:
        """The training dataset's manifest as recorded (None in checkpoints from before predict)."""
        return self.raw.get("dataset_manifest")

    @property
    def train_counts(self) -> Any:
        return self.raw.get("train_counts")

    @property
    def notes(self) -> list[str]:
        return list(self.raw.get("notes", []))

    @property
    def history(self) -> list[dict[str, Any]]:
        return list(self.raw["history"])

    @property
    def best_macro_f1(self) -> float:
        return float(self.raw["best_macro_f1"])

    def part_state(self, group: str, name: str) -> Any:
        """The saved state of one model part, optimiser or AMP scaler (``group``: parts,
        optimizers, scalers); None when the checkpoint has none for it."""
        return self.raw[group].get(name)

    @property
    def rng(self) -> dict[str, Any]:
        return self.raw["rng"]

    def config(self) -> FitConfig:
        """What the run computed."""
        try:
            return FitConfig.from_dict(self.config_dict)
        except ConfigError as exc:
            raise IntegrityError(f"checkpoint records an invalid fit config: {exc}") from None

    def options(self) -> FitOptions:
        """How the run ran (its dataset, run folder, device, workers, AMP, caches)."""
        try:
            return FitOptions.from_dict(self.config_dict)
        except (ConfigError, TypeError) as exc:  # TypeError: a record without its dataset or out
            raise IntegrityError(f"checkpoint records invalid fit options: {exc}") from None

    def parts(self, device: torch.device) -> dict[str, nn.Module]:
        """The model parts, built as the checkpoint's config says, weights restored, on ``device``."""
        mcfg = self.config().model_config(len(self.raw["classes"]), self.input_size)
        checkpoint.check_model_size(build_parts, mcfg, self.raw)
        parts = build_parts(mcfg)
        for name, m in parts.items():
            checkpoint.restore_into(m, self.part_state("parts", name), f"model part {name!r}")
            m.to(device)
        return parts

    def recipe(self, manifest: str | None = None) -> Recipe:
        """How the training dataset made its inputs (lctrain.data.recipe)."""
        from lctrain.data.recipe import recipe_from_checkpoint

        return recipe_from_checkpoint(self.raw, self.where, manifest)
