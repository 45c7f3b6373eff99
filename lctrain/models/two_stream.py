"""Disjoint two-stream ConvNet (Simonyan & Zisserman 2014) and its single-stream baselines.

Each stream is a CNN-M-2048 trained on its own (its own loss and optimiser); at test time the
streams are fused late by averaging their softmax scores. The spatial-only and temporal-only
baselines are one of those streams alone.
"""

from __future__ import annotations

import torch
from torch import nn

from .cnn_m import cnn_m_2048


def spatial_stream(
    num_classes: int = 3, width: float = 1.0, dropout: float = 0.5, input_size: int = 112, init: str = "kaiming"
) -> nn.Module:
    return cnn_m_2048(3, num_classes, width=width, lrn2=True, dropout=dropout, input_size=input_size, init=init)


def temporal_stream(
    flow_channels: int = 20, num_classes: int = 3, width: float = 1.0, dropout: float = 0.5, input_size: int = 112,
    init: str = "kaiming",
) -> nn.Module:
    return cnn_m_2048(flow_channels, num_classes, width=width, lrn2=False, dropout=dropout, input_size=input_size,
                      init=init)


class DisjointTwoStream(nn.Module):
    """Holds both streams; ``forward`` is the late fusion (inference). Training uses each stream."""

    def __init__(
        self, flow_channels: int = 20, num_classes: int = 3, width: float = 1.0, dropout: float = 0.5,
        input_size: int = 112
    ):
        super().__init__()
        self.spatial = spatial_stream(num_classes, width, dropout, input_size)
        self.temporal = temporal_stream(flow_channels, num_classes, width, dropout, input_size)

    def forward(self, rgb: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
        """Fused class probabilities: the mean of the two streams' softmax scores."""
        return late_fusion(self.spatial(rgb), self.temporal(flow))


def late_fusion(*logits: torch.Tensor) -> torch.Tensor:
    return torch.stack([torch.softmax(x.float(), dim=1) for x in logits]).mean(dim=0)
