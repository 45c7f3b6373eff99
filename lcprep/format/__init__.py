"""The dataset format: lcprep's public surface for readers of its datasets (lctrain among them).

``sample``: the sample codec (``decode_sample`` is the one decoder); ``tar``: the safe shard reader;
``manifest``: dataset and build records; ``dataset``: a dataset at a URL or path, every shard
verified before it is read; ``png``: the flow.png writer;
``schemas_io``: the JSON Schemas.
"""

from lcprep.format.dataset import RemoteDataset, open_dataset
from lcprep.format.sample import CodedSample, Sample, decode_coded, decode_sample
from lcprep.format.tar import ALLOWED_MEMBERS, iter_tar_samples, safe_tarfile_to_samples
from lcprep.io.urls import RemoteError, is_url

__all__ = [
    "ALLOWED_MEMBERS",
    "RemoteDataset",
    "RemoteError",
    "CodedSample",
    "Sample",
    "decode_coded",
    "decode_sample",
    "is_url",
    "iter_tar_samples",
    "open_dataset",
    "safe_tarfile_to_samples",
]
