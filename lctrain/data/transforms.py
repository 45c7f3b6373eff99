"""From a decoded sample to the tensors each model reads.

Inputs (all at the stored size S, 112 by default):

- spatial stream: one RGB frame, the last of the horizon (or, with ``spatial_frame="random"``, a
  random frame of it while training), as (3, S, S) float32 normalised with the ImageNet mean/std
  on [0, 1] values, so a torchvision-style ImageNet state_dict sees the input it was trained on.
- temporal stream: L flow fields sampled evenly over the horizon's N-1 fields, each with its own
  mean vector subtracted (cheap camera-motion compensation, Simonyan & Zisserman), stacked as 2L
  channels x0, y0, x1, y1, ... and divided by ``flow_scale`` (pixels at size S; default 1).
- multiplier net: T anchor frames spread evenly over the horizon; for each, its RGB frame and the
  stack of the L consecutive flow fields that end at it: (T, 3, S, S) and (T, 2L, S, S).
- clip nets (framepool, r2plus1d): the horizon's last ``clip_frames`` RGB frames, consecutive,
  as (T, 3, S, S) under "spatial" (a 1.5 Hz lamp at 10 fps is lit in 3-4 of any 7); the fused
  model reads that clip and the box trajectory, mirrored together.

Training-only augmentation, one draw per sample applied to every frame and field alike. The ROIs
are cut around the vehicle, so the vehicle is at the centre of every stored crop (the paper's
"canonical view"), and the augmentation keeps it there: a square crop of side scale x S (scale
uniform in ``crop_scale``) centred on the image centre, moved by at most ``max_shift`` pixels in
x and y (never outside the image), resized back to S (flow values are rescaled with the image);
then a horizontal flip with probability 1/2 that mirrors frames and fields, negates flow x and
swaps LLC <-> RLC. A crop placed anywhere (Simonyan & Zisserman's, for whole frames) would move
the vehicle off centre by up to (1 - scale) S / 2 pixels and make where the vehicle is a nuisance
the nets have to learn; ``max_shift >= S`` gives that crop back.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from lcprep.errors import ConfigError
from lcprep.format import CodedSample, Sample, dequantise_flow

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
FLIP_LABEL = (0, 2, 1)  # NLC stays, LLC <-> RLC
CLIP_MODELS = ("framepool", "r2plus1d", "fused")  # as lctrain.models.bundle.CLIP_MODELS (data does not import models)


def reads_flow(model: str) -> bool:
    return model in ("disjoint", "temporal", "multiplier")

# uint8 -> normalised float32 as a table: the same float32 operations as normalise_rgb on each of
# the 256 values, so looking a pixel up gives exactly what computing it gives (tested).
_RGB_LUT = np.ascontiguousarray(
    ((np.arange(256, dtype=np.float32)[:, None] / 255.0 - IMAGENET_MEAN) / IMAGENET_STD).reshape(1, 256, 3))
_RGB_LUTS = [np.ascontiguousarray(_RGB_LUT[:, :, c]) for c in range(3)]  # one (1, 256) table per channel
_CV_MAX_CHANNELS = 128  # OpenCV 5's CV_CN_MAX (4.x: 512): the most channels cv2 takes in one image


@dataclass(frozen=True)
class InputSpec:
    model: str  # disjoint | spatial | temporal | multiplier | trajectory | framepool | r2plus1d | fused
    horizon: int = 20
    flow_fields: int = 10  # L
    frames: int = 5  # T, multiplier only
    clip_frames: int = 8  # T of the clip models
    spatial_frame: str = "last"  # last | random (random only while training)
    flow_scale: float = 1.0
    augment: bool = False
    crop_scale: tuple[float, float] = (0.8, 1.0)
    max_shift: int = 4  # pixels (at the stored size) the crop's centre may move from the image centre
    flip: bool = True

    def validate(self, stored_horizon: int) -> None:
        if not 2 <= self.horizon <= stored_horizon:
            raise ConfigError(f"--horizon {self.horizon}: the dataset stores windows of {stored_horizon} frames; "
                              f"choose 2..{stored_horizon}")
        if self.model in CLIP_MODELS and not 1 <= self.clip_frames <= self.horizon:
            raise ConfigError(f"--clip-frames {self.clip_frames}: choose 1..{self.horizon} (the horizon)")
        if reads_flow(self.model) and self.flow_fields > self.horizon - 1:
            raise ConfigError(f"--flow-fields {self.flow_fields} needs a horizon of at least "
                              f"{self.flow_fields + 1} frames")
        if self.spatial_frame not in ("last", "random"):
            raise ConfigError(f"--spatial-frame {self.spatial_frame!r}: choose last or random")
        if self.model == "multiplier" and self.frames < 1:
            raise ConfigError("--frames must be at least 1")


def take_horizon(rgb: np.ndarray, flow: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The last n frames and the n-1 fields between them (windows are anchored at their last frame)."""
    if n > rgb.shape[0]:
        raise ConfigError(f"horizon {n} is longer than the stored window of {rgb.shape[0]} frames")
    return rgb[-n:], flow[flow.shape[0] - (n - 1):]


