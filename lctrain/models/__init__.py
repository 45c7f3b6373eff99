"""The paper's models, written like torchvision's (no torchvision import, no downloads)."""

from .cnn_m import CNNM, cnn_m_2048
from .multiplier import SpatioTemporalMultiplier, TemporalConv
from .resnet import Bottleneck, ResNet, cross_modality_conv1, load_pretrained, resnet50
from .trajectory import TrajectoryNet
from .two_stream import DisjointTwoStream, late_fusion, spatial_stream, temporal_stream
from .video import FramePool, FusedNet, VideoResNet, load_video_pretrained, r2plus1d_18, visual_net

__all__ = [
    "CNNM",
    "FramePool",
    "FusedNet",
    "VideoResNet",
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
    "load_video_pretrained",
    "r2plus1d_18",
    "resnet50",
    "spatial_stream",
    "temporal_stream",
    "visual_net",
]
