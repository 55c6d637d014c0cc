"""The descriptor network: input (C, H, W) → descriptor image (D, H, W), same resolution.

C = 7 for the cropped RGB + depth-normal + mask inputs of :mod:`.inputs`; C = 3 (RGB of the whole image) for
checkpoints of format bikvil-don-1.

A small U-Net: two stride-2 stages (¼ resolution, dilated convolution for context), bilinear upsampling with
skip connections back to full resolution, a 1×1 head to D channels. ≈25 k parameters at width 12: it trains in
seconds to minutes on a CPU.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

MEAN, STD = 0.5, 0.25


def _block(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class DescriptorNet(nn.Module):
    def __init__(self, dim: int = 8, width: int = 12, in_channels: int = 3):
        super().__init__()
        w = width
        self.dim, self.width, self.in_channels = dim, width, in_channels
        self.enc1 = _block(in_channels, w)
        self.enc2 = nn.Sequential(_block(w, 2 * w, stride=2), _block(2 * w, 2 * w))
        self.enc3 = nn.Sequential(_block(2 * w, 2 * w, stride=2), _block(2 * w, 2 * w, dilation=2),
                                  _block(2 * w, 2 * w, dilation=4))
        self.dec2 = _block(4 * w, 2 * w)
        self.dec1 = _block(3 * w, w)
        self.head = nn.Conv2d(w, dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e1 = self.enc1(x)
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        d2 = self.dec2(torch.cat([F.interpolate(e3, size=e2.shape[-2:], mode="bilinear", align_corners=False), e2], 1))
        d1 = self.dec1(torch.cat([F.interpolate(d2, size=e1.shape[-2:], mode="bilinear", align_corners=False), e1], 1))
        return self.head(d1)


def to_input(rgb: np.ndarray) -> torch.Tensor:
    """(H, W, 3) or (B, H, W, 3) uint8 → normalised (B, 3, H, W) float tensor."""
    a = torch.from_numpy(np.ascontiguousarray(rgb)).float()
    if a.ndim == 3:
        a = a[None]
    return ((a / 255.0 - MEAN) / STD).permute(0, 3, 1, 2).contiguous()
