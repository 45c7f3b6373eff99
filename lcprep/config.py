"""Build configuration: every parameter that shapes a dataset, recorded whole into build.json."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from lcprep.errors import ConfigError, shown

SPLIT_BY = ("track", "drive")  # what keeps windows together on one side of the train/val split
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
# DIS presets by name; params {"preset": 0|1|2} (OpenCV's ULTRAFAST, FAST, MEDIUM).
DIS_DEFAULTS: dict[str, float | int] = {"preset": 1}
ALGORITHMS: dict[str, dict[str, float | int]] = {"farneback": FARNEBACK_DEFAULTS, "dis": DIS_DEFAULTS}
# Upper bounds of a build's numbers (also the command lines' option bounds, lcprep.clikit): far
# above any real use, low enough that a typo cannot ask for terabytes.
MAX_TTE = 10_000  # frames before the event (1000 s at 10 Hz)
MAX_HORIZON = 1_000  # frames per window
MAX_SIZE = 2_048  # pixels per side of a stored crop
MAX_OFFSET = 100_000  # frames between video and labels
POSITIVE_TYPES = {3: 1, 4: 2}  # event type -> class (LLC, RLC)
# Member codecs a build may choose (lcprep.format.sample encodes and decodes them).
RGB_CODECS = ("jpg", "png", "npy")
FLOW_CODECS = ("npy", "png")
# Where a window's ROI is cut: "vehicle" (the paper's: around each frame's box) or "last" (one ROI
# for the whole window, around its last frame's box).
ROI_ANCHORS = ("vehicle", "last")
# The remap's kernel where frames are undistorted: "linear" (the default: the build's CPU 1.1x that
# without undistortion, and the same pixels on every OpenCV) or "cubic" (the toolkit's kernel, 1.3x;
# its pixels under OpenCV 3.4-4.x). Crops of the two stay 48-60 dB apart, far closer than the JPEG
# round trip of rgb.jpg: docs/performance.md, "Lens undistortion".
UNDISTORT_INTERPS = ("linear", "cubic")
# The kernel of a build recorded before "linear" became the default: its config has no
# undistort_interp and its undistorted drives' records no "kernel" (lctrain.data.recipe).
LEGACY_UNDISTORT_INTERP = "cubic"
# Fields recorded (build.json, manifests, state, fingerprint) only when they differ from these
# defaults, so that a build without them writes the bytes it wrote before they existed.
RECORDED_WHEN_USED: dict[str, Any] = {"roi_anchor": "vehicle", "mark_target": False, "undistort_interp": "linear"}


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
    # A positive window that also holds another lane change of the same vehicle: "keep" (listed in
    # the sample json's other_events) or "skip" (recorded as other-event-in-window).
    positives_with_other_events: str = "keep"
    categories: tuple[int, ...] = (3, 4, 6, 8)  # vehicle categories kept
    split_by: str = "track"  # "track" or "drive"
    val_fraction: float = 0.15
    seed: int = 0
    frame_offset: int = 0  # video frame = label frame + offset
    # Lens undistortion of the frames before cropping: "auto" decides per drive from the data
    # (raw video: undistorted, as the toolkit does), "on" always, "off" never.
    undistort: str = "auto"
    undistort_interp: str = "linear"  # UNDISTORT_INTERPS; recorded only when used (RECORDED_WHEN_USED)
    rgb_codec: str = "jpg"
    flow_codec: str = "png"  # by measurement: docs/performance.md "Build: codecs"
    jpeg_quality: int = 90
    jpeg_sampling: str = "444"  # rgb.jpg chroma: "444" (by measurement: performance.md) or "420"
    shard_max_samples: int = 256
    shard_max_bytes: int = 256 * 1024 * 1024
    min_shards: int = 8  # per split when there are enough samples: enough for 8 readers
    flow: FlowConfig = field(default_factory=FlowConfig)
    # Liang, Wang & Bhalerao (ECCV-W 2022)'s inputs; both recorded only when used
    # (RECORDED_WHEN_USED). roi_anchor: ROI_ANCHORS. mark_target: the target's box drawn into each
    # RGB frame (lcprep.pipeline.mark).
    roi_anchor: str = "vehicle"
    mark_target: bool = False

    def to_dict(self) -> dict:
        d = asdict(self)
        for k, default in RECORDED_WHEN_USED.items():
            if d[k] == default and type(d[k]) is type(default):
                del d[k]
        return d

    def fingerprint(self) -> str:
        """sha256 of the canonical JSON of the config: same config, same fingerprint."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BuildConfig:
        """The config recorded in state.json / build.json / a manifest (lists back to tuples)."""
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k != "flow"}
        flow = FlowConfig(**d["flow"]) if "flow" in d else FlowConfig()
        return cls(**values, flow=flow)

    def validate(self) -> BuildConfig:
        """Every check a config must pass before a build, a split task or a plan uses it; all
        problems in one ConfigError, each naming its option. Returns the config."""
        problems = _plan_problems(self) + _pixel_problems(self)
        if problems:
            raise ConfigError("; ".join(problems))
        return self


