"""Model inputs of a drive's sweep windows, made exactly as a sample of the training dataset is.

The extractor hands over each window's crops and quantised flow codes (shared across overlapping
windows, each computed once per track). What a sample on disk adds is the codec round trip: flow
codes are stored losslessly (png/npy) and dequantised, so the codes suffice; RGB frames are stored
as one JPEG filmstrip per window, and a JPEG frame does not decode alone as it does inside the
strip: with 4:2:0 chroma, libjpeg's upsampling blends the first and last rows of a frame with the
chroma of the frame above and below it (a lone frame differs by up to ~80 grey levels there). With
S a multiple of 16 every frame is whole MCU rows, so a frame inside a strip decodes exactly as
the three-frame strip (previous, itself, next) does, and a strip's last frame as the pair
(previous, itself): predict round-trips only the frames the model reads, each with its
neighbours, once per (track, frame) however many windows read it. With 4:4:4 sampling (the
default) there is no chroma upsampling, and a frame is round-tripped alone (half the JPEG work).
The round trip uses the dataset's quality and sampling. For other sizes MCUs straddle frames and
the whole stored window is round-tripped instead (exact, slower).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator

import numpy as np

from lcprep.format import CodedSample, decode_rgb, encode_rgb
from lcprep.pipeline import Extracted
from lctrain.data.recipe import Recipe
from lctrain.data.transforms import CLIP_MODELS, InputSpec, ModelInputs, anchor_frames

JPEG_MCU = 16  # rows of a 4:2:0 MCU: frames of a filmstrip are independent MCU rows when S % 16 == 0
_CACHE_FRAMES = 4096  # round-tripped frames kept: far more than the tracks in flight need


def frames_read(spec: InputSpec, n: int) -> list[int]:
    """Indices of the window's n frames whose RGB the model reads (eval transform)."""
    if spec.model in ("temporal", "trajectory"):
        return []
    if spec.model in CLIP_MODELS:
        return list(range(n - spec.clip_frames, n))
    if spec.model == "multiplier":
        return sorted({int(a) for a in anchor_frames(n, spec.frames, spec.flow_fields)})
    return [n - 1]


def sweep_horizon(recipe: Recipe, spec: InputSpec) -> int:
    """Frames per sweep window: the model's horizon, or the stored one when JPEG frames of that size
    cannot be round-tripped on their own (see the module doc)."""
    if recipe.jpeg and recipe.build.size % JPEG_MCU != 0 and spec.model != "temporal":
        return recipe.stored_horizon
    return spec.horizon


class InputMaker:
    """Extracted window -> the eval transform's tensors, through the dataset's codec round trip."""

    def __init__(self, recipe: Recipe, spec: InputSpec):
        if spec.augment:
            raise ValueError("prediction inputs are made without augmentation")
        self.recipe = recipe
        self.spec = spec
        self.transform = ModelInputs(spec)
        self.rng = np.random.default_rng(0)  # unused without augmentation; the transform wants one
        self.whole = recipe.jpeg and recipe.build.size % JPEG_MCU != 0
        self.sampling = str(getattr(recipe.build, "jpeg_sampling", "444"))
        # 4:4:4 has no chroma upsampling: a frame decodes alone exactly as inside its strip
        # (tests/lctrain/test_predict_units.py), so it is round-tripped alone, without its neighbours.
        self.alone = self.sampling == "444"
        self.cache: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self.round_trips = 0

    def _jpeg(self, strip: np.ndarray) -> np.ndarray:
        self.round_trips += 1
        _, data = encode_rgb(strip, "jpg", self.recipe.build.jpeg_quality, self.sampling)
        return decode_rgb("jpg", data, strip.shape[0])

    def rgb(self, ex: Extracted) -> np.ndarray:
        """The window's frames as the dataset's decoder returns them (those the model reads)."""
        n = ex.rgb.shape[0]
        if not self.recipe.jpeg:
            return ex.rgb  # png / npy: lossless
        if self.whole:
            if n != self.recipe.stored_horizon:
                raise ValueError(f"a {n}-frame window cannot be round-tripped as the stored "
                                 f"{self.recipe.stored_horizon}-frame strip")
            return self._jpeg(ex.rgb)
        # Only the frames the eval transform reads are written (it reads no other): the rest of
        # the window is left unset rather than copied, a window's frames being ~20x those read.
        out = np.empty_like(ex.rgb)
        for i in frames_read(self.spec, n):
            last = i == n - 1  # a window ends where its stored window ends: no frame below
            lo = i if self.alone else i - 1
            if lo < 0:
                if n != self.recipe.stored_horizon:
                    raise ValueError("the first frame of a window shorter than the stored one has no neighbour above")
                lo = 0
            hi = i if last or self.alone else i + 1
            f = ex.window.first + i
            key = (ex.window.track_id, f, last and not self.alone, tuple(r.box for r in ex.rois[lo : hi + 1]))
            frame = self.cache.get(key)
            if frame is None:
                frame = self._jpeg(ex.rgb[lo : hi + 1])[i - lo]
                self.cache[key] = frame
                if len(self.cache) > _CACHE_FRAMES:
                    self.cache.popitem(last=False)
            else:
                self.cache.move_to_end(key)
            out[i] = frame
        return out

    def __call__(self, ex: Extracted) -> dict:
        # The stored codes as a reader of the dataset hands them over: the transform dequantises
        # only the fields it uses (elementwise, so the tensors equal those of the whole window
        # dequantised first); the sample json's boxes, as lcprep.format.meta writes them, for the
        # trajectory input.
        meta = {"boxes": [[float(v) for v in b] for b in ex.window.boxes]}
        sample = CodedSample(ex.window.key, self.rgb(ex), ex.flow_codes, float(self.recipe.build.flow.bound), 0, meta)
        return self.transform(sample, self.rng)

    def items(self, extracted: Iterator[Extracted]) -> Iterator[tuple[Extracted, dict]]:
        for ex in extracted:
            yield ex, self(ex)
