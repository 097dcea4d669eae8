"""Human intention estimator: gaze and mask histories -> attention heatmap (paper sec. III-B).

Inputs `gaze_history` and `mask_history` [B, 1, T, S, S] in [0, 1], oldest frame first: the raw
gaze heatmaps of the newest T frames and, aligned with each, the segmenter's mask of the frame
before (the vessel the system followed then). Output `attention` [B, 1, S, S] in [0, 1].

The estimator is a learned choice between three attention hypotheses, each a small 2D conv net
that turns one map into a pseudo-attention-like blob:
- *followed*: the vessel the system follows now, from the newest masks (the max of the newest
  `MASK_FRAMES`, so one missed mask does not drop it); where those masks hold several vessels,
  the one the recent gaze is on;
- *looked at*: where the gaze is now, from a learned temporal weighting of the newest
  `RECENT_FRAMES` gaze heatmaps (blinks and dropouts leave zero frames, which the weighting
  bridges);
- *dwelt on*: where the gaze has been over the whole history (the mean of all T heatmaps).
A temporal network decides between them from per-frame evidence: how much of frame t's gaze
mass falls on the mask of frame t and on the newest mask (each dilated by a few radii, so a
calibration offset of a few pixels still counts as "on"), whether the gaze was valid, whether a
mask existed, and how far the mask of frame t agrees with the newest one. It is a causal stack of
dilated 1D convolutions over the T frames whose receptive field is the whole history, read at the
newest frame: softmax weights of the three hypotheses, and the output is their weighted sum.

Why this shape and not a free 3D conv net (the first design, models/training/RUNS.md runs 1-7):
the decision the estimator exists for, follow a deliberate switch and ignore a glance, is a
decision about *how long* the gaze has been off the followed vessel, not about where pixels are.
The free network, which had to learn both through pooled 3D encoders, kept following 17 of 22
glances. Here the "where" is given by the three maps and the "how long" is learned from a
sequence of a few numbers per frame: cheap, and nothing in it can follow a glance unless the
temporal network says so. How long is long enough is set by the training targets
(`train_estimator.py --commit-ms`), not by this module.
"""

import torch
import torch.nn.functional as F
from torch import nn

# Newest masks whose union is the followed vessel.
MASK_FRAMES = 4
# Newest gaze heatmaps weighted into the "looked at" map (267 ms at 30 fps, about a fixation).
RECENT_FRAMES = 8
# Dilation radii at the 64x64 history size (px): 0, 2 and 5 px at 0.6 mm per px.
DILATIONS_64 = (0, 2, 5)
# Gaze mass (sum of a heatmap) at which a frame counts as fully valid: one kernel of the 64x64
# raw heatmap (about 7x7 px at 1) sums to about 50.
VALID_MASS = 8.0
# Mask mass (px at 64x64) at which a mask counts as present.
MASK_MASS = 4.0
EPS = 1e-6
# Level of the normalised recent gaze map above which a pixel is the gaze's core (the kernel's
# core, about 5 px across at 64x64): the followed masks' part connected to it is looked at.
NEAR_LEVEL = 0.3
# Geodesic reach of the followed vessel's part under the gaze (px at 64x64): a lumen is at most
# 3.3 mm across (shared/sim/DATASET.md), 6 px at 0.6 mm per px, and a segmenter's mask and the
# union of the newest masks of a moving vessel are wider.
COMPONENT_REACH_64 = 8
# Share of the recent gaze on or next to the followed masks from which the gaze counts as wholly
# on them (and *followed* is wholly their part under it). Over fixations on the intended vessel
# that share is 0.99 at the median with the training operator, 0.97 with the noisy tracker, but
# under 0.87 and 0.66 in a tenth of the frames (the tracker's jitter); taken as a plain
# proportion, the rest of the masks kept up to a third of their weight there, enough to keep the
# old vessel segmented beside the new one after a switch (models/training/RUNS.md, run 19).
ON_FULL = 0.5
# With `gaze_point`: where a frame's gaze points, not where its heatmap reaches. The heatmap's
# centre of mass, drawn as a Gaussian of this width (px at 64x64, 0.6 mm per px), scored on the
# masks dilated by `POINT_DILATIONS_64`. The heatmap's kernel (8 px, 4.7 mm) is wider than a
# vessel and than vessel 1 and the branch while it splits off (1-2 mm between their centres), so
# its mass on a mask cannot tell the two apart; its centre can, averaged by the gate over a few
# frames of jitter (models/training/RUNS.md, runs 34 and 35).
POINT_SIGMA_64 = 1.0
POINT_DILATIONS_64 = (0, 1)
HYPOTHESES = ("followed", "looked at", "dwelt on")


class BlobNet(nn.Module):
    """One map (and nothing else) -> attention logits: two 5x5 conv layers and a 1x1 head."""

    def __init__(self, hidden: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(1, hidden, 5, padding=2),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, hidden, 5, padding=2),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, 1, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.body(x))


