"""ResNet-50 written like torchvision/models/resnet.py, with the same module names.

``ResNet(layers=(3, 4, 6, 3), width=64).state_dict()`` has exactly the keys of torchvision's
``resnet50()``: conv1, bn1, layer1.0.conv1 ... layer1.0.downsample.0/.1, ..., fc. So a user's
ImageNet state_dict loads with ``load_state_dict`` (see ``load_pretrained``); nothing is
downloaded. Bottlenecks are "ResNet v1.5" (stride on the 3x3 conv), as in torchvision.

``Bottleneck.forward`` takes optional extras used by the spatiotemporal multiplier:
``branch_input`` replaces what the residual branch reads (the shortcut still carries x), ``gate``
multiplies the branch's input (the shortcut keeps the ungated signal), and ``temporal`` is applied
after the ReLU of the 3x3 conv (the injected temporal convolution); ``residual_sum`` is the unit's
output before its last ReLU. None of them adds parameters to the ResNet itself.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import nn

from lcprep.errors import ConfigError


def conv3x3(in_planes: int, out_planes: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_planes, out_planes, kernel_size=3, stride=stride, padding=1, bias=False)


def conv1x1(in_planes: int, out_planes: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_planes, out_planes, kernel_size=1, stride=stride, bias=False)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = conv1x1(inplanes, planes)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = conv3x3(planes, planes, stride)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = conv1x1(planes, planes * self.expansion)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample
        self.stride = stride

    def residual_sum(
        self,
        x: torch.Tensor,
        gate: torch.Tensor | None = None,
        temporal: Callable[[torch.Tensor], torch.Tensor] | None = None,
        branch_input: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The unit's output before its final ReLU: shortcut(x) + F(branch input).

        The branch reads ``branch_input`` when given (else x), times ``gate`` when given; the
        shortcut always carries x, ungated.
        """
        identity = x
        out = x if branch_input is None else branch_input
        if gate is not None:
            out = out * gate
        out = self.relu(self.bn1(self.conv1(out)))
        out = self.relu(self.bn2(self.conv2(out)))
        if temporal is not None:
            out = temporal(out)
        out = self.bn3(self.conv3(out))
        if self.downsample is not None:
            identity = self.downsample(x)
        return out + identity

    def forward(
        self,
        x: torch.Tensor,
        gate: torch.Tensor | None = None,
        temporal: Callable[[torch.Tensor], torch.Tensor] | None = None,
        branch_input: torch.Tensor | None = None,
    ) -> torch.Tensor:
        return self.relu(self.residual_sum(x, gate, temporal, branch_input))


class ResNet(nn.Module):
    """ResNet with bottleneck blocks. ``width`` is the stem width (64 in ResNet-50); stage i has
    ``width * 2**i`` planes. ``in_channels`` is 3 for RGB, 2L for a flow stack."""

    def __init__(
        self,
        layers: Sequence[int] = (3, 4, 6, 3),
        width: int = 64,
        in_channels: int = 3,
        num_classes: int = 3,
        dropout: float = 0.0,
        zero_init_residual: bool = False,
    ):
        super().__init__()
        self.inplanes = width
        self.conv1 = nn.Conv2d(in_channels, width, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = self._make_layer(width, layers[0])
        self.layer2 = self._make_layer(width * 2, layers[1], stride=2)
        self.layer3 = self._make_layer(width * 4, layers[2], stride=2)
        self.layer4 = self._make_layer(width * 8, layers[3], stride=2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.dropout = nn.Dropout(dropout)  # no parameters: state_dict keys stay torchvision's
        self.fc = nn.Linear(width * 8 * Bottleneck.expansion, num_classes)

        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.constant_(m.weight, 1)
                nn.init.constant_(m.bias, 0)
        if zero_init_residual:
            for m in self.modules():
                if isinstance(m, Bottleneck):
                    nn.init.constant_(m.bn3.weight, 0)

    def _make_layer(self, planes: int, blocks: int, stride: int = 1) -> nn.Sequential:
        downsample = None
        if stride != 1 or self.inplanes != planes * Bottleneck.expansion:
            downsample = nn.Sequential(
                conv1x1(self.inplanes, planes * Bottleneck.expansion, stride),
                nn.BatchNorm2d(planes * Bottleneck.expansion),
            )
        units = [Bottleneck(self.inplanes, planes, stride, downsample)]
        self.inplanes = planes * Bottleneck.expansion
        units += [Bottleneck(self.inplanes, planes) for _ in range(1, blocks)]
        return nn.Sequential(*units)

    @property
    def stages(self) -> list[nn.Sequential]:
        return [self.layer1, self.layer2, self.layer3, self.layer4]

    def stem(self, x: torch.Tensor) -> torch.Tensor:
        return self.maxpool(self.relu(self.bn1(self.conv1(x))))

    def head(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.dropout(torch.flatten(self.avgpool(x), 1)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.stem(x)
        for stage in self.stages:
            x = stage(x)
        return self.head(x)


def resnet50(in_channels: int = 3, num_classes: int = 3, **kwargs) -> ResNet:
    return ResNet((3, 4, 6, 3), 64, in_channels, num_classes, **kwargs)


def cross_modality_conv1(rgb_weight: torch.Tensor, in_channels: int) -> torch.Tensor:
    """RGB first-conv filters -> flow filters: mean over the 3 input channels, replicated 2L times
    (TSN, Feichtenhofer's st-resnet). No rescaling, as in both sources."""
    return rgb_weight.mean(dim=1, keepdim=True).repeat(1, in_channels, 1, 1).contiguous()


def load_pretrained(
    net: ResNet, state: dict[str, torch.Tensor], source: str, cross_modality: bool = False
) -> list[str]:
    """Load a torchvision-style state_dict into ``net``; returns the keys it left at their init.

    The classifier (fc) is kept from ``net`` when its shape differs (ImageNet has 1000 classes).
    With ``cross_modality``, conv1 comes from RGB filters via ``cross_modality_conv1``.
    Any other missing, unexpected or mis-shaped key is an error naming ``source``.
    """
    state = dict(state)
    if "state_dict" in state and isinstance(state["state_dict"], dict):
        state = dict(state["state_dict"])
    own = net.state_dict()
    kept: list[str] = []
    if cross_modality and "conv1.weight" in state:
        state["conv1.weight"] = cross_modality_conv1(state["conv1.weight"], own["conv1.weight"].shape[1])
    for key in ("fc.weight", "fc.bias"):
        if key in state and state[key].shape != own[key].shape:
            state[key] = own[key]
            kept.append(key)
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise ConfigError(
            f"{source}: not a state_dict of this ResNet: missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
            f"unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}"
        )
    bad = [k for k in own if tuple(state[k].shape) != tuple(own[k].shape)]
    if bad:
        k = bad[0]
        raise ConfigError(
            f"{source}: {k} has shape {tuple(state[k].shape)}, this ResNet needs {tuple(own[k].shape)}"
            + (" (for a flow stream from RGB weights use cross-modality init)" if k == "conv1.weight" else "")
        )
    net.load_state_dict(state, strict=True)
    return kept
