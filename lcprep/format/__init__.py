"""The dataset format: lcprep's public surface for readers of its datasets (lctrain among them).

``sample``: the sample codec (``decode_sample`` is the one decoder); ``tar``: the safe shard reader;
``manifest``: the typed ``Manifest`` and its one parser; ``names``, ``records`` and ``store``: what
the files are called, the records a build writes and their reading and writing; ``dataset``: a
dataset at a URL or path, every shard verified before it is read; ``png``: the flow.png writer and
the one colour-PNG encoder; ``schemas_io``: the JSON Schemas.
"""

from lcprep.format.dataset import RemoteDataset, open_dataset
from lcprep.format.manifest import Manifest, ShardEntry, SplitEntry, parse_manifest
from lcprep.format.sample import (
    CodedSample,
    Sample,
    SampleError,
    decode_coded,
    decode_rgb,
    decode_sample,
    dequantise_flow,
    encode_rgb,
)
from lcprep.format.store import find_datasets
from lcprep.format.tar import ALLOWED_MEMBERS, iter_tar_samples, member_cap, safe_tarfile_to_samples
from lcprep.io.urls import MAX_JSON_BYTES, RemoteError, exists, is_url, join, read_bytes

__all__ = [
    "ALLOWED_MEMBERS",
    "MAX_JSON_BYTES",
    "CodedSample",
    "Manifest",
    "RemoteDataset",
    "RemoteError",
    "Sample",
    "SampleError",
    "ShardEntry",
    "SplitEntry",
    "decode_coded",
    "decode_rgb",
    "decode_sample",
    "dequantise_flow",
    "encode_rgb",
    "exists",
    "find_datasets",
    "is_url",
    "iter_tar_samples",
    "join",
    "member_cap",
    "open_dataset",
    "parse_manifest",
    "read_bytes",
    "safe_tarfile_to_samples",
]