def field_indices(n_fields: int, count: int) -> np.ndarray:
    """``count`` field indices spread evenly over 0..n_fields-1 (the last field always included)."""
    return np.rint(np.linspace(0, n_fields - 1, count)).astype(np.int64)


def anchor_frames(n_frames: int, frames: int, flow_fields: int) -> np.ndarray:
    """T frame indices spread over the horizon, each late enough to have L fields before it."""
    return np.rint(np.linspace(flow_fields, n_frames - 1, frames)).astype(np.int64)


def centre_fields(fields: np.ndarray) -> np.ndarray:
    """(M, S, S, 2) pixels -> (M, 2, S, S) with each field's mean vector subtracted."""
    chw = np.ascontiguousarray(fields.transpose(0, 3, 1, 2), dtype=np.float32)
    flat = chw.reshape(chw.shape[0] * 2, -1)  # reducing contiguous rows is ~10x faster than axes (1, 2)
    flat -= flat.mean(axis=1, keepdims=True)
    return chw


def stack_flow(fields: np.ndarray) -> np.ndarray:
    """(L, S, S, 2) pixels -> (2L, S, S), per-field mean vector subtracted, x/y alternating."""
    return centre_fields(fields).reshape(-1, *fields.shape[1:3])


def normalise_rgb(frames: np.ndarray) -> np.ndarray:
    """(..., S, S, 3) uint8 -> (..., 3, S, S) float32, ImageNet mean/std on [0, 1] values."""
    x = (frames.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(np.moveaxis(x, -1, -3))


def resize_channels(img: np.ndarray, size: int) -> np.ndarray:
    """(h, w, C) -> (size, size, C) by cv2 INTER_LINEAR in as few calls as OpenCV's channel limit
    allows: a sample's flow fields side by side as 2M channels, one call for all (2x faster than
    one call per field). Element for element this equals resizing each (h, w, 2) field alone (each
    output pixel reads the same source pixels with the same weights, channel by channel;
    tests/lctrain/test_lctrain_transform_pin.py checks it for 1-40 fields and several sizes), except that
    OpenCV resizes float32 images of exactly 4 channels by another path (differences of ~1e-6),
    so a 4-channel float32 call is never made: two fields then go one at a time."""
    c = img.shape[2]
    if c <= _CV_MAX_CHANNELS and not (c == 4 and img.dtype == np.float32):
        out = cv2.resize(img, (size, size), interpolation=cv2.INTER_LINEAR)
        return out.reshape(size, size, c)  # cv2 drops a single channel's axis
    # Chunks of whole fields (126 = 63 fields), never a 4-channel rest.
    step = 2 if c == 4 else _CV_MAX_CHANNELS - 2
    while c > 4 and c % step == 4:
        step -= 6
    return np.concatenate([resize_channels(img[:, :, i : i + step], size) for i in range(0, c, step)], axis=2)


def crop_resize(arr: np.ndarray, x0: int, y0: int, side: int, size: int) -> np.ndarray:
    """Crop the same square from every (S, S, C) image of arr and resize it back to size x size."""
    out = np.empty((arr.shape[0], size, size, arr.shape[3]), dtype=arr.dtype)
    for i, img in enumerate(arr):
        out[i] = cv2.resize(img[y0 : y0 + side, x0 : x0 + side], (size, size), interpolation=cv2.INTER_LINEAR)
    return out


def hflip(rgb: np.ndarray, flow: np.ndarray, label: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Mirror left-right: frames and fields flipped, flow x negated, LLC and RLC swapped."""
    rgb = rgb[:, :, ::-1]
    flow = flow[:, :, ::-1].copy()
    flow[..., 0] *= -1
    return np.ascontiguousarray(rgb), flow, FLIP_LABEL[label]


def crop_box(size: int, scale: float, max_shift: int, rng: np.random.Generator) -> tuple[int, int, int]:
    """(x0, y0, side) of a square of side ~scale x size centred on the image centre, its origin
    moved by at most ``max_shift`` pixels in x and y and kept inside the image."""
    side = min(size, max(8, int(round(size * scale))))
    centre = (size - side) // 2  # the centred origin
    lo, hi = max(-max_shift, -centre), min(max_shift, size - side - centre)
    x0 = centre + int(rng.integers(lo, hi + 1))
    y0 = centre + int(rng.integers(lo, hi + 1))
    return x0, y0, side


def draw_augment(size: int, spec: InputSpec, rng: np.random.Generator) -> tuple[int, int, int, bool]:
    """The augmentation's draws for one sample, in their fixed order: the scale (uniform in
    ``crop_scale``), the crop's x and y shift, then the flip (only when ``spec.flip``).
    Returns (x0, y0, side, flip)."""
    lo, hi = spec.crop_scale
    x0, y0, side = crop_box(size, rng.uniform(lo, hi), spec.max_shift, rng)
    return x0, y0, side, bool(spec.flip and rng.random() < 0.5)


def augment(
    rgb: np.ndarray, flow: np.ndarray, label: int, spec: InputSpec, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, int]:
    """Centred scale jitter (plus a small shift), then a random flip, of selected frames
    (N, S, S, 3) and fields (M, S, S, 2)."""
    size = rgb.shape[1]
    x0, y0, side, do_flip = draw_augment(size, spec, rng)
    if side < size:
        rgb = crop_resize(rgb, x0, y0, side, size)
        flow = crop_resize(flow, x0, y0, side, size) * np.float32(size / side)
    if do_flip:
        rgb, flow, label = hflip(rgb, flow, label)
    return rgb, flow, label


def box_trajectory(boxes, horizon: int) -> np.ndarray:
    """(horizon, 4) float32: per frame of the horizon, the box centre offset from the last box's
    centre and the box size, all in units of the last box's width / height:
    ((cx - cx_last) / w_last, (cy - cy_last) / h_last, w / w_last, h / h_last)."""
    b = np.asarray(boxes, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 4 or b.shape[0] < horizon:
        raise ConfigError(f"sample boxes of shape {b.shape}: expected at least {horizon} rows of [x0, y0, x1, y1]")
    b = b[-horizon:]
    cx, cy = (b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2
    w, h = np.maximum(b[:, 2] - b[:, 0], 1e-6), np.maximum(b[:, 3] - b[:, 1], 1e-6)
    feats = np.stack([(cx - cx[-1]) / w[-1], (cy - cy[-1]) / h[-1], w / w[-1], h / h[-1]], axis=1)
    return feats.astype(np.float32)


class ModelInputs:
    """Callable transform: (sample, rng) -> {"spatial", "temporal" | "trajectory", "label"} tensors.

    The sample is a decoded :class:`Sample` (flow in pixels) or a :class:`CodedSample` (flow as the
    stored codes, from a shard or the decoded cache): only the frames and fields the model uses
    are read and dequantised, and dequantising is elementwise, so both give the same tensors.
    """

    def __init__(self, spec: InputSpec):
        self.spec = spec
        # The trajectory model reads the sample json alone: readers skip decoding pixels for it.
        self.needs_pixels = spec.model != "trajectory"
        self._layouts: dict[int, tuple[np.ndarray, list[np.ndarray], int, np.ndarray]] = {}

    def _layout(self, n_stored: int) -> tuple[np.ndarray, list[np.ndarray], int, np.ndarray]:
        """plan()'s fixed part for a stored window length, computed once (it is ~0.1 ms of numpy
        calls per sample otherwise): frame indices, field stacks, offset and the fields used."""
        got = self._layouts.get(n_stored)
        if got is None:
            frame_idx, stacks, off = self.plan(n_stored, np.random.default_rng(0))  # no draw: see below
            got = self._layouts[n_stored] = (frame_idx, stacks, off, np.unique(np.concatenate(stacks)))
        return got

    def reads(self, n_stored: int) -> tuple[list[int], list[int]]:
        """(frames, flow fields) of a stored window of ``n_stored`` frames that this transform may
        read, for any draw of its RNG: what a reader checks before handing the sample over."""
        spec = self.spec
        if spec.model == "trajectory":
            return [], []
        frame_idx, _, off, used = self._layout(n_stored)
        frames = [int(f) for f in frame_idx]
        if spec.spatial_frame == "random" and spec.augment and spec.model != "multiplier":
            frames = list(range(off, n_stored))
        return (([] if spec.model == "temporal" else frames),
                ([] if spec.model == "spatial" else [int(f) + off for f in used]))

    def plan(self, n_stored: int, rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray], int]:
        """Frame indices (stored window), field stacks (horizon coordinates) and the horizon's offset."""
        spec = self.spec
        if spec.horizon > n_stored:
            raise ConfigError(f"horizon {spec.horizon} is longer than the stored window of {n_stored} frames")
        n = spec.horizon
        off = n_stored - n  # windows are anchored at their last frame: the horizon is the suffix
        if spec.model == "multiplier":
            anchors = anchor_frames(n, spec.frames, spec.flow_fields)
            return anchors + off, [np.arange(a - spec.flow_fields, a) for a in anchors], off
        if spec.model in CLIP_MODELS:
            return np.arange(n - spec.clip_frames, n) + off, [np.zeros(0, dtype=np.int64)], off
        frame = int(rng.integers(0, n)) if spec.spatial_frame == "random" and spec.augment else n - 1
        return np.array([frame + off]), [field_indices(n - 1, spec.flow_fields)], off

    def __call__(self, sample: Sample | CodedSample, rng: np.random.Generator) -> dict[str, torch.Tensor | int]:
        spec = self.spec
        if spec.model == "trajectory":
            return self._trajectory(sample, rng)
        if spec.spatial_frame == "random" and spec.augment and spec.model in ("disjoint", "spatial", "temporal"):
            frame_idx, stacks, off = self.plan(sample.rgb.shape[0], rng)  # draws the frame
            used = self._layout(sample.rgb.shape[0])[3]
        else:
            frame_idx, stacks, off, used = self._layout(sample.rgb.shape[0])  # plan() draws nothing here
        # One pass per step over all selected frames and fields at once (see the module doc of
        # the steps): the crop is one cv2.resize of every image side by side as channels, the
        # uint8 -> float32 steps are table lookups, and the flip, flow rescale and the move to
        # channels-first are one strided copy. Every float operation is the one the per-image
        # steps (augment, centre_fields, normalise_rgb) make, on the same values, so the tensors
        # are identical (tests/lctrain/test_lctrain_transform_pin.py holds them to the previous code).
        size = sample.rgb.shape[1]
        label = sample.label
        crop, flip = None, False
        if spec.augment:
            x0, y0, side, flip = draw_augment(size, spec, rng)
            crop = (x0, y0, side) if side < size else None
            if flip:
                label = FLIP_LABEL[label]
        out: dict[str, torch.Tensor | int] = {"label": int(label)}
        if spec.model != "temporal":
            rgb = _rgb_input(sample.rgb, frame_idx, crop, flip, size)
            out["spatial"] = torch.from_numpy(rgb if spec.model in ("multiplier", *CLIP_MODELS) else rgb[0])
        if spec.model == "fused":
            out["trajectory"] = torch.from_numpy(_mirrored_trajectory(sample, spec.horizon, flip))
        if reads_flow(spec.model):
            planar = _flow_planar(sample, used + off, crop, flip, size)
            stacked = _centre_and_stack(planar, used, stacks, spec.flow_scale)
            out["temporal"] = torch.from_numpy(stacked if spec.model == "multiplier" else stacked[0])
        return out

    def _trajectory(self, sample: Sample | CodedSample, rng: np.random.Generator) -> dict[str, torch.Tensor | int]:
        feats = box_trajectory(sample.meta["boxes"], self.spec.horizon)
        label = sample.label
        # A mirrored scene: lateral offsets change sign and LLC <-> RLC, as the image flip does.
        if self.spec.augment and self.spec.flip and rng.random() < 0.5:
            feats[:, 0] *= -1
            label = FLIP_LABEL[label]
        return {"label": int(label), "trajectory": torch.from_numpy(feats)}