class TemporalGate(nn.Module):
    """[B, F, T] per-frame evidence -> [B, 3] hypothesis weights at the newest frame. Causal
    dilated 1D convolutions (kernel 3, dilations 1, 2, 4, ..., until the receptive field covers
    T frames), each followed by ReLU with a residual path, then a linear read-out of the newest
    step."""

    def __init__(self, features: int, frames: int, width: int):
        super().__init__()
        self.inp = nn.Conv1d(features, width, 1)
        self.layers = nn.ModuleList()
        self.dilations = []
        dilation, field = 1, 1
        while field < frames:
            self.layers.append(nn.Conv1d(width, width, 3, dilation=dilation))
            self.dilations.append(dilation)
            field += 2 * dilation
            dilation *= 2
        self.out = nn.Linear(width, len(HYPOTHESES))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.inp(x))
        for layer, dilation in zip(self.layers, self.dilations):
            h = h + torch.relu(layer(F.pad(h, (2 * dilation, 0))))
        return torch.softmax(self.out(h[:, :, -1]), dim=1)


def dilate(masks: torch.Tensor, radius: int) -> torch.Tensor:
    """[B, C, H, W] max over a (2 radius + 1) square, as a column then a row max (the same
    result in 2 (2 radius + 1) instead of (2 radius + 1)^2 comparisons a pixel: over the whole
    64-frame history this is most of the gate's cost)."""
    if radius == 0:
        return masks
    k = 2 * radius + 1
    columns = F.max_pool2d(masks, (k, 1), stride=1, padding=(radius, 0))
    return F.max_pool2d(columns, (1, k), stride=1, padding=(0, radius))


def component(seed: torch.Tensor, mask: torch.Tensor, steps: int) -> torch.Tensor:
    """[B, 1, H, W] the pixels of the 0/1 `mask` connected (8-neighbours) to the 0/1 `seed`
    within `steps` pixels along the mask: `steps` geodesic dilations, each a 3x3 max then the
    mask. A vessel `steps` px across is reached whole from any seed pixel on it."""
    grown = seed
    for _ in range(steps):
        grown = F.max_pool2d(grown, 3, stride=1, padding=1) * mask
    return grown


def normalised(maps: torch.Tensor) -> torch.Tensor:
    """[B, 1, H, W] divided by its maximum (all-zero stays zero)."""
    return maps / (maps.amax(dim=(2, 3), keepdim=True) + EPS)


def gate_inputs(gaze_point: bool) -> int:
    """Evidence numbers a frame (`IntentionEstimator.evidence`): the heatmap's share on the
    frame's and on the newest mask at each dilation, with `gaze_point` the gaze point's too, then
    valid, present and agree."""
    return 2 * len(DILATIONS_64) + (2 * len(POINT_DILATIONS_64) if gaze_point else 0) + 3


