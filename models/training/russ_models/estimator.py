"""Human intention estimator: gaze and mask histories -> attention heatmap (paper sec. III-B).

Two 3D-conv encoders, one over the gaze-heatmap history and one over the mask history, both
[1, 1, T, H, W] (the lite variant first max-pools time by 4), with 2x 3D max pooling between stages (time and space shrink together). At each
scale the 3D features are folded to 2D: a 1x1x1 conv squeezes the channels, then time is stacked
into channels (a static reshape) and a 1x1 2D conv mixes them. A 2D decoder climbs from the
deepest scale with skips from both encoders; a 1x1 conv and a sigmoid give the attention heatmap.

Gaze residual: the mean of the newest `GAZE_SKIP_FRAMES` raw gaze heatmaps, times a learned scale,
is added to the head's pre-sigmoid logits (with the head starting at zero weights and bias
-GAZE_SKIP_SCALE / 2), so an untrained estimator already outputs sigmoid(8 g - 4) of the newest
gaze, about the raw gaze heatmap, and training learns the corrections (ignore glances, follow the
fixated vessel, use the masks) instead of re-learning to copy gaze through the encoders.

Mask residual: the newest mask of the history (the segmenter's mask of the previous frame, i.e.
where the attended vessel is now), times a second learned scale that starts at zero, is added to
the same logits. It gives the decoder the vessel's position at full resolution, which the
pseudo attention target is centred on, without it having to pass through the pooled encoders;
starting at zero keeps the untrained output equal to the gaze residual alone.
"""

import torch
import torch.nn.functional as F
from torch import nn

# Newest gaze heatmaps averaged into the residual (133 ms at 30 fps, about half a fixation).
GAZE_SKIP_FRAMES = 4
# Initial logit scale of the residual: sigmoid(8 g - 4) maps g in [0, 1] to [0.018, 0.982].
GAZE_SKIP_SCALE = 8.0