def _mirrored_trajectory(sample: Sample | CodedSample, horizon: int, flip: bool) -> np.ndarray:
    """The box trajectory, its lateral offsets negated when the frames were mirrored."""
    feats = box_trajectory(sample.meta["boxes"], horizon)
    if flip:
        feats[:, 0] *= -1
    return feats


def _rgb_input(rgb: np.ndarray, frame_idx: np.ndarray, crop: tuple[int, int, int] | None, flip: bool,
               size: int) -> np.ndarray:
    """Frames ``frame_idx`` of (N, S, S, 3) uint8 -> (T, 3, S, S) float32: cropped and resized back,
    mirrored, normalised.

    OpenCV's own loops throughout (numpy's strided copies of 3-byte pixels are ~20x slower), on
    uint8 until the last step, which writes each channel of every frame through its table
    straight into the output; a 3-channel uint8 resize per frame is faster than one resize of
    all frames as 3T channels. Frames are read in place (a memory-mapped frame is not copied
    first)."""
    t = len(frame_idx)
    planar = np.empty((t, 3, size * size), dtype=np.uint8)
    for i, f in enumerate(frame_idx):
        img = rgb[int(f)]
        if crop is not None:
            x0, y0, side = crop
            img = cv2.resize(img[y0 : y0 + side, x0 : x0 + side], (size, size), interpolation=cv2.INTER_LINEAR)
        if flip:
            img = cv2.flip(img, 1)
        cv2.transpose(np.ascontiguousarray(img).reshape(size * size, 3), dst=planar[i])  # (S*S, 3) -> (3, S*S)
    out = np.empty((t, 3, size, size), dtype=np.float32)
    for c in range(3):
        cv2.LUT(planar[:, c], _RGB_LUTS[c], dst=out[:, c].reshape(t, size * size))
    return out


