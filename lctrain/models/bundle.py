"""A model kind as the trainer sees it: named parts, each with its inputs, loss and optimiser.

- disjoint: parts "spatial" and "temporal" (CNN-M each), trained separately, fused by averaging
  softmax scores;
- spatial / temporal: one CNN-M part (the ablation baselines);
- multiplier: one part holding both ResNet streams; loss w CE(appearance) + CE(motion), w = 1 by
  default (the official st-resnet sums the two streams' losses; Biparva's port uses w = 0.75).
- trajectory: one MLP part on the box trajectory from the sample json (the kinematic baseline).
- framepool / r2plus1d: one part on a clip of the horizon's last T RGB frames (models/video.py):
  a small 2D CNN max-pooled over space and time, or R(2+1)D-18 (torchvision names);
- fused: one part holding a clip net (``fused_visual``) and the trajectory MLP, joined by ``fusion``;
  loss CE(fused) + CE(visual) + CE(trajectory), prediction the fused softmax.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from lcprep.errors import ConfigError
from lctrain import MODELS

from .multiplier import SpatioTemporalMultiplier
from .resnet import load_pretrained
from .trajectory import TrajectoryNet
from .two_stream import late_fusion, spatial_stream, temporal_stream
from .video import VISUAL_NETS, FusedNet, VideoResNet, load_video_pretrained, visual_net

CLIP_MODELS = ("framepool", "r2plus1d", "fused")  # read the last T RGB frames as a (T, 3, S, S) clip
# Dropout before the classifier(s) when --dropout is not given: CNN-M as Simonyan & Zisserman's
# spatial net, the multiplier as the official st-resnet (STMulNet.m: dropout 0.8).
DEFAULT_DROPOUT = {"disjoint": 0.5, "spatial": 0.5, "temporal": 0.5, "multiplier": 0.8, "trajectory": 0.5,
                   "framepool": 0.5, "r2plus1d": 0.5, "fused": 0.5}


@dataclass(frozen=True)
class ModelConfig:
    model: str
    num_classes: int = 3
    flow_fields: int = 10
    width: float = 1.0  # 1.0 = the paper's CNN-M-2048 / ResNet-50 (base width 64)
    resnet_layers: tuple[int, ...] = (3, 4, 6, 3)
    dropout: float = 0.5
    gating: bool = True
    temporal_conv: bool = True
    input_size: int = 112
    cnn_init: str = "kaiming"  # kaiming | pytorch (CNN-M only)
    st_pool: str = "time-first"  # time-first | space-first (multiplier only)
    appearance_loss_weight: float = 1.0  # multiplier only
    horizon: int = 20  # the trajectory model's input length
    fused_visual: str = "framepool"  # the clip net of the fused model
    clip_pool: str = "global"  # FramePool's pooling: global | grid | grid-halves (models/video.CLIP_POOLS)
    fusion: str = "evidence"  # the fused model's join of its branches (models/video.FUSIONS)

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}


@dataclass
class PretrainedSpec:
    rgb: str | None = None  # ResNet-50 (multiplier) or R(2+1)D-18 (r2plus1d, fused with it) state_dict
    flow: str | None = None
    flow_from_rgb: bool = False  # cross-modality init of the flow stream from the RGB file
    notes: list[str] = field(default_factory=list)


def part_names(model: str) -> tuple[str, ...]:
    if model == "disjoint":
        return ("spatial", "temporal")
    if model in ("spatial", "temporal", "multiplier", "trajectory", *CLIP_MODELS):
        return (model,)
    raise ConfigError(f"--model {model!r}: choose from {', '.join(MODELS)}")


def build_parts(cfg: ModelConfig) -> dict[str, nn.Module]:
    """The model's parts; a config no part can be built with (frames too small for CNN-M's
    strides) is one ConfigError line, not a traceback."""
    try:
        return _build_parts(cfg)
    except ValueError as exc:
        raise ConfigError(f"--model {cfg.model}: {exc}") from None


def _build_parts(cfg: ModelConfig) -> dict[str, nn.Module]:
    flow_channels = 2 * cfg.flow_fields
    parts: dict[str, nn.Module] = {}
    for name in part_names(cfg.model):
        if name == "spatial":
            parts[name] = spatial_stream(cfg.num_classes, cfg.width, cfg.dropout, cfg.input_size, cfg.cnn_init)
        elif name == "temporal":
            parts[name] = temporal_stream(flow_channels, cfg.num_classes, cfg.width, cfg.dropout, cfg.input_size,
                                          cfg.cnn_init)
        elif name == "trajectory":
            parts[name] = TrajectoryNet(cfg.horizon, cfg.num_classes, cfg.width, cfg.dropout)
        elif name in VISUAL_NETS:
            parts[name] = visual_net(name, cfg.num_classes, cfg.width, cfg.dropout, cfg.clip_pool)
        elif name == "fused":
            if cfg.fused_visual not in VISUAL_NETS:
                raise ConfigError(f"--fused-visual {cfg.fused_visual!r}: choose from {', '.join(VISUAL_NETS)}")
            parts[name] = FusedNet(cfg.fused_visual, cfg.horizon, cfg.num_classes, cfg.width, cfg.dropout,
                                   cfg.clip_pool, cfg.fusion)
        else:
            width = max(1, int(round(64 * cfg.width)))
            parts[name] = SpatioTemporalMultiplier(
                cfg.num_classes, flow_channels, cfg.resnet_layers, width,
                dropout=cfg.dropout, gating=cfg.gating, temporal_conv=cfg.temporal_conv, pool=cfg.st_pool,
            )
    return parts


def load_weights(parts: dict[str, nn.Module], spec: PretrainedSpec) -> list[str]:
    """Apply --pretrained-rgb / --pretrained-flow (torchvision ResNet-50 state_dicts)."""
    notes: list[str] = []
    if not (spec.rgb or spec.flow):
        return notes
    video = parts.get("r2plus1d") or getattr(parts.get("fused"), "visual", None)
    if isinstance(video, VideoResNet):
        if spec.flow or spec.flow_from_rgb:
            raise ConfigError("--pretrained-flow/--flow-from-rgb are for the multiplier's motion stream")
        kept = load_video_pretrained(video, _load(spec.rgb), spec.rgb)
        return [f"R(2+1)D from {spec.rgb}" + (f" (kept own {', '.join(kept)})" if kept else "")]
    net = parts.get("multiplier")
    if not isinstance(net, SpatioTemporalMultiplier):
        raise ConfigError("--pretrained-rgb/--pretrained-flow load ResNet-50 state_dicts: use --model multiplier "
                          "(or, for an R(2+1)D-18 file, --model r2plus1d or fused --fused-visual r2plus1d)")
    if spec.rgb:
        kept = load_pretrained(net.appearance, _load(spec.rgb), spec.rgb)
        notes.append(f"appearance stream from {spec.rgb}" + (f" (kept own {', '.join(kept)})" if kept else ""))
    flow_file = spec.flow or (spec.rgb if spec.flow_from_rgb else None)
    if flow_file:
        cross = spec.flow is None or spec.flow_from_rgb
        kept = load_pretrained(net.motion, _load(flow_file), flow_file, cross_modality=cross)
        how = "cross-modality init from " if cross else ""
        notes.append(f"motion stream {how}{flow_file}" + (f" (kept own {', '.join(kept)})" if kept else ""))
    return notes


def _load(path: str) -> dict[str, torch.Tensor]:
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such weights file") from None
    except Exception as exc:  # torch raises many types for a file that is not a state_dict
        raise ConfigError(f"{path}: cannot load as a state_dict ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise ConfigError(f"{path}: expected a state_dict (a dict of tensors), got {type(obj).__name__}")
    return obj


def part_logits(name: str, module: nn.Module, batch: dict) -> list[torch.Tensor]:
    """Logits of one part; the multiplier returns appearance and motion logits."""
    if name == "spatial":
        return [module(batch["spatial"])]
    if name == "temporal":
        return [module(batch["temporal"])]
    if name == "trajectory":
        return [module(batch["trajectory"])]
    if name in VISUAL_NETS:
        return [module(batch["spatial"])]
    if name == "fused":
        return list(module(batch["spatial"], batch["trajectory"]))
    a, m = module(batch["spatial"], batch["temporal"])
    return [a, m]


def part_loss(
    name: str, logits: list[torch.Tensor], labels: torch.Tensor, weight: torch.Tensor | None,
    appearance_loss_weight: float = 1.0,
) -> torch.Tensor:
    if name == "multiplier":
        a, m = logits
        return appearance_loss_weight * F.cross_entropy(a.float(), labels, weight=weight) + F.cross_entropy(
            m.float(), labels, weight=weight
        )
    if name == "fused":
        return sum(F.cross_entropy(x.float(), labels, weight=weight) for x in logits)  # type: ignore[return-value]
    return F.cross_entropy(logits[0].float(), labels, weight=weight)


def scored_logits(name: str, logits: list[torch.Tensor]) -> list[torch.Tensor]:
    """The logits a part's prediction is made from: the fused model's fused logits alone (its
    branch logits are there for the loss); every other part's all of them."""
    return logits[:1] if name == "fused" else logits


def fused_probs(all_logits: list[torch.Tensor]) -> torch.Tensor:
    """Late fusion: average softmax of every stream's logits (one stream: its softmax)."""
    return late_fusion(*all_logits)
