"""Simulated gaze recordings of `russ dataset sim --gaze-recordings R` (shared/sim/DATASET.md) and
the intention estimator's training windows built from them.

A sweep with gaze has, per recording r of R, the raw gaze heatmap of every frame (64x64, computed
by the live gaze code) and the vessel the simulated operator intends at every frame. A window
ending at frame t is what the live history service hands the estimator (services/history): the
64 gaze heatmaps up to t, and aligned with each of them the newest mask that existed then, i.e.
the mask of the frame before (frames before the sweep start are zeros). The masks are 0/1 at the
segmenter's 128x128, bilinearly halved to 64x64 (a 2x2 mean), as the history service does.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import data

GAZE_KEYS = ("gaze_heatmaps", "gaze_intention", "gaze_target")
HISTORY_FRAMES = 64
SEGMENTER_SIZE = 128
HISTORY_SIZE = 64
# The three kinds of mask history of the paper's training mix (sec. IV-A).
PERFECT, IMPERFECT, BLANK = "perfect", "imperfect", "blank"
# Imperfect histories made from labels, no segmenter needed: GLANCED is the mask of the vessel the
# gaze was on at each past frame (`gaze_target`: wrong during glances), PERTURBED the intended
# vessel's mask shifted, dilated or eroded by a few pixels (one draw per window), as a segmenter's
# slightly-off masks are.
GLANCED, PERTURBED = "glanced", "perturbed"
# LAGGING is the committed vessel's mask of a random number of frames (1 to LAG_FRAMES) earlier:
# a closed loop that has not switched yet, so that after a switch the mask is still on the old
# vessel while the gaze has been on the new one for longer than a glance lasts.
LAGGING = "lagging"
LAG_FRAMES = 45
# Largest shift (px at 64x64) and dilation/erosion radius (px at 128x128) of PERTURBED.
PERTURB_SHIFT_PX = 4
PERTURB_MORPH_PX = 3


@dataclass
class Sweep:
    """One simulated sweep at model sizes, shared by its recordings."""

    key: str
    volunteer: int
    images: np.ndarray  # [N, 128, 128] float32 in [0, 1]
    masks: np.ndarray  # [N, V + 1, 128, 128] uint8 0/1; index 0 all-zero ("no vessel"), then vessel_ids
    vessel_ids: list[int]


@dataclass
class Recording:
    sweep: Sweep
    index: int
    gaze: np.ndarray  # [N, 64, 64] uint8, value * 255
    intention: np.ndarray  # [N] uint8 vessel id (0 none)
    gaze_target: np.ndarray  # [N] uint8 vessel id the gaze was on (0 none)
    # Frozen segmenter's mask of each frame given that frame's raw gaze heatmap, [N, 64, 64]
    # float32 (2x2 mean of the 0/1 mask at 128); None until `precompute_imperfect`.
    imperfect: np.ndarray | None = None
    # [N] vessel id the estimator should attend at each frame (`commit`); None: the intention.
    committed: np.ndarray | None = None

    @property
    def frames(self) -> int:
        return len(self.intention)

    def channel(self, t: np.ndarray | int, ids: np.ndarray | None = None) -> np.ndarray:
        """Index into `sweep.masks`' vessel axis of the vessel intended at frame(s) t (0 = none),
        or of the vessel `ids` names per frame (e.g. `gaze_target`)."""
        lookup = np.zeros(256, dtype=np.int64)
        for i, vessel_id in enumerate(self.sweep.vessel_ids):
            lookup[vessel_id] = i + 1
        return lookup[(self.intention if ids is None else ids)[t]]

    def target(self, t: int) -> np.ndarray:
        """GT mask at 128 of the vessel intended at frame t, float32 0/1."""
        return self.sweep.masks[t, self.channel(t)].astype(np.float32)

    def label(self, t: int) -> np.ndarray:
        """GT mask at 128 of the vessel the estimator should attend at frame t (the committed
        intention), float32 0/1."""
        return self.sweep.masks[t, self.channel(t, self.labels())].astype(np.float32)

    def labels(self) -> np.ndarray:
        return self.intention if self.committed is None else self.committed


def commit(recording: Recording, commit_frames: int) -> None:
    """Sets `recording.committed`: the intention, except that after a deliberate switch the old
    vessel stays the label until the gaze has been on the new one for `commit_frames` frames
    (counted from its first frame there). The operator's decision is only observable from the
    gaze: in its first few hundred ms a switch looks exactly like a glance, so a label that
    switches at the decision itself is unlearnable, and under it the loss is least when the
    estimator follows every glance part of the way. A label that switches after the gaze has
    stayed away longer than glances last is a function of what the estimator sees."""
    labels = recording.intention.copy()
    n = len(labels)
    starts = [t for t in range(1, n) if labels[t] != labels[t - 1] and labels[t] and labels[t - 1]]
    for k, s in enumerate(starts):
        end = starts[k + 1] if k + 1 < len(starts) else n
        new = recording.intention[s]
        arrived = next((t for t in range(s, end) if recording.gaze_target[t] == new), end)
        labels[s:min(arrived + commit_frames, end)] = recording.intention[s - 1]
    recording.committed = labels


def halve(masks: np.ndarray) -> np.ndarray:
    """[..., 128, 128] 0/1 -> [..., 64, 64] float32, the 2x2 mean (bilinear halving, half-pixel)."""
    m = masks.astype(np.float32)
    return 0.25 * (m[..., ::2, ::2] + m[..., 1::2, ::2] + m[..., ::2, 1::2] + m[..., 1::2, 1::2])


def load_recordings(root: Path, volunteers: set[int], max_per_sweep: int | None = None) -> list[Recording]:
    """The gaze recordings of the given volunteers' sweeps (at most `max_per_sweep` per sweep)."""
    index = data.read_index(root)
    recordings = []
    for record in index["sweeps"]:
        if record["volunteer"] not in volunteers:
            continue
        extra = record.get("extra_files", {})
        missing = [k for k in GAZE_KEYS if k not in extra]
        if missing:
            raise ValueError(f"{root}: sweep v{record['volunteer']} s{record['sweep']} has no {missing} "
                             "(write the dataset with --gaze-recordings)")
        frames = np.load(root / record["frames_file"])
        masks = np.load(root / record["masks_file"])
        heatmaps = np.load(root / extra["gaze_heatmaps"], mmap_mode="r")
        intention = np.load(root / extra["gaze_intention"])
        gaze_target = np.load(root / extra["gaze_target"])
        n = len(frames)
        per_frame = (heatmaps.shape[0], n)
        if heatmaps.shape[1:] != (n, HISTORY_SIZE, HISTORY_SIZE) or intention.shape != per_frame \
                or gaze_target.shape != per_frame:
            raise ValueError(f"{root}: sweep v{record['volunteer']} s{record['sweep']}: gaze_heatmaps "
                             f"{heatmaps.shape} / gaze_intention {intention.shape} / gaze_target "
                             f"{gaze_target.shape} do not match {n} frames")
        small = data.resize_masks(masks, SEGMENTER_SIZE).astype(np.uint8)
        none = np.zeros((n, 1, SEGMENTER_SIZE, SEGMENTER_SIZE), dtype=np.uint8)
        sweep = Sweep(
            key=f"v{record['volunteer']:03d}-s{record['sweep']:02d}",
            volunteer=record["volunteer"],
            images=data.resize_frames(frames, SEGMENTER_SIZE),
            masks=np.concatenate([none, small], axis=1),
            vessel_ids=[int(v) for v in record["vessel_ids"]],
        )
        count = heatmaps.shape[0] if max_per_sweep is None else min(max_per_sweep, heatmaps.shape[0])
        for r in range(count):
            recordings.append(Recording(sweep, r, np.ascontiguousarray(heatmaps[r]), intention[r], gaze_target[r]))
    if not recordings:
        raise ValueError(f"{root}: no gaze recordings of volunteers {sorted(volunteers)}")
    return recordings


