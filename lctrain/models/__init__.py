"""The paper's models, written like torchvision's (no torchvision import, no downloads)."""

from .cnn_m import CNNM, cnn_m_2048
from .multiplier import SpatioTemporalMultiplier, TemporalConv
from .resnet import Bottleneck, ResNet, cross_modality_conv1, load_pretrained, resnet50
from .trajectory import TrajectoryNet
from .two_stream import DisjointTwoStream, late_fusion, spatial_stream, temporal_stream

__all__ = [
    "CNNM",
    "Bottleneck",
    "DisjointTwoStream",
    "ResNet",
    "SpatioTemporalMultiplier",
    "TemporalConv",
    "TrajectoryNet",
    "cnn_m_2048",
    "cross_modality_conv1",
    "late_fusion",
    "load_pretrained",
    "resnet50",
    "spatial_stream",
    "temporal_stream",
]