def _as_index(idx: np.ndarray) -> slice | np.ndarray:
    """Sorted indices as a slice when evenly spaced (a view instead of a copy: the multiplier's
    consecutive fields, and the disjoint stack's whenever its spacing is whole)."""
    if len(idx) == 1:
        return slice(int(idx[0]), int(idx[0]) + 1)
    step = np.diff(idx)
    if step[0] > 0 and np.all(step == step[0]):
        return slice(int(idx[0]), int(idx[-1]) + 1, int(step[0]))
    return idx


def _fields_side_by_side(fields: np.ndarray) -> np.ndarray:
    """(M, h, w, 2) -> (h, w, 2M) contiguous: each pixel's (x, y) pair moved as one 2- or 8-byte
    element (numpy's copy of 1-byte elements in this order is ~10x slower)."""
    m, h, w, _ = fields.shape
    pair = {1: np.uint16, 4: np.uint64}.get(fields.dtype.itemsize)
    if pair is None or fields.strides[3] != fields.dtype.itemsize:
        return np.ascontiguousarray(fields.transpose(1, 2, 0, 3)).reshape(h, w, 2 * m)
    pairs = fields.view(pair)[..., 0]  # (M, h, w)
    return np.ascontiguousarray(pairs.transpose(1, 2, 0)).view(fields.dtype).reshape(h, w, 2 * m)