def _plan_problems(config: BuildConfig) -> list[str]:
    """What the planner needs (windows, labels, split), naming the command-line flag of each field."""
    problems = []
    if not 2 <= config.horizon <= MAX_HORIZON:
        problems.append(f"--horizon must be within 2..{MAX_HORIZON} (flow needs two frames), got {config.horizon}")
    if not config.ttes or any(not 0 <= t <= MAX_TTE for t in config.ttes):
        problems.append(f"--tte values must be within 0..{MAX_TTE}, got {shown(config.ttes)}")
    if len(set(config.ttes)) != len(config.ttes):
        problems.append(f"--tte values repeat: {list(config.ttes)}")
    if config.jitter < 0:
        problems.append(f"--jitter must be >= 0, got {config.jitter}")
    if config.max_gap < 0:
        problems.append(f"--max-gap must be >= 0, got {config.max_gap}")
    if config.nlc_stride < 1:
        problems.append(f"--nlc-stride must be >= 1, got {config.nlc_stride}")
    if config.nlc_per_track < 0:
        problems.append(f"--nlc-per-track must be >= 0 (0 = no cap), got {config.nlc_per_track}")
    if config.nlc_margin < 0:
        problems.append(f"--nlc-margin must be >= 0, got {config.nlc_margin}")
    bad = sorted(set(config.event_types) - set(POSITIVE_TYPES))
    if bad:
        problems.append(
            f"--event-types {bad} have no class; only 3 (LLC) and 4 (RLC) make positives"
        )
    if config.positives_with_other_events not in ("keep", "skip"):
        problems.append(
            f"--positives-with-other-events must be keep or skip, got {config.positives_with_other_events!r}"
        )
    if config.split_by not in SPLIT_BY:
        problems.append(f"--split-by must be one of {SPLIT_BY}, got {config.split_by!r}")
    if not 0.0 <= config.val_fraction <= 1.0:
        problems.append(f"--val-fraction must be within 0..1, got {config.val_fraction}")
    return problems


def _pixel_problems(config: BuildConfig) -> list[str]:
    """What the extractor and packer need (scales, sizes, codecs, flow, shards)."""
    problems = []
    if config.roi_anchor not in ROI_ANCHORS:
        problems.append(f"--roi-anchor must be one of {', '.join(ROI_ANCHORS)}, got {config.roi_anchor!r}")
    if not isinstance(config.mark_target, bool):
        problems.append(f"--mark-target must be true or false, got {config.mark_target!r}")
    if config.undistort not in ("auto", "on", "off"):
        problems.append(f"--undistort must be auto, on or off, got {config.undistort!r}")
    if config.undistort_interp not in UNDISTORT_INTERPS:
        problems.append(f"--undistort-interp must be one of {', '.join(UNDISTORT_INTERPS)}, "
                        f"got {config.undistort_interp!r}")
    if config.jpeg_sampling not in ("444", "420"):
        problems.append(f"--jpeg-sampling must be 444 or 420, got {config.jpeg_sampling!r}")
    if not config.scales or any(s not in (1, 2, 3, 4) for s in config.scales):
        problems.append(f"--roi: scales must be among x1, x2, x3, x4, got {list(config.scales)}")
    if len(set(config.scales)) != len(config.scales):
        problems.append(f"--roi: scales repeat: {list(config.scales)}")
    if not 8 <= config.size <= MAX_SIZE:
        problems.append(f"--size must be within 8..{MAX_SIZE}, got {config.size}")
    if config.rgb_codec not in RGB_CODECS:
        problems.append(f"--rgb-codec must be one of {', '.join(RGB_CODECS)}, got {config.rgb_codec!r}")
    if config.flow_codec not in FLOW_CODECS:
        problems.append(f"--flow-codec must be one of {', '.join(FLOW_CODECS)}, got {config.flow_codec!r}")
    if not 1 <= config.jpeg_quality <= 100:
        problems.append(f"--jpeg-quality must be within 1..100, got {config.jpeg_quality}")
    if not config.flow.bound > 0:
        problems.append(f"--flow-bound must be > 0, got {config.flow.bound}")
    if config.shard_max_samples < 1 or config.shard_max_bytes < 1 or config.min_shards < 1:
        problems.append("--shard-max-samples, --shard-max-bytes and --min-shards must be >= 1")
    if config.flow.algorithm not in ALGORITHMS:
        problems.append(f"--flow: expected one of {sorted(ALGORITHMS)}, got {config.flow.algorithm!r}")
    else:
        extra = sorted(set(config.flow.params) - set(ALGORITHMS[config.flow.algorithm]))
        if extra:
            problems.append(f"--flow-param: {', '.join(extra)} not a parameter of {config.flow.algorithm}")
        else:
            params = {**ALGORITHMS[config.flow.algorithm], **config.flow.params}
            problems += flow_param_problems(config.flow.algorithm, params)
    return problems


def flow_param_problems(algorithm: str, p: dict[str, float | int]) -> list[str]:
    """What is wrong with the values of a flow algorithm's (complete) parameters."""
    problems = []
    if algorithm == "farneback":
        if not 0 < float(p["pyr_scale"]) < 1:
            problems.append(f"--flow-param pyr_scale: expected 0 < v < 1, got {p['pyr_scale']}")
        # Upper bounds: OpenCV's own (levels) or far past any useful value (a window of 255 px on
        # a 112 px crop); NaN and inf fail every comparison here.
        for k, most in (("levels", 32), ("winsize", 255), ("iterations", 100), ("poly_n", 7)):
            if not 1 <= int(p[k]) <= most:
                problems.append(f"--flow-param {k}: expected an integer within 1..{most}, got {p[k]}")
        if not 0 < float(p["poly_sigma"]) <= 10:
            problems.append(f"--flow-param poly_sigma: expected 0 < v <= 10, got {p['poly_sigma']}")
        if int(p["poly_n"]) not in (5, 7):
            problems.append(f"--flow-param poly_n: expected 5 or 7, got {p['poly_n']}")
    elif algorithm == "dis" and int(p["preset"]) not in (0, 1, 2):
        problems.append(f"--flow-param preset: expected 0, 1 or 2, got {p['preset']}")
    return problems


def field_names() -> tuple[str, ...]:
    """BuildConfig's fields, in order (the command line maps options of these names onto them)."""
    return tuple(f.name for f in fields(BuildConfig))