class IntentionEstimator(nn.Module):
    def __init__(self, frames: int, size: int, hidden: int, width: int, gaze_point: bool = False):
        super().__init__()
        self.frames, self.size = frames, size
        self.radii = [round(r * size / 64) for r in DILATIONS_64]
        self.point_radii = [round(r * size / 64) for r in POINT_DILATIONS_64] if gaze_point else []
        self.point_sigma = POINT_SIGMA_64 * size / 64
        self.reach = round(COMPONENT_REACH_64 * size / 64)
        self.area = (size / 64) ** 2
        # Temporal weights of the "looked at" map, newest last; they start on the newest frames.
        self.recent_logits = nn.Parameter(torch.linspace(-2.0, 0.0, RECENT_FRAMES))
        self.followed = BlobNet(hidden)
        self.looked_at = BlobNet(hidden)
        self.dwelt_on = BlobNet(hidden)
        self.gate = TemporalGate(gate_inputs(gaze_point), frames, width)

    def evidence(self, gaze: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """[B, T, H, W] gaze and masks -> [B, F, T] per-frame evidence for the gate."""
        mass = gaze.sum(dim=(2, 3))
        share = []
        newest = masks[:, -1:]
        for radius in self.radii:
            share.append((gaze * dilate(masks, radius)).sum(dim=(2, 3)) / (mass + EPS))
            share.append((gaze * dilate(newest, radius)).sum(dim=(2, 3)) / (mass + EPS))
        valid = torch.clamp(mass / (VALID_MASS * self.area), 0.0, 1.0)
        if self.point_radii:
            point = self.gaze_point(gaze, mass)
            for radius in self.point_radii:
                share.append((point * dilate(masks, radius)).sum(dim=(2, 3)) * valid)
                share.append((point * dilate(newest, radius)).sum(dim=(2, 3)) * valid)
        mask_area = masks.sum(dim=(2, 3))
        present = torch.clamp(mask_area / (MASK_MASS * self.area), 0.0, 1.0)
        overlap = (masks * newest).sum(dim=(2, 3))
        agree = overlap / (newest.sum(dim=(2, 3)) + mask_area - overlap + 1.0)
        return torch.stack([*share, valid, present, agree], dim=1)

    def gaze_point(self, gaze: torch.Tensor, mass: torch.Tensor) -> torch.Tensor:
        """[B, T, H, W] each frame's gaze as a Gaussian of `point_sigma` at its heatmap's centre
        of mass, summing to 1 (an all-zero frame gives one at the corner, which `valid` weighs
        out)."""
        size = gaze.shape[-1]
        at = torch.arange(size, dtype=gaze.dtype, device=gaze.device) + 0.5
        cy = (gaze.sum(dim=3) * at).sum(dim=2) / (mass + EPS)
        cx = (gaze.sum(dim=2) * at).sum(dim=2) / (mass + EPS)
        two_var = 2.0 * self.point_sigma ** 2
        gy = torch.exp(-((at.view(1, 1, size) - cy[..., None]) ** 2) / two_var)
        gx = torch.exp(-((at.view(1, 1, size) - cx[..., None]) ** 2) / two_var)
        gy = gy / (gy.sum(dim=2, keepdim=True) + EPS)
        gx = gx / (gx.sum(dim=2, keepdim=True) + EPS)
        return gy[..., :, None] * gx[..., None, :]

    def hypotheses(self, gaze: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """[B, 3, H, W]: followed, looked at, dwelt on."""
        weights = torch.softmax(self.recent_logits, dim=0).view(1, RECENT_FRAMES, 1, 1)
        recent = (gaze[:, -RECENT_FRAMES:] * weights).sum(dim=1, keepdim=True)
        followed = masks[:, -MASK_FRAMES:].amax(dim=1, keepdim=True)
        # Where the followed masks hold more than one vessel (a segmenter that was given two,
        # or one vessel and the branch that splits off it), the gaze says which one is
        # followed: the masks' connected part under the core of the recent gaze (a core on no
        # mask pixel, the gaze beside the vessels: the masks' part near the core), in
        # proportion to how much of that gaze is on or next to the masks, wholly from
        # `ON_FULL` on (none during a glance or a blink, which then leave the whole mask).
        # Without this a mask of two vessels is a fixed point: attention on both makes the
        # segmenter segment both. A round neighbourhood of the gaze is not enough: it holds a
        # branch that splits off the followed vessel until the branch is far from it.
        r = self.radii[-1]
        present = (followed > 0).float()
        core = (normalised(recent) > NEAR_LEVEL).float()
        seed = present * core
        looked = component(seed, present, self.reach)
        seeded = torch.clamp(seed.sum(dim=(2, 3), keepdim=True) / self.area, 0.0, 1.0)
        near = seeded * looked + (1.0 - seeded) * dilate(core, r)
        on = (recent * dilate(followed, r)).sum(dim=(2, 3), keepdim=True) \
            / (recent.sum(dim=(2, 3), keepdim=True) + EPS)
        on = torch.clamp(on / ON_FULL, 0.0, 1.0)
        followed = followed * (on * near + (1.0 - on))
        dwelt = gaze.mean(dim=1, keepdim=True)
        return torch.cat([
            self.followed(followed),
            self.looked_at(normalised(recent)),
            self.dwelt_on(normalised(dwelt)),
        ], dim=1)

    def parts(self, gaze_history: torch.Tensor, mask_history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The gate's weights [B, 3] and the hypotheses' maps [B, 3, H, W]."""
        gaze, masks = gaze_history[:, 0], mask_history[:, 0]
        return self.gate(self.evidence(gaze, masks)), self.hypotheses(gaze, masks)

    def forward(self, gaze_history: torch.Tensor, mask_history: torch.Tensor) -> torch.Tensor:
        return combine(*self.parts(gaze_history, mask_history))


def combine(weights: torch.Tensor, maps: torch.Tensor) -> torch.Tensor:
    """The attention [B, 1, H, W]: the hypotheses' maps [B, 3, H, W] weighted by the gate's [B, 3]."""
    return (maps * weights[:, :, None, None]).sum(dim=1, keepdim=True)


def lite(gaze_point: bool = False) -> IntentionEstimator:
    """CPU variant: T = 64, 64x64 histories, 8-channel blob nets, a 16-wide temporal gate; with
    `gaze_point`, the gate also reads where each frame's gaze points."""
    return IntentionEstimator(64, 64, hidden=8, width=16, gaze_point=gaze_point)


def paper() -> IntentionEstimator:
    """The paper's history size: T = 64, 256x256 histories (blob nets 16 wide, gate 32)."""
    return IntentionEstimator(64, 256, hidden=16, width=32)
