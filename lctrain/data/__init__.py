"""lctrain's data: a dataset's manifest, the build root it may sit in, the sample stream, the
decoded cache, the transforms that make model inputs from samples, and a dataset's recipe (how its
build made inputs, which predict repeats on whole drives)."""

from .buildroot import DatasetRef, datasets, resolve
from .decoded_cache import DecodedCache
from .manifest import DatasetInfo, ShardInfo, load_manifest, load_verified
from .recipe import Recipe, recipe_from_checkpoint, recipe_from_manifest, refuse_differences
from .stream import ShardStream, batches_per_epoch, make_loader
from .transforms import InputSpec, ModelInputs, anchor_frames, box_trajectory

__all__ = [
    "DatasetInfo",
    "DatasetRef",
    "DecodedCache",
    "InputSpec",
    "ModelInputs",
    "Recipe",
    "ShardInfo",
    "ShardStream",
    "anchor_frames",
    "batches_per_epoch",
    "box_trajectory",
    "datasets",
    "load_manifest",
    "load_verified",
    "make_loader",
    "recipe_from_checkpoint",
    "recipe_from_manifest",
    "refuse_differences",
    "resolve",
]
