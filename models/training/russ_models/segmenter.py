"""Gaze-guided segmenter: B-mode image + attention heatmap -> vessel mask (paper sec. III-A).

Two residual encoders, one for the image and one for the heatmap. The decoder climbs from the
bottleneck (H/16); at levels 4, 3, 2 (H/8, H/4, H/2) a transformer attention block lets the decoder
features (queries) attend to the heatmap encoder's features of the same level, average-pooled to a
small token grid (UTNet-style subsampling keeps the cost linear in the query count). The attended
features are concatenated with the image encoder's skip features. Level 1 (H) is a plain U-Net
level. The two bottlenecks are concatenated and mixed by a 1x1 conv before the decoder. A 1x1 conv and a sigmoid give the mask. An all-zero heatmap means "segment every vessel".
"""

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import ResidualBlock, ResidualEncoder, UpBlock


class HeatmapAttention(nn.Module):
    """Pre-norm cross-attention (queries: decoder features, keys/values: heatmap tokens) + MLP.

    Keys get a learned positional embedding on the token grid; queries get the same embedding
    bilinearly upsampled to their resolution, so "where the heatmap is" can be matched to "where
    this pixel is".
    """

    def __init__(self, channels: int, heads: int, token_grid: int, kv_size: int):
        super().__init__()
        if kv_size % token_grid != 0:
            raise ValueError(f"heatmap features {kv_size}x{kv_size} do not pool to a {token_grid} grid")
        self.pool = nn.AvgPool2d(kv_size // token_grid)
        self.pos = nn.Parameter(torch.randn(1, channels, token_grid, token_grid) * 0.02)
        self.norm_q = nn.LayerNorm(channels)
        self.norm_kv = nn.LayerNorm(channels)
        self.attn = nn.MultiheadAttention(channels, heads, batch_first=True)
        self.norm_mlp = nn.LayerNorm(channels)
        self.mlp = nn.Sequential(nn.Linear(channels, 2 * channels), nn.GELU(), nn.Linear(2 * channels, channels))

    def forward(self, query: torch.Tensor, heat: torch.Tensor) -> torch.Tensor:
        b, c, h, w = query.shape
        q_pos = F.interpolate(self.pos, size=(h, w), mode="bilinear", align_corners=False)
        q = (query + q_pos).flatten(2).transpose(1, 2)  # [B, h*w, C]
        kv = (self.pool(heat) + self.pos).flatten(2).transpose(1, 2)  # [B, g*g, C]
        kv = self.norm_kv(kv)
        attended, _ = self.attn(self.norm_q(q), kv, kv, need_weights=False)
        x = query.flatten(2).transpose(1, 2) + attended
        x = x + self.mlp(self.norm_mlp(x))
        return x.transpose(1, 2).reshape(b, c, h, w)


class GazeGuidedSegmenter(nn.Module):
    """Inputs `image` and `heatmap`, both [1, 1, size, size] in [0, 1]; output `mask` (same shape)."""

    def __init__(self, size: int, widths: tuple[int, int, int, int], token_grid: int, head_width: int = 32):
        super().__init__()
        self.size = size
        self.image_encoder = ResidualEncoder(1, widths)
        self.heat_encoder = ResidualEncoder(1, widths)
        bottleneck = 2 * widths[-1]
        # Both bottlenecks (H/16) meet here: the heatmap's coarsest features steer the decoder
        # from its first level on.
        self.bottleneck_fuse = nn.Sequential(nn.Conv2d(2 * bottleneck, bottleneck, 1), nn.ReLU(inplace=True))
        # Decoder levels from deep to shallow: level 4 (H/8) .. level 1 (H).
        ins = [bottleneck, *reversed(widths[1:])]
        outs = list(reversed(widths))
        self.ups = nn.ModuleList(UpBlock(i, o) for i, o in zip(ins, outs))
        self.attention = nn.ModuleList(
            HeatmapAttention(o, max(1, o // head_width), token_grid, size // (8 >> lvl))
            for lvl, o in enumerate(outs[:3])
        )
        self.fuse = nn.ModuleList(ResidualBlock(2 * o, o) for o in outs)
        self.head = nn.Conv2d(widths[0], 1, 1)

    def forward(self, image: torch.Tensor, heatmap: torch.Tensor) -> torch.Tensor:
        image_skips, image_bottom = self.image_encoder(image)
        heat_skips, heat_bottom = self.heat_encoder(heatmap)
        x = self.bottleneck_fuse(torch.cat([image_bottom, heat_bottom], dim=1))
        for level, (up, fuse) in enumerate(zip(self.ups, self.fuse)):
            skip_index = len(image_skips) - 1 - level
            x = up(x)
            if level < len(self.attention):
                x = self.attention[level](x, heat_skips[skip_index])
            x = fuse(torch.cat([x, image_skips[skip_index]], dim=1))
        return torch.sigmoid(self.head(x))


def lite() -> GazeGuidedSegmenter:
    """CPU variant: 128x128, widths 8-16-32-64, 8x8 heatmap tokens."""
    return GazeGuidedSegmenter(128, (8, 16, 32, 64), token_grid=8, head_width=16)


def paper() -> GazeGuidedSegmenter:
    """The paper's sizes: 256x256, widths 32-64-128-256, 16x16 heatmap tokens."""
    return GazeGuidedSegmenter(256, (32, 64, 128, 256), token_grid=16)