def upsample(heatmap: torch.Tensor) -> torch.Tensor:
    """[B, 1, 64, 64] -> [B, 1, 128, 128], bilinear with half-pixel centres (russ_vision's resize)."""
    return F.interpolate(heatmap, size=(SEGMENTER_SIZE, SEGMENTER_SIZE), mode="bilinear", align_corners=False)


def precompute_imperfect(recording: Recording, segmenter) -> None:
    """The frozen segmenter's masks from the unprocessed gaze heatmaps: the imperfect histories
    (`segmenter`: (images, heatmaps) [B, 1, 128, 128] tensors -> masks, e.g. `served.Segmenter`)."""
    out = np.zeros((recording.frames, HISTORY_SIZE, HISTORY_SIZE), dtype=np.float32)
    for t in range(recording.frames):
        image = torch.from_numpy(recording.sweep.images[t : t + 1])[:, None]
        gaze = torch.from_numpy(recording.gaze[t : t + 1].astype(np.float32) / 255.0)[:, None]
        mask = (segmenter(image, upsample(gaze)) > 0.5)[:, 0].numpy()
        out[t] = halve(mask)[0]
    recording.imperfect = out


def perturbed(masks: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """[T, 128, 128] 0/1 -> [T, 64, 64] halved, all frames dilated or eroded (max/min over a
    square of random radius, or neither) and then shifted by one random offset."""
    m = torch.from_numpy(masks.astype(np.float32))[:, None]
    radius = int(rng.integers(0, PERTURB_MORPH_PX + 1))
    if radius:
        grown = F.max_pool2d(m if rng.random() < 0.5 else 1 - m, 2 * radius + 1, stride=1, padding=radius)
        m = grown if rng.random() < 0.5 else 1 - grown
    out = halve(m[:, 0].numpy())
    dy, dx = rng.integers(-PERTURB_SHIFT_PX, PERTURB_SHIFT_PX + 1, size=2)
    shifted = np.zeros_like(out)
    h = HISTORY_SIZE
    shifted[:, max(dy, 0) : h + min(dy, 0), max(dx, 0) : h + min(dx, 0)] = \
        out[:, max(-dy, 0) : h + min(-dy, 0), max(-dx, 0) : h + min(-dx, 0)]
    return shifted


def window(recording: Recording, t: int, kind: str, rng: np.random.Generator | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """(gaze history, mask history) [64, 64, 64] float32 of the window ending at frame t (`rng`
    draws the PERTURBED distortion and the LAGGING lag)."""
    taus = np.arange(t - HISTORY_FRAMES + 1, t + 1)
    gaze = np.zeros((HISTORY_FRAMES, HISTORY_SIZE, HISTORY_SIZE), dtype=np.float32)
    seen = taus >= 0
    gaze[seen] = recording.gaze[taus[seen]].astype(np.float32) / 255.0
    masks = np.zeros_like(gaze)
    previous = taus - 1
    have = previous >= 0
    if kind == PERFECT:
        p = previous[have]
        masks[have] = halve(recording.sweep.masks[p, recording.channel(p, recording.labels())])
    elif kind == IMPERFECT:
        if recording.imperfect is None:
            raise ValueError(f"recording {recording.sweep.key} r{recording.index} has no imperfect masks")
        masks[have] = recording.imperfect[previous[have]]
    elif kind == GLANCED:
        p = previous[have]
        masks[have] = halve(recording.sweep.masks[p, recording.channel(p, recording.gaze_target)])
    elif kind == LAGGING:
        if rng is None:
            raise ValueError("lagging mask histories need an rng")
        p = previous - int(rng.integers(1, LAG_FRAMES + 1))
        late = p >= 0
        masks[late] = halve(recording.sweep.masks[p[late], recording.channel(p[late], recording.labels())])
    elif kind == PERTURBED:
        if rng is None:
            raise ValueError("perturbed mask histories need an rng")
        p = previous[have]
        masks[have] = perturbed(recording.sweep.masks[p, recording.channel(p, recording.labels())], rng)
    elif kind != BLANK:
        raise ValueError(f"unknown mask history kind {kind!r}")
    return gaze, masks