def _flow_planar(sample: Sample | CodedSample, idx: np.ndarray, crop: tuple[int, int, int] | None, flip: bool,
                 size: int) -> np.ndarray:
    """The M selected fields as (M, 2, S, S) float32 pixels, cropped and resized back (flow values
    rescaled with the image), mirrored (x negated), not yet centred.

    Order of the float operations as in augment(): dequantise, resize, times size/side, mirror and
    negate x ((v * s) * -1 is exactly v * -s); transposes and mirrors are exact copies."""
    m = len(idx)
    coded = isinstance(sample, CodedSample)
    src = sample.flow_codes if coded else sample.flow  # (N-1, S, S, 2)
    x0, y0, side = crop if crop is not None else (0, 0, size)
    hwc = _fields_side_by_side(src[_as_index(idx), y0 : y0 + side, x0 : x0 + side])  # (side, side, 2M)
    if coded:
        hwc = dequantise_flow(hwc, sample.flow_bound)  # only the fields used, in one buffer
    if crop is not None:
        hwc = resize_channels(hwc, size)
    planar = cv2.transpose(hwc.reshape(size * size, 2 * m))  # (2M, S*S): channels first
    if flip:
        planar = cv2.flip(planar.reshape(2 * m * size, size), 1)  # each row mirrored
    planar = planar.reshape(m, 2, size, size)
    if crop is not None:
        s = np.float32(size / side)
        np.multiply(planar, np.array([-s if flip else s, s], dtype=np.float32).reshape(1, 2, 1, 1), out=planar)
    elif flip:
        np.negative(planar[:, 0], out=planar[:, 0])
    return planar


