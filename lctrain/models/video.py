"""Nets on short RGB clips (T frames of the horizon), for cues that blink: a turn indicator is lit
in about half of the frames (1.5 Hz at 10 fps in the synthetic drives), so a single frame misses
it about half of the time.

- ``VideoResNet`` / ``r2plus1d_18``: R(2+1)D-18 (Tran et al., CVPR 2018), written like
  torchvision/models/video/resnet.py with the same module names: at ``width=1.0``
  ``r2plus1d_18().state_dict()`` has exactly the keys and shapes of torchvision's
  ``r2plus1d_18()``, so a user's Kinetics-400 weights file loads with ``load_video_pretrained``
  (the 400-way fc is kept at its own init). Nothing is downloaded. Input (B, T, 3, H, W), the
  clip as lctrain's transforms give it (ImageNet mean/std; Kinetics weights were trained with
  mean (0.432, 0.395, 0.376), std (0.228, 0.221, 0.217), close enough to fine-tune from).
  ``width`` scales every stage (0.25: 16 base channels, for CPU).
- ``FramePool``: one small 2D CNN on every frame of the clip, max over time at each place (lit in
  any frame), then max over space: over the whole map (``pool="global"``), or over each cell of a
  3 x 3 grid (``pool="grid"``), which keeps where a lit lamp is, the left or the right of the
  vehicle (LLC or RLC), instead of leaving it to the features; ``pool="grid-halves"`` takes the
  max over time of each half of the clip apart, so the fc sees where things were early and late
  (which way the vehicle drifts in an ROI held still, ``lcprep build --roi-anchor last``);
  dropout, fc.
- ``FusedNet``: a visual net and the kinematic TrajectoryNet fused late, trained as one model:
  its logits are the sum of the two nets' logits (a product of their softmaxes), trained with
  CE(fused) plus each branch's own CE, so neither branch can coast on the other (bundle.part_loss).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from lcprep.errors import ConfigError

from .trajectory import TrajectoryNet


def _scaled(c: int, width: float) -> int:
    return max(1, int(round(c * width)))


class Conv2Plus1D(nn.Sequential):
    """A 3D conv factored into a spatial (1 x 3 x 3) and a temporal (3 x 1 x 1) one."""

    def __init__(self, in_planes: int, out_planes: int, midplanes: int, stride: int = 1, padding: int = 1):
        super().__init__(
            nn.Conv3d(in_planes, midplanes, kernel_size=(1, 3, 3), stride=(1, stride, stride),
                      padding=(0, padding, padding), bias=False),
            nn.BatchNorm3d(midplanes),
            nn.ReLU(inplace=True),
            nn.Conv3d(midplanes, out_planes, kernel_size=(3, 1, 1), stride=(stride, 1, 1),
                      padding=(padding, 0, 0), bias=False),
        )


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        # The (2+1)D factorisation keeps the parameter count of a full 3x3x3 conv (Tran et al.).
        midplanes = (inplanes * planes * 3 * 3 * 3) // (inplanes * 3 * 3 + 3 * planes)
        self.conv1 = nn.Sequential(Conv2Plus1D(inplanes, planes, midplanes, stride), nn.BatchNorm3d(planes),
                                   nn.ReLU(inplace=True))
        self.conv2 = nn.Sequential(Conv2Plus1D(planes, planes, midplanes), nn.BatchNorm3d(planes))
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        residual = x if self.downsample is None else self.downsample(x)
        out = self.conv2(self.conv1(x))
        return self.relu(out + residual)


class R2Plus1dStem(nn.Sequential):
    """(1 x 7 x 7) /2 spatial conv to 45 channels, then (3 x 1 x 1) temporal conv to 64 (at width 1)."""

    def __init__(self, width: float = 1.0):
        mid, out = _scaled(45, width), _scaled(64, width)
        super().__init__(
            nn.Conv3d(3, mid, kernel_size=(1, 7, 7), stride=(1, 2, 2), padding=(0, 3, 3), bias=False),
            nn.BatchNorm3d(mid),
            nn.ReLU(inplace=True),
            nn.Conv3d(mid, out, kernel_size=(3, 1, 1), stride=(1, 1, 1), padding=(1, 0, 0), bias=False),
            nn.BatchNorm3d(out),
            nn.ReLU(inplace=True),
        )


class VideoResNet(nn.Module):
    """torchvision's VideoResNet with (2+1)D blocks; stage i has ``64 * width * 2**i`` planes.
    Stages 2-4 halve time as well as space (stride 2 in the temporal conv and the shortcut)."""

    def __init__(self, layers: Sequence[int] = (2, 2, 2, 2), num_classes: int = 3, width: float = 1.0,
                 dropout: float = 0.0):
        super().__init__()
        base = _scaled(64, width)
        self.inplanes = base
        self.stem = R2Plus1dStem(width)
        self.layer1 = self._make_layer(base, layers[0], stride=1)
        self.layer2 = self._make_layer(base * 2, layers[1], stride=2)
        self.layer3 = self._make_layer(base * 4, layers[2], stride=2)
        self.layer4 = self._make_layer(base * 8, layers[3], stride=2)
        self.avgpool = nn.AdaptiveAvgPool3d((1, 1, 1))
        self.dropout = nn.Dropout(dropout)  # no parameters: state_dict keys stay torchvision's
        self.fc = nn.Linear(base * 8 * BasicBlock.expansion, num_classes)
        for m in self.modules():
            if isinstance(m, nn.Conv3d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm3d):
                nn.init.constant_(m.weight, 1)
                nn.init.constant_(m.bias, 0)
            elif isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, 0, 0.01)
                nn.init.constant_(m.bias, 0)

    def _make_layer(self, planes: int, blocks: int, stride: int = 1) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes * BasicBlock.expansion:
            downsample = nn.Sequential(
                nn.Conv3d(self.inplanes, planes * BasicBlock.expansion, kernel_size=1, stride=(stride, stride, stride),
                          bias=False),
                nn.BatchNorm3d(planes * BasicBlock.expansion),
            )
        units = [BasicBlock(self.inplanes, planes, stride, downsample)]
        self.inplanes = planes * BasicBlock.expansion
        units += [BasicBlock(self.inplanes, planes) for _ in range(1, blocks)]
        return nn.Sequential(*units)

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        """clip (B, T, 3, H, W) -> logits (B, classes)."""
        x = self.stem(clip.transpose(1, 2))  # torchvision's layout is (B, C, T, H, W)
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.fc(self.dropout(torch.flatten(self.avgpool(x), 1)))


def r2plus1d_18(num_classes: int = 3, width: float = 1.0, dropout: float = 0.0) -> VideoResNet:
    return VideoResNet((2, 2, 2, 2), num_classes, width, dropout)


def load_video_pretrained(net: VideoResNet, state: dict[str, torch.Tensor], source: str) -> list[str]:
    """Load a torchvision-style R(2+1)D state_dict (e.g. Kinetics-400) into ``net``; returns the keys
    left at their init (the fc when its class count differs). Anything else that does not match is
    a one-line error naming ``source``."""
    state = dict(state)
    if "state_dict" in state and isinstance(state["state_dict"], dict):
        state = dict(state["state_dict"])
    own = net.state_dict()
    kept = []
    for key in ("fc.weight", "fc.bias"):
        if key in state and state[key].shape != own[key].shape:
            state[key] = own[key]
            kept.append(key)
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise ConfigError(f"{source}: not a state_dict of this R(2+1)D net: missing {missing[:5]}, "
                          f"unexpected {unexpected[:5]}")
    bad = [k for k in own if tuple(state[k].shape) != tuple(own[k].shape)]
    if bad:
        raise ConfigError(f"{source}: {bad[0]} has shape {tuple(state[bad[0]].shape)}, this net needs "
                          f"{tuple(own[bad[0]].shape)} (--width must be 1 for torchvision's r2plus1d_18 weights)")
    net.load_state_dict(state, strict=True)
    return kept


# --clip-pool: (cells of the spatial max, spans of the max over time the clip is cut into)
CLIP_POOLS = {"global": ((1, 1), 1), "grid": ((3, 3), 1), "grid-halves": ((3, 3), 2)}


class FramePool(nn.Module):
    """A 2D CNN per frame (``len(widths)`` conv 3x3 /2 + BN + ReLU layers), max over time, then
    over space (the whole map, or each cell of a grid: ``CLIP_POOLS``), dropout, fc."""

    def __init__(self, num_classes: int = 3, width: float = 1.0, dropout: float = 0.5,
                 widths: Sequence[int] = (32, 64, 128, 256), pool: str = "global"):
        super().__init__()
        if pool not in CLIP_POOLS:
            raise ConfigError(f"--clip-pool {pool!r}: choose from {', '.join(CLIP_POOLS)}")
        self.cells, self.spans = CLIP_POOLS[pool]
        layers: list[nn.Module] = []
        c_in = 3
        for c in widths:
            c = _scaled(c, width)
            layers += [nn.Conv2d(c_in, c, kernel_size=3, stride=2, padding=1, bias=False), nn.BatchNorm2d(c),
                       nn.ReLU(inplace=True)]
            c_in = c
        self.features = nn.Sequential(*layers)
        self.dropout = nn.Dropout(dropout)
        self.fc = nn.Linear(c_in * self.cells[0] * self.cells[1] * self.spans, num_classes)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, clip: torch.Tensor) -> torch.Tensor:
        """clip (B, T, 3, H, W) -> logits (B, classes)."""
        b, t = clip.shape[:2]
        x = self.features(clip.flatten(0, 1))  # (B*T, C, h, w)
        x = x.view(b, t, *x.shape[1:])
        # max is exact, so the order of the two maxes is free; a clip of T frames is cut as
        # torch.tensor_split does (the first spans get the extra frame)
        x = torch.cat([part.amax(dim=1) for part in torch.tensor_split(x, self.spans, dim=1)], dim=1)
        x = x.amax(dim=(2, 3)) if self.cells == (1, 1) else torch.flatten(F.adaptive_max_pool2d(x, self.cells), 1)
        return self.fc(self.dropout(x))


VISUAL_NETS = ("framepool", "r2plus1d")


def visual_net(kind: str, num_classes: int = 3, width: float = 1.0, dropout: float = 0.5,
               pool: str = "global") -> nn.Module:
    """A clip net; ``pool`` is FramePool's (R(2+1)D averages over its whole output)."""
    if kind == "framepool":
        return FramePool(num_classes, width, dropout, pool=pool)
    if kind == "r2plus1d":
        return r2plus1d_18(num_classes, width, dropout)
    raise ConfigError(f"visual net {kind!r}: choose from {', '.join(VISUAL_NETS)}")


