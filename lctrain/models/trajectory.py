"""The kinematic baseline: a small MLP on the window's box trajectory alone (no pixels).

Input (B, N, 4): per frame the box centre offset from the last box's centre and the box size, in
units of the last box (lctrain.transforms.box_trajectory). Two hidden layers are enough for what
it is meant to show: how much of the label lateral box motion alone carries, beside which the
visual models' gain from appearance and flow can be read.
"""

from __future__ import annotations

import torch
from torch import nn

FEATURES = 4
HIDDEN = 128  # at width 1.0


class TrajectoryNet(nn.Module):
    def __init__(self, horizon: int, num_classes: int = 3, width: float = 1.0, dropout: float = 0.5):
        super().__init__()
        hidden = max(8, int(round(HIDDEN * width)))
        self.horizon = horizon
        self.net = nn.Sequential(
            nn.Flatten(),
            nn.Linear(horizon * FEATURES, hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(hidden, hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(hidden, num_classes),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.float())
