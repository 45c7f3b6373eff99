"""Spatiotemporal multiplier network (Feichtenhofer, Pinz & Wildes, CVPR 2017), as published.

Two ResNet streams, appearance (RGB) and motion (flow stacks), read T frames each as a batch of
B*T images. Around unit ``gated_unit`` (default 1, the official "b" unit) of each of the four
stages:

- motion -> appearance multiplicative gating inside the residual branch, the seed paper's Eq. 1
  ``x_{l+1} = f(x_l) + F(x_l * f(x^m_l))`` and the official st-resnet graph (``dagnn.Mul`` of the
  appearance ``res{2..5}a`` by the motion ``res{2..5}a_relu``, fed into ``res{2..5}b_branch2a``):
  the residual branch of appearance unit b reads the appearance stream's PRE-ReLU residual sum of
  unit a times the motion stream's post-ReLU output of unit a; unit b's shortcut carries the
  ungated post-ReLU appearance. x_m is not detached, so the appearance loss also trains the motion
  stream (``backPropInput=[1 1]``);
- a temporal convolution (kernel 3 x 1 x 1, pad 1, C -> C, no bias) after the ReLU of the unit's
  3x3 conv, in both streams, initialised as the identity ([0, 1, 0] x I_C), with no BN after it
  (official code), so at initialisation the network computes exactly the per-frame ResNets.

Head per stream, ``pool="time-first"`` (official, ``addPool3D=2``): max over time of the last
stage's feature maps, then global spatial average pool, dropout, fc; ``pool="space-first"``
(Biparva's port) averages over space first, then takes the max over time. The two streams'
logits are returned; the loss and the prediction (the average of the two softmaxes) are the
trainer's (lctrain.models.bundle).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .resnet import ResNet

POOLS = ("time-first", "space-first")


class TemporalConv(nn.Module):
    """A 3x1x1 convolution over time on (B*T, C, H, W) features, identity-initialised."""

    def __init__(self, channels: int, kernel: int = 3):
        super().__init__()
        self.conv = nn.Conv3d(channels, channels, (kernel, 1, 1), padding=(kernel // 2, 0, 0), bias=False)
        self.reset_identity()

    def reset_identity(self) -> None:
        with torch.no_grad():
            self.conv.weight.zero_()
            k = self.conv.weight.shape[2] // 2
            self.conv.weight[:, :, k, 0, 0] = torch.eye(self.conv.weight.shape[0])

    def forward(self, x: torch.Tensor, frames: int) -> torch.Tensor:
        bt, c, h, w = x.shape
        y = x.view(bt // frames, frames, c, h, w).transpose(1, 2)
        y = self.conv(y)
        return y.transpose(1, 2).reshape(bt, c, h, w)


class SpatioTemporalMultiplier(nn.Module):
    def __init__(
        self,
        num_classes: int = 3,
        flow_channels: int = 20,
        layers: Sequence[int] = (3, 4, 6, 3),
        width: int = 64,
        gated_unit: int = 1,
        temporal_unit: int = 1,
        dropout: float = 0.8,
        gating: bool = True,
        temporal_conv: bool = True,
        pool: str = "time-first",
    ):
        super().__init__()
        if min(layers) <= max(gated_unit, temporal_unit):
            raise ValueError(f"every stage needs more than {max(gated_unit, temporal_unit)} units, got "
                             f"layers={tuple(layers)}")
        if gating and gated_unit < 1:
            raise ValueError("gated_unit must be at least 1: the gate reads the residual sum of the unit before it")
        if pool not in POOLS:
            raise ValueError(f"pool {pool!r}: choose from {', '.join(POOLS)}")
        self.pool = pool
        self.appearance = ResNet(layers, width, 3, num_classes, dropout=dropout)
        self.motion = ResNet(layers, width, flow_channels, num_classes, dropout=dropout)
        planes = [width * 2**i for i in range(4)]  # the 3x3 conv's channels in each stage
        self.appearance_temporal = nn.ModuleList(TemporalConv(p) for p in planes) if temporal_conv else None
        self.motion_temporal = nn.ModuleList(TemporalConv(p) for p in planes) if temporal_conv else None
        self.gated_unit = gated_unit
        self.temporal_unit = temporal_unit
        self.gating = gating

    def _temporal(self, convs: nn.ModuleList | None, stage: int, unit: int, frames: int):
        if convs is None or unit != self.temporal_unit:
            return None
        conv = convs[stage]
        return lambda y: conv(y, frames)

    def forward(self, rgb: torch.Tensor, flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """rgb (B, T, 3, H, W), flow (B, T, 2L, H, W) -> (appearance logits, motion logits), (B, classes)."""
        b, t = rgb.shape[:2]
        xa = self.appearance.stem(rgb.flatten(0, 1))
        xm = self.motion.stem(flow.flatten(0, 1))
        for s, (stage_a, stage_m) in enumerate(zip(self.appearance.stages, self.motion.stages, strict=True)):
            pre_a = None  # appearance residual sum (before ReLU) of the unit before the gated one
            for u, (unit_a, unit_m) in enumerate(zip(stage_a, stage_m, strict=True)):
                xm_next = unit_m(xm, temporal=self._temporal(self.motion_temporal, s, u, t))
                temporal_a = self._temporal(self.appearance_temporal, s, u, t)
                if self.gating and u == self.gated_unit:
                    # xm is the motion stream's post-ReLU output of the unit before (its input here).
                    xa = unit_a(xa, temporal=temporal_a, branch_input=pre_a * xm)
                elif self.gating and u == self.gated_unit - 1:
                    pre_a = unit_a.residual_sum(xa, temporal=temporal_a)
                    xa = torch.relu(pre_a)  # not in place: pre_a is still needed
                else:
                    xa = unit_a(xa, temporal=temporal_a)
                xm = xm_next
        return self._head(self.appearance, xa, b, t), self._head(self.motion, xm, b, t)

    def _head(self, net: ResNet, x: torch.Tensor, b: int, t: int) -> torch.Tensor:
        if self.pool == "time-first":
            pooled = net.avgpool(x.view(b, t, *x.shape[1:]).max(dim=1).values)
        else:
            pooled = net.avgpool(x).view(b, t, -1).max(dim=1).values
        return net.fc(net.dropout(torch.flatten(pooled, 1)))
