"""The kinematic baseline: a small MLP on the window's box trajectory alone (no pixels).

Input (B, N, 4): per frame the box centre offset from the last box's centre and the box size, in
units of the last box (lctrain.data.transforms.box_trajectory). Two hidden layers are enough for what
it is meant to show: how much of the label lateral box motion alone carries, beside which the
visual models' gain from appearance and flow can be read.

The net first brings its input to unit order: the size ratios become log ratios (0 at the last
frame, as the offsets are) and everything is multiplied by ``INPUT_SCALE``. Raw, the features are
small beside the constant 1 of the size ratios (standard deviation over the training windows of
docs/training.md's synthetic build, x3, horizon 20: lateral offset 0.24 at TTE 0 and 0.10 at
TTE 20, vertical 0.05, size ratios 0.07-0.09 around 1), and the MLP hardly learnt from them: the
grid's trajectory cells, 3 epochs, scored below the majority baseline at TTE 20. On drifts of
that size, 60 full-batch AdamW steps reach loss 0.34 with the scaling and 1.03 without
(tests/lctrain/test_lctrain_models.py::test_trajectory_net_fits_small_drifts_that_raw_features_do_not).
"""

from __future__ import annotations

import torch
from torch import nn

FEATURES = 4
HIDDEN = 128  # at width 1.0
INPUT_SCALE = 10.0  # the features' spread is ~0.05-0.25 (module doc): x10 gives the first layer unit-order input


def normalise_trajectory(x: torch.Tensor) -> torch.Tensor:
    """(B, N, 4) offsets and size ratios -> offsets and log size ratios, times INPUT_SCALE."""
    x = x.float()
    sizes = torch.log(x[..., 2:].clamp_min(1e-6))
    return torch.cat([x[..., :2], sizes], dim=-1) * INPUT_SCALE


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
        return self.net(normalise_trajectory(x))
