"""CNN-M-2048 (Chatfield et al. 2014) as used by Simonyan & Zisserman's two-stream ConvNets.

    conv1  96 x 7x7 /2, ReLU, LRN, max-pool 3x3 /2
    conv2 256 x 5x5 /2 (pad 1), ReLU, LRN (spatial stream only), max-pool 3x3 /2
    conv3 512 x 3x3 /1, ReLU
    conv4 512 x 3x3 /1, ReLU
    conv5 512 x 3x3 /1, ReLU, max-pool 3x3 /2
    full6 4096, ReLU, dropout
    full7 2048, ReLU, dropout
    fc8   num_classes

Pooling uses ceil mode, as Caffe did; at 112 x 112 pool5 leaves 3 x 3 x 512 = 4608 features.
The temporal stream has no second LRN ("to reduce memory consumption", Simonyan & Zisserman).

LRN is Krizhevsky's: b_c = a_c / (k + alpha * sum of a_j^2 over the n = 5 channels around c)^beta
with k = 2, alpha = 1e-4, beta = 0.75. PyTorch's LocalResponseNorm divides its alpha by n (as
Caffe does), so it is given 5e-4 to get Krizhevsky's effective 1e-4 per summed square.

Initialisation (``init="kaiming"``, the default): He et al. 2015 (Kaiming-normal, fan-in, ReLU
gain) for every convolution and hidden fully connected layer, zero biases, and N(0, 0.01) for the
classifier. A ReLU net without batch norm keeps its activations' scale through depth only with
this gain; PyTorch's own default (``init="pytorch"``: Kaiming-uniform with a = sqrt(5), i.e. a
weight variance of 1 / (3 fan_in)) shrinks the signal's variance about 6x per layer, so after 8
layers the logits are ~1e-3 of the input's scale, the loss sits at ln 3 and the gradients to the
convolutions vanish (measured in benchmarks/synthetic_study.py, docs/training.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

LRN_SIZE, LRN_ALPHA, LRN_BETA, LRN_K = 5, 1e-4, 0.75, 2.0  # Krizhevsky et al. 2012, section 3.3
INITS = ("kaiming", "pytorch")


def _lrn() -> nn.LocalResponseNorm:
    # PyTorch computes k + (alpha / n) * sum(a^2): scale alpha by n for Krizhevsky's effective setting.
    return nn.LocalResponseNorm(size=LRN_SIZE, alpha=LRN_ALPHA * LRN_SIZE, beta=LRN_BETA, k=LRN_K)


def _pool() -> nn.MaxPool2d:
    return nn.MaxPool2d(kernel_size=3, stride=2, ceil_mode=True)


def _conv_out(n: int, k: int, s: int, p: int) -> int:
    return (n + 2 * p - k) // s + 1


def _pool_out(n: int) -> int:
    out = math.ceil((n - 3) / 2) + 1
    # PyTorch (like Caffe) drops a last window that would start in the padding only.
    return out - 1 if (out - 1) * 2 >= n else out


class CNNM(nn.Module):
    """CNN-M-2048 for one stream. ``widths`` are conv1..conv5 channels, ``fc`` full6/full7 units."""

    def __init__(
        self,
        in_channels: int = 3,
        num_classes: int = 3,
        input_size: int = 112,
        widths: Sequence[int] = (96, 256, 512, 512, 512),
        fc: Sequence[int] = (4096, 2048),
        lrn2: bool = True,
        dropout: float = 0.5,
        init: str = "kaiming",
    ):
        super().__init__()
        if init not in INITS:
            raise ValueError(f"init {init!r}: choose from {', '.join(INITS)}")
        w1, w2, w3, w4, w5 = widths
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, w1, kernel_size=7, stride=2),
            nn.ReLU(inplace=True),
            _lrn(),
            _pool(),
            nn.Conv2d(w1, w2, kernel_size=5, stride=2, padding=1),
            nn.ReLU(inplace=True),
            _lrn() if lrn2 else nn.Identity(),
            _pool(),
            nn.Conv2d(w2, w3, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(w3, w4, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(w4, w5, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            _pool(),
        )
        side = _pool_out(_pool_out(_conv_out(_pool_out(_conv_out(input_size, 7, 2, 0)), 5, 2, 1)))
        if side < 1:
            raise ValueError(f"input_size {input_size} is too small for CNN-M")
        self.feature_size = w5 * side * side
        self.classifier = nn.Sequential(
            nn.Flatten(),
            nn.Linear(self.feature_size, fc[0]),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(fc[0], fc[1]),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(fc[1], num_classes),
        )
        if init == "kaiming":
            self.reset_kaiming()

    def reset_kaiming(self) -> None:
        """He-normal (fan-in, ReLU) weights and zero biases; the classifier N(0, 0.01)."""
        layers = [m for m in self.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
        for m in layers[:-1]:
            nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
            nn.init.zeros_(m.bias)
        nn.init.normal_(layers[-1].weight, 0.0, 0.01)
        nn.init.zeros_(layers[-1].bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.classifier(self.features(x))


def cnn_m_2048(in_channels: int = 3, num_classes: int = 3, width: float = 1.0, **kwargs) -> CNNM:
    """The paper's stream; ``width`` scales every layer (1.0 = CNN-M-2048) for small test variants."""
    widths = [max(1, int(round(c * width))) for c in (96, 256, 512, 512, 512)]
    fc = [max(1, int(round(c * width))) for c in (4096, 2048)]
    return CNNM(in_channels, num_classes, widths=widths, fc=fc, **kwargs)
