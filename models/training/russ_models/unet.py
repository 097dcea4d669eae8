"""Image-only U-Net baseline, the same residual encoder/decoder as the segmenter minus the heatmap."""

import torch
from torch import nn

from .blocks import ResidualBlock, ResidualEncoder, UpBlock


class UNet(nn.Module):
    """Input `image` [1, 1, size, size] in [0, 1]; output `mask` (same shape): every vessel."""

    def __init__(self, size: int, widths: tuple[int, int, int, int]):
        super().__init__()
        self.size = size
        self.encoder = ResidualEncoder(1, widths)
        ins = [2 * widths[-1], *reversed(widths[1:])]
        outs = list(reversed(widths))
        self.ups = nn.ModuleList(UpBlock(i, o) for i, o in zip(ins, outs))
        self.fuse = nn.ModuleList(ResidualBlock(2 * o, o) for o in outs)
        self.head = nn.Conv2d(widths[0], 1, 1)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        skips, x = self.encoder(image)
        for level, (up, fuse) in enumerate(zip(self.ups, self.fuse)):
            x = fuse(torch.cat([up(x), skips[len(skips) - 1 - level]], dim=1))
        return torch.sigmoid(self.head(x))


def lite() -> UNet:
    """Same size and widths as the lite segmenter: 128x128, 8-16-32-64."""
    return UNet(128, (8, 16, 32, 64))