# --fusion: how FusedNet joins its branches' logits
FUSIONS = ("sum", "evidence")


def evidence_fusion(visual: torch.Tensor, trajectory: torch.Tensor) -> torch.Tensor:
    """trajectory's logits plus the visual net's evidence *for* each lane-change class: its margin
    over NLC (class 0) where positive, 0 elsewhere. A clip without a visible cue (no blinker, or a
    lamp hidden behind a nearer vehicle) then leaves the kinematic decision as it is, instead of
    voting it down; a lit lamp still adds its margin."""
    margins = torch.relu(visual[:, 1:] - visual[:, :1])
    return trajectory + torch.cat([torch.zeros_like(visual[:, :1]), margins], dim=1)


class FusedNet(nn.Module):
    """A clip net and the trajectory MLP; ``forward`` returns (fused, visual, trajectory) logits,
    fused = ``evidence_fusion`` (the default; class 0 must be NLC) or visual + trajectory
    (``fusion="sum"``, lctrain's fused model before the anticipation study's seventh recipe)."""

    def __init__(self, visual: str, horizon: int, num_classes: int = 3, width: float = 1.0, dropout: float = 0.5,
                 pool: str = "global", fusion: str = "evidence"):
        super().__init__()
        if fusion not in FUSIONS:
            raise ConfigError(f"--fusion {fusion!r}: choose from {', '.join(FUSIONS)}")
        self.visual_kind = visual
        self.fusion = fusion
        self.visual = visual_net(visual, num_classes, width, dropout, pool)
        self.trajectory = TrajectoryNet(horizon, num_classes, 1.0, dropout)

    def forward(self, clip: torch.Tensor, trajectory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        v = self.visual(clip)
        t = self.trajectory(trajectory)
        return (v + t if self.fusion == "sum" else evidence_fusion(v, t)), v, t
