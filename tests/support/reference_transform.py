"""A frozen copy of lctrain.data.transforms.ModelInputs as it was before the decoded-cache speed-up
(main at 7d79d6b): the reference that tests/lctrain/test_lctrain_transform_pin.py holds the fast
transform to, tensor for tensor (torch.equal) and RNG draw for RNG draw.

Do not "fix" or speed up this file: it is the definition of the transform's results. A change
of behaviour on purpose changes lctrain/data/transforms.py, this file and the pinned digests together,
in one commit that says why.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from lcprep.format.sample import CodedSample, Sample, dequantise_flow

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
FLIP_LABEL = (0, 2, 1)


def field_indices(n_fields, count):
    return np.rint(np.linspace(0, n_fields - 1, count)).astype(np.int64)


def anchor_frames(n_frames, frames, flow_fields):
    return np.rint(np.linspace(flow_fields, n_frames - 1, frames)).astype(np.int64)


def centre_fields(fields):
    chw = np.ascontiguousarray(fields.transpose(0, 3, 1, 2), dtype=np.float32)
    flat = chw.reshape(chw.shape[0] * 2, -1)
    flat -= flat.mean(axis=1, keepdims=True)
    return chw


def normalise_rgb(frames):
    x = (frames.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(np.moveaxis(x, -1, -3))


def crop_resize(arr, x0, y0, side, size):
    out = np.empty((arr.shape[0], size, size, arr.shape[3]), dtype=arr.dtype)
    for i, img in enumerate(arr):
        out[i] = cv2.resize(img[y0 : y0 + side, x0 : x0 + side], (size, size), interpolation=cv2.INTER_LINEAR)
    return out


def hflip(rgb, flow, label):
    rgb = rgb[:, :, ::-1]
    flow = flow[:, :, ::-1].copy()
    flow[..., 0] *= -1
    return np.ascontiguousarray(rgb), flow, FLIP_LABEL[label]


def crop_box(size, scale, max_shift, rng):
    side = min(size, max(8, int(round(size * scale))))
    centre = (size - side) // 2
    lo, hi = max(-max_shift, -centre), min(max_shift, size - side - centre)
    x0 = centre + int(rng.integers(lo, hi + 1))
    y0 = centre + int(rng.integers(lo, hi + 1))
    return x0, y0, side


def augment(rgb, flow, label, spec, rng):
    size = rgb.shape[1]
    lo, hi = spec.crop_scale
    x0, y0, side = crop_box(size, rng.uniform(lo, hi), spec.max_shift, rng)
    do_flip = spec.flip and rng.random() < 0.5
    if side < size:
        rgb = crop_resize(rgb, x0, y0, side, size)
        flow = crop_resize(flow, x0, y0, side, size) * np.float32(size / side)
    if do_flip:
        rgb, flow, label = hflip(rgb, flow, label)
    return rgb, flow, label


def plan(spec, n_stored, rng):
    n = spec.horizon
    off = n_stored - n
    if spec.model == "multiplier":
        anchors = anchor_frames(n, spec.frames, spec.flow_fields)
        return anchors + off, [np.arange(a - spec.flow_fields, a) for a in anchors], off
    frame = int(rng.integers(0, n)) if spec.spatial_frame == "random" and spec.augment else n - 1
    return np.array([frame + off]), [field_indices(n - 1, spec.flow_fields)], off


def reference_inputs(spec, sample: Sample | CodedSample, rng: np.random.Generator) -> dict:
    """ModelInputs(spec)(sample, rng) as it was (pixel models only)."""
    frame_idx, stacks, off = plan(spec, sample.rgb.shape[0], rng)
    used = np.unique(np.concatenate(stacks))
    frames = np.asarray(sample.rgb[frame_idx])
    if isinstance(sample, CodedSample):
        fields = dequantise_flow(np.asarray(sample.flow_codes[used + off]), sample.flow_bound)
    else:
        fields = sample.flow[used + off]
    label = sample.label
    if spec.augment:
        frames, fields, label = augment(frames, fields, label, spec, rng)
    pos = {int(f): i for i, f in enumerate(used)}
    centred = centre_fields(fields)
    size = centred.shape[-1]
    stacked = np.stack([centred[[pos[int(f)] for f in s]].reshape(-1, size, size) for s in stacks])
    if spec.flow_scale != 1.0:
        stacked /= np.float32(spec.flow_scale)
    rgb = normalise_rgb(frames)
    if spec.model != "multiplier":
        rgb, stacked = rgb[0], stacked[0]
    out = {"label": int(label)}
    if spec.model != "temporal":
        out["spatial"] = torch.from_numpy(rgb)
    if spec.model != "spatial":
        out["temporal"] = torch.from_numpy(stacked)
    return out
