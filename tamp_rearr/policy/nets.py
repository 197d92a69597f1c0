"""Small fully convolutional building blocks (plain torch, trained from scratch here) and the
one conversion from a heightmap to a network input, shared by the placer and the Q-network.

Network inputs are the 4 mm heightmap (`NET_RESOLUTION`): colour scaled to [0, 1] and
normalised by fixed per-channel means, height in metres times `HEIGHT_SCALE` (10: a 10 cm
object reads 1.0). Fixed constants, not data statistics, so weights stay valid when the
data changes.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

NET_RESOLUTION = 0.004  # m per cell of a network's input heightmap
COLOR_MEAN = np.array([0.45, 0.42, 0.40], np.float32)
COLOR_STD = np.array([0.25, 0.25, 0.25], np.float32)
HEIGHT_SCALE = 10.0


def heightmap_channels(color: np.ndarray, height: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 colour and (H, W) heights (m) to a (4, H, W) float32 array."""
    c = (color.astype(np.float32) / 255.0 - COLOR_MEAN) / COLOR_STD
    h = height.astype(np.float32)[..., None] * HEIGHT_SCALE
    return np.concatenate([c, h], axis=2).transpose(2, 0, 1).copy()


def coarse_grid(grid):
    """The network's grid over the same workspace (same origin, `NET_RESOLUTION` cells)."""
    from tamp_rearr.perception.heightmap import HeightmapGrid

    return HeightmapGrid(grid.x_range, grid.y_range, NET_RESOLUTION)


def downsample_mask(mask: np.ndarray, factor: int, shape: tuple[int, int]) -> np.ndarray:
    """A fine boolean mask on the coarse grid: a coarse cell is set where half its cells are."""
    h, w = shape
    m = mask[:h * factor, :w * factor].astype(np.float32)
    return m.reshape(h, factor, w, factor).mean(axis=(1, 3)) >= 0.5


class ResBlock(nn.Module):
    def __init__(self, channels: int, dilation: int = 1):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation, bias=False),
            nn.BatchNorm2d(channels), nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation, bias=False),
            nn.BatchNorm2d(channels))

    def forward(self, x):
        return torch.relu(x + self.body(x))


def conv_bn_relu(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class Encoder(nn.Module):
    """ResNet-style trunk: stem, then `len(widths)` stages, each halving the resolution after
    the first, with residual blocks (the last stage dilated for a wider view)."""

    def __init__(self, in_channels: int, widths=(16, 32, 32), blocks: int = 1):
        super().__init__()
        layers = [conv_bn_relu(in_channels, widths[0])]
        for i, w in enumerate(widths):
            if i > 0:
                layers.append(conv_bn_relu(widths[i - 1], w, stride=2))
            for b in range(blocks):
                layers.append(ResBlock(w, dilation=2 if i == len(widths) - 1 and b == blocks - 1 else 1))
        self.net = nn.Sequential(*layers)
        self.out_channels = widths[-1]
        self.stride = 2 ** (len(widths) - 1)

    def forward(self, x):
        return self.net(x)


def parameter_count(module: nn.Module) -> int:
    return int(sum(p.numel() for p in module.parameters()))
