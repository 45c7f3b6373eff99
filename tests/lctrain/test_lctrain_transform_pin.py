"""ModelInputs gives exactly the tensors (torch.equal) and draws exactly the RNG values that it gave
before the decoded-cache speed-up: tests/support/reference_transform.py is a frozen copy of that
transform, and a digest pins the reference's own output on this fixed set of cases."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import torch
from lctrain_fixtures import pattern
from reference_transform import reference_inputs

from lcprep.format.sample import CodedSample, Sample, dequantise_flow, quantise_flow
from lctrain.data.transforms import InputSpec, ModelInputs, crop_resize, resize_channels

pytestmark = pytest.mark.torch

SPECS = [
    InputSpec("disjoint", horizon=20, flow_fields=10, augment=True),
    InputSpec("multiplier", horizon=20, flow_fields=10, frames=5, augment=True),
    InputSpec("multiplier", horizon=16, flow_fields=5, frames=3, augment=True, flip=False, flow_scale=2.5),
    InputSpec("spatial", horizon=12, augment=True, spatial_frame="random", crop_scale=(0.5, 0.9)),
    InputSpec("temporal", horizon=18, flow_fields=7, augment=True, max_shift=200, flow_scale=0.5),
    InputSpec("disjoint", horizon=20, flow_fields=10, augment=False),
    InputSpec("multiplier", horizon=20, flow_fields=10, frames=5, augment=False),
]
# Added with the fast transform (their outputs are the reference's too, not pinned by the digest):
# the flip without a crop (scale 1), and stacks of 1 and 2 fields (2 fields: 4 float32 channels).
MORE_SPECS = [
    InputSpec("disjoint", horizon=20, flow_fields=10, augment=True, crop_scale=(1.0, 1.0)),
    InputSpec("multiplier", horizon=12, flow_fields=2, frames=4, augment=True, crop_scale=(1.0, 1.0)),
    InputSpec("multiplier", horizon=12, flow_fields=2, frames=2, augment=True),
    InputSpec("temporal", horizon=12, flow_fields=2, augment=True),  # 2 fields: 4 float channels
    InputSpec("temporal", horizon=6, flow_fields=1, augment=True, spatial_frame="random"),
    InputSpec("multiplier", horizon=24, flow_fields=1, frames=7, augment=True),
]


def _samples(size: int, seed: int):
    rng = np.random.default_rng([size, seed])
    label = seed % 3
    rgb, flow = pattern(label, 24, size, rng, flow_noise=1.5)
    codes = quantise_flow(flow, 20.0)
    coded = CodedSample(f"k{seed}", rgb, codes, 20.0, label, {})
    plain = Sample(f"k{seed}", rgb, dequantise_flow(codes, 20.0), label, {})
    return coded, plain


def _cases():
    for size in (112, 36):
        for si, spec in enumerate(SPECS):
            for seed in range(3):
                yield size, si, spec, seed


def _digest(out: dict, h) -> None:
    h.update(str(out["label"]).encode())
    for k in ("spatial", "temporal"):
        if k in out:
            t = out[k]
            h.update(f"{k}{tuple(t.shape)}{t.dtype}".encode())
            h.update(t.contiguous().numpy().tobytes())


# sha256 of the reference transform's outputs over _cases() (CodedSample inputs), on x86_64 with
# opencv 5.1 / numpy as pinned in pyproject: if it changes, the reference or the environment did.
REFERENCE_DIGEST = "e15608a6385fe05f7c02b139c69d1b4b4b97676ec8e36e5efc2307f6ce40b646"


def test_the_reference_transform_is_pinned():
    h = hashlib.sha256()
    for size, _si, spec, seed in _cases():
        coded, _ = _samples(size, seed)
        _digest(reference_inputs(spec, coded, np.random.default_rng([seed, 7])), h)
    assert h.hexdigest() == REFERENCE_DIGEST


@pytest.mark.parametrize("size", [112, 36])
@pytest.mark.parametrize("si", range(len(SPECS + MORE_SPECS)))
def test_model_inputs_equal_the_reference_tensor_for_tensor(size, si):
    spec = (SPECS + MORE_SPECS)[si]
    for seed in range(3 if si < len(SPECS) else 6):
        for sample in _samples(size, seed):
            r_ref, r_new = np.random.default_rng([seed, 7]), np.random.default_rng([seed, 7])
            want = reference_inputs(spec, sample, r_ref)
            got = ModelInputs(spec)(sample, r_new)
            assert got["label"] == want["label"]
            assert sorted(k for k in got if k != "label") == sorted(k for k in want if k != "label")
            for k in ("spatial", "temporal"):
                if k in want:
                    assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
                    assert torch.equal(got[k], want[k]), (k, spec, size, seed, type(sample).__name__)
            # the same RNG draws, in the same number: the next draw agrees
            assert r_new.random() == r_ref.random()


@pytest.mark.parametrize("dtype", [np.float32, np.uint8])
def test_resizing_images_side_by_side_equals_resizing_each(dtype):
    """resize_channels on M images as channels == crop_resize of each image alone, element for
    element; 65, 255 and 300 fields (130 to 600 channels, over OpenCV 5's 128) go in chunks."""
    rng = np.random.default_rng(5)
    per = 2 if dtype == np.float32 else 3
    for size, counts in ((36, range(1, 41)), (112, (1, 2, 3, 10, 19)), (16, (65, 255, 300))):
        for m in counts:
            imgs = rng.integers(0, 256, size=(m, size, size, per), dtype=np.uint8)
            if dtype == np.float32:
                imgs = dequantise_flow(imgs, 20.0)
            side = int(round(size * 0.83))
            x0, y0 = (size - side) // 2, (size - side) // 2 + 1
            want = crop_resize(imgs, x0, y0, side, size)
            hwc = np.ascontiguousarray(imgs[:, y0 : y0 + side, x0 : x0 + side].transpose(1, 2, 0, 3))
            got = resize_channels(hwc.reshape(side, side, m * per), size).reshape(size, size, m, per)
            assert np.array_equal(got.transpose(2, 0, 1, 3), want), (size, m)
