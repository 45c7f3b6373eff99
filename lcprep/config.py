"""Build configuration: every parameter that shapes a dataset, recorded whole into build.json."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

# Farneback defaults used by MMAction2 / video2dataset, fit for 112 px crops.
FARNEBACK_DEFAULTS: dict[str, float | int] = {
    "pyr_scale": 0.5,
    "levels": 3,
    "winsize": 15,
    "iterations": 3,
    "poly_n": 5,
    "poly_sigma": 1.2,
    "flags": 0,
}


@dataclass(frozen=True)
class FlowConfig:
    algorithm: str = "farneback"
    params: dict[str, float | int] = field(default_factory=lambda: dict(FARNEBACK_DEFAULTS))
    bound: float = 20.0  # pixels at the stored size; larger values saturate
    # Flow is computed on the resized S x S grey crops, so pixels are at the stored scale.


@dataclass(frozen=True)
class BuildConfig:
    scales: tuple[int, ...] = (3,)  # ROI enlargement factors k in 1..4
    ttes: tuple[int, ...] = (20,)  # frames before the event frame
    horizon: int = 40  # frames per stored window (max observation horizon)
    size: int = 112  # S: stored crop side
    jitter: int = 0  # extra positive windows ending up to J frames earlier
    nlc_stride: int = 20  # frames between consecutive NLC window ends on a track
    nlc_per_track: int = 8  # cap of NLC windows per track and TTE (0 = no cap)
    nlc_margin: int = 0  # extra frames kept clear of any event around an NLC window
    max_gap: int = 3  # missing detections filled by box interpolation
    event_types: tuple[int, ...] = (3, 4)  # event types that make positives
    categories: tuple[int, ...] = (3, 4, 6, 8)  # vehicle categories kept
    split_by: str = "track"  # "track" or "drive"
    val_fraction: float = 0.15
    seed: int = 0
    frame_offset: int = 0  # video frame = label frame + offset
    rgb_codec: str = "jpg"
    flow_codec: str = "png"  # by measurement: docs/performance.md "Build: codecs"
    jpeg_quality: int = 90
    shard_max_samples: int = 256
    shard_max_bytes: int = 256 * 1024 * 1024
    min_shards: int = 8  # per split when there are enough samples: enough for 8 readers
    flow: FlowConfig = field(default_factory=FlowConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    def fingerprint(self) -> str:
        """sha256 of the canonical JSON of the config: same config, same fingerprint."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()