class TimeTapConv3d(nn.Conv3d):
    """A 3x3x3 'same' Conv3d (no bias) that PyTorch runs as one 2D convolution: the three
    temporal taps are stacked into channels and time is folded into the batch. Same weights and
    result (to float rounding); with 1-16 channels PyTorch's CPU Conv3d is memory-bound and this
    made a lite training step 1.16x faster. The ONNX export keeps a plain Conv3d, which ONNX
    Runtime runs well."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__(in_channels, out_channels, 3, padding=1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if torch.onnx.is_in_onnx_export():
            return super().forward(x)
        b, c, t, h, w = x.shape
        padded = F.pad(x, (0, 0, 0, 0, 1, 1))
        taps = torch.cat([padded[:, :, k : k + t] for k in range(3)], dim=1)
        taps = taps.transpose(1, 2).reshape(b * t, 3 * c, h, w)
        weight = self.weight.permute(0, 2, 1, 3, 4).reshape(self.out_channels, 3 * c, 3, 3)
        y = F.conv2d(taps, weight, padding=1)
        return y.reshape(b, t, self.out_channels, h, w).transpose(1, 2)


class Conv3dBlock(nn.Module):
    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.body = nn.Sequential(
            TimeTapConv3d(in_channels, out_channels),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
            TimeTapConv3d(out_channels, out_channels),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class Conv2dBlock(nn.Module):
    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class TimeFold(nn.Module):
    """[B, C, T, H, W] -> [B, out, H, W]: 1x1x1 conv to `squeeze` channels, stack time, 1x1 conv."""

    def __init__(self, channels: int, frames: int, squeeze: int, out_channels: int):
        super().__init__()
        self.squeeze = nn.Conv3d(channels, squeeze, 1)
        self.mix = nn.Sequential(nn.Conv2d(squeeze * frames, out_channels, 1), nn.ReLU(inplace=True))
        self.folded = squeeze * frames

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, _, _, h, w = x.shape
        if torch.onnx.is_in_onnx_export():
            squeezed = self.squeeze(x)
        else:
            # The same 1x1x1 convolution as a channel contraction: PyTorch's CPU Conv3d took
            # 30 % of a lite training step on these 1-2 channel maps, this a small fraction.
            weight = self.squeeze.weight.flatten(1)
            squeezed = torch.einsum("bcthw,oc->bothw", x, weight) + self.squeeze.bias.view(1, -1, 1, 1, 1)
        return self.mix(squeezed.reshape(b, self.folded, h, w))


class Encoder3d(nn.Module):
    def __init__(self, widths: tuple[int, ...]):
        super().__init__()
        chans = [1, *widths]
        self.stages = nn.ModuleList(Conv3dBlock(a, b) for a, b in zip(chans[:-1], chans[1:]))
        self.pool = nn.MaxPool3d(2)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        features = []
        for i, stage in enumerate(self.stages):
            x = stage(x if i == 0 else self.pool(x))
            features.append(x)
        return features


class IntentionEstimator(nn.Module):
    """Inputs `gaze_history` and `mask_history` [1, 1, T, size, size] in [0, 1] (oldest frame
    first); output `attention` [1, 1, size, size] in [0, 1]."""

    def __init__(self, frames: int, size: int, widths: tuple[int, ...], squeeze: int, time_pool: int = 1):
        super().__init__()
        if frames % (time_pool << (len(widths) - 1)) != 0:
            raise ValueError(f"{frames} frames do not pool by {time_pool} and then halve {len(widths) - 1} times")
        self.frames, self.size = frames, size
        # Max over `time_pool` consecutive frames before the 3D encoders (identity when 1).
        self.time_pool = nn.MaxPool3d((time_pool, 1, 1)) if time_pool > 1 else nn.Identity()
        self.gaze_encoder = Encoder3d(widths)
        self.mask_encoder = Encoder3d(widths)
        scales = [(frames // time_pool) >> i for i in range(len(widths))]
        self.gaze_folds = nn.ModuleList(TimeFold(w, t, squeeze, w) for w, t in zip(widths, scales))
        self.mask_folds = nn.ModuleList(TimeFold(w, t, squeeze, w) for w, t in zip(widths, scales))
        self.up = nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)
        deepest = widths[-1]
        self.decoders = nn.ModuleList()
        below = 2 * deepest
        self.bottom = Conv2dBlock(below, deepest)
        below = deepest
        for w in reversed(widths[:-1]):
            self.decoders.append(Conv2dBlock(below + 2 * w, w))
            below = w
        self.head = nn.Conv2d(widths[0], 1, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.constant_(self.head.bias, -GAZE_SKIP_SCALE / 2)
        self.gaze_skip_scale = nn.Parameter(torch.tensor(GAZE_SKIP_SCALE))
        self.mask_skip_scale = nn.Parameter(torch.tensor(0.0))

    def forward(self, gaze_history: torch.Tensor, mask_history: torch.Tensor) -> torch.Tensor:
        gaze_features = self.gaze_encoder(self.time_pool(gaze_history))
        mask_features = self.mask_encoder(self.time_pool(mask_history))
        gaze = [fold(f) for fold, f in zip(self.gaze_folds, gaze_features)]
        mask = [fold(f) for fold, f in zip(self.mask_folds, mask_features)]
        x = self.bottom(torch.cat([gaze[-1], mask[-1]], dim=1))
        for i, decoder in enumerate(self.decoders):
            level = len(gaze) - 2 - i
            x = decoder(torch.cat([self.up(x), gaze[level], mask[level]], dim=1))
        newest_gaze = gaze_history[:, :, -GAZE_SKIP_FRAMES:].mean(dim=2)
        newest_mask = mask_history[:, :, -1]
        return torch.sigmoid(self.head(x) + self.gaze_skip_scale * newest_gaze + self.mask_skip_scale * newest_mask)


def lite() -> IntentionEstimator:
    """CPU variant: T = 64, 64x64 histories, channels 2-4-8-16; the histories are max-pooled over
    4 frames (133 ms, about half a fixation) first, because ONNX Runtime's CPU 3D convolution with
    few channels is memory-bound: at full T it alone took 3x the segmenter's time on 2 cores."""
    return IntentionEstimator(64, 64, (2, 4, 8, 16), squeeze=1, time_pool=4)


def paper() -> IntentionEstimator:
    """The paper's sizes: T = 64, 256x256 histories, channels 12-24-48-96."""
    return IntentionEstimator(64, 256, (12, 24, 48, 96), squeeze=2)
