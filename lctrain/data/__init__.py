"""lctrain's data: a dataset's manifest, the build root it may sit in, the sample stream, the
decoded cache and the transforms that make model inputs from samples."""

from .buildroot import DatasetRef, datasets, resolve
from .decoded_cache import DecodedCache
from .manifest import DatasetInfo, ShardInfo, load_manifest, load_verified
from .stream import ShardStream, batches_per_epoch, make_loader
from .transforms import InputSpec, ModelInputs, anchor_frames, box_trajectory

__all__ = [
    "DatasetInfo",
    "DatasetRef",
    "DecodedCache",
    "InputSpec",
    "ModelInputs",
    "ShardInfo",
    "ShardStream",
    "anchor_frames",
    "batches_per_epoch",
    "box_trajectory",
    "datasets",
    "load_manifest",
    "load_verified",
    "make_loader",
    "resolve",
]