def _centre_and_stack(planar: np.ndarray, used: np.ndarray, stacks: list[np.ndarray], flow_scale: float) -> np.ndarray:
    """(M, 2, S, S) fields (of the sorted field indices ``used``) -> (K, 2L, S, S): each field's
    mean vector subtracted (computed once per field, as centre_fields does), stacked per stack."""
    m, _, size, _ = planar.shape
    flat = planar.reshape(m * 2, size * size)
    mean = flat.mean(axis=1, keepdims=True)  # contiguous rows: the same reduction as centre_fields
    if len(stacks) == 1 and np.array_equal(stacks[0], used):
        flat -= mean  # the one stack is every field in order: centre in place, no copy
        stacked = planar.reshape(1, m * 2, size, size)
    else:
        mean4 = mean.reshape(m, 2, 1, 1)
        n = len(stacks[0])
        stacked = np.empty((len(stacks), 2 * n, size, size), dtype=np.float32)
        for k, st in enumerate(stacks):
            pos = np.searchsorted(used, st)
            dst = stacked[k].reshape(n, 2, size, size)
            if n and pos[-1] - pos[0] == n - 1:  # consecutive fields (the multiplier's): a slice
                np.subtract(planar[pos[0] : pos[0] + n], mean4[pos[0] : pos[0] + n], out=dst)
            else:
                np.subtract(planar[pos], mean4[pos], out=dst)
    if flow_scale != 1.0:
        stacked /= np.float32(flow_scale)
    return stacked
