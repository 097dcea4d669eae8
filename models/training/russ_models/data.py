"""Dataset loaders for the segmenters.

A loader yields `Frame`s: one resized B-mode image with its vessel instances (one binary mask
per vessel). `SegmentationSamples` turns frames into training samples: one sample per vessel
instance with a pseudo attention heatmap (target: that vessel), plus frames without a heatmap
(target: every vessel) -- 10 % of the instance samples are switched to an all-zero heatmap, as
in the paper. `load_usgra_seg` reads the real images, `load_sim` the simulated datasets of
`russ dataset sim` (shared/sim/DATASET.md); both yield `Frame`s.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage

from .heatmap import estimated_like_heatmap, pseudo_heatmap

VESSEL_LABEL = 2
# Components smaller than this (at model size) are label noise, not vessels.
MIN_INSTANCE_PX = 4
# Vessel 1 and its branch this close (px at 128x128) make a frame a junction frame.
JUNCTION_GAP_PX = 4
# Every VALIDATION_EVERY-th frame id (sorted), starting with the last of each group, validates.
VALIDATION_EVERY = 5
NO_HEATMAP_FRACTION = 0.10


# Simulated vessel ids (DATASET.md): 1 superficial, 2 deep, 3 branch of 1. 0 = unknown (real data).
VESSEL_NAMES = {0: "vessel", 1: "superficial", 2: "deep", 3: "branch"}


@dataclass
class Frame:
    frame_id: str
    image: np.ndarray  # [size, size] float32 in [0, 1]
    instances: list[np.ndarray]  # each [size, size] float32 in {0, 1}
    # Vessel id of each instance (VESSEL_NAMES); all 0 for the real data, whose labels do not
    # say which vessel an instance is.
    vessel_ids: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.vessel_ids:
            self.vessel_ids = [0] * len(self.instances)

    @property
    def all_vessels(self) -> np.ndarray:
        if not self.instances:
            return np.zeros_like(self.image)
        return np.clip(np.sum(self.instances, axis=0), 0, 1).astype(np.float32)


def load_usgra_seg(root: Path, size: int) -> list[Frame]:
    """Reads `root/images/NNNN.png` and `root/masks/NNNN.png` (label 2 = vessel), resized to
    `size` x `size` (image bilinear, labels nearest); each connected component of label 2 is one
    vessel instance."""
    images = sorted((root / "images").glob("*.png"))
    if not images:
        raise FileNotFoundError(f"no images under {root / 'images'}")
    frames = []
    for image_path in images:
        mask_path = root / "masks" / image_path.name
        image = Image.open(image_path).convert("L").resize((size, size), Image.BILINEAR)
        labels = np.array(Image.open(mask_path).resize((size, size), Image.NEAREST))
        components, count = ndimage.label(labels == VESSEL_LABEL)
        instances = []
        for c in range(1, count + 1):
            instance = (components == c).astype(np.float32)
            if instance.sum() >= MIN_INSTANCE_PX:
                instances.append(instance)
        frames.append(Frame(image_path.stem, np.asarray(image, dtype=np.float32) / 255.0, instances))
    return frames


def holdout_volunteers(count: int) -> list[int]:
    """The simulated volunteers never trained on: the last quarter, at least one (of 8: 6 and 7).
    The same rule is `russ eval seg --holdout-volunteers`' default."""
    if count < 2:
        raise ValueError(f"a simulated dataset needs at least 2 volunteers to hold one out, it has {count}")
    held = max(1, count // 4)
    return list(range(count - held, count))


def resize_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """[N, H, W] uint8 -> [N, size, size] float32 in [0, 1], bilinear (PIL, as for the real data)."""
    return np.stack(
        [np.asarray(Image.fromarray(f).resize((size, size), Image.BILINEAR), dtype=np.float32) / 255.0 for f in frames]
    )


def resize_masks(masks: np.ndarray, size: int) -> np.ndarray:
    """[..., H, W] 0/1 masks -> [..., size, size] float32, nearest (PIL's pixel-centre rule)."""
    h, w = masks.shape[-2:]
    rows = np.minimum(((np.arange(size) + 0.5) * h / size).astype(int), h - 1)
    cols = np.minimum(((np.arange(size) + 0.5) * w / size).astype(int), w - 1)
    return (masks[..., rows[:, None], cols[None, :]] > 0).astype(np.float32)


def read_index(root: Path) -> dict:
    index_path = root / "index.json"
    if not index_path.exists():
        raise FileNotFoundError(f"{index_path} not found: not a `russ dataset sim` folder")
    index = json.loads(index_path.read_text())
    if index.get("format") != "russ-sim-dataset" or index.get("format_version") not in (1, 2):
        raise ValueError(f"{index_path}: format {index.get('format')!r} v{index.get('format_version')}, "
                         "expected 'russ-sim-dataset' v1 or v2")
    return index


def at_junction(frame: Frame, gap_px: int = JUNCTION_GAP_PX) -> bool:
    """Whether the frame shows vessel 1 and its branch within `gap_px` of each other, where the
    two lumens meet and only the heatmap tells them apart."""
    masks = dict(zip(frame.vessel_ids, frame.instances))
    if 1 not in masks or 3 not in masks:
        return False
    near = ndimage.binary_dilation(masks[1] > 0.5, iterations=gap_px)
    return bool((near & (masks[3] > 0.5)).any())


def load_sim(root: Path, size: int, volunteers: set[int], every: int = 4, junction_every: int | None = None) -> list[Frame]:
    """Reads the sweeps of the given volunteers of a `russ dataset sim` folder, keeping every
    `every`-th frame (consecutive frames are nearly identical; this keeps the simulated data from
    swamping the real data) and, with `junction_every`, every `junction_every`-th of the frames at
    the bifurcation (`at_junction`) besides. Frames are resized bilinearly, masks nearest; each
    vessel in view (>= MIN_INSTANCE_PX at `size`) is one instance, the branch (vessel 3) one of its
    own."""
    index = read_index(root)
    step = every if junction_every is None else min(every, junction_every)
    frames = []
    for sweep in index["sweeps"]:
        if sweep["volunteer"] not in volunteers:
            continue
        images = np.load(root / sweep["frames_file"], mmap_mode="r")[::step]
        masks = np.load(root / sweep["masks_file"], mmap_mode="r")[::step]
        small_images = resize_frames(np.asarray(images), size)
        small_masks = resize_masks(np.asarray(masks), size)
        for i, (image, vessel_masks) in enumerate(zip(small_images, small_masks)):
            index_in_sweep = i * step
            instances, ids = [], []
            for vessel_id, mask in zip(sweep["vessel_ids"], vessel_masks):
                if mask.sum() >= MIN_INSTANCE_PX:
                    instances.append(mask)
                    ids.append(int(vessel_id))
            frame_id = f"sim-v{sweep['volunteer']:03d}-s{sweep['sweep']:02d}-{index_in_sweep:05d}"
            frame = Frame(frame_id, image, instances, ids)
            regular = index_in_sweep % every == 0
            extra = junction_every is not None and index_in_sweep % junction_every == 0 and at_junction(frame)
            if regular or extra:
                frames.append(frame)
    if not frames:
        raise ValueError(f"{root}: no sweeps of volunteers {sorted(volunteers)}")
    return frames


def split(frames: list[Frame]) -> tuple[list[Frame], list[Frame]]:
    """Fixed split: frames sorted by id; position i validates iff i % 5 == 4 (20 %)."""
    ordered = sorted(frames, key=lambda f: f.frame_id)
    train = [f for i, f in enumerate(ordered) if i % VALIDATION_EVERY != VALIDATION_EVERY - 1]
    val = [f for i, f in enumerate(ordered) if i % VALIDATION_EVERY == VALIDATION_EVERY - 1]
    return train, val


@dataclass
class Sample:
    image: np.ndarray
    heatmap: np.ndarray
    target: np.ndarray
    # Vessel id of the target instance (VESSEL_NAMES); -1 when the target is every vessel.
    vessel_id: int = -1


class SegmentationSamples:
    """Samples of the gaze-guided segmenter (or, with `guided=False`, of the image-only U-Net).

    Each call of `epoch(rng)` draws fresh pseudo heatmaps and a fresh 10 % of no-heatmap samples.
    Frames without vessels become no-heatmap samples with an empty target.
    """

    def __init__(self, frames: list[Frame], guided: bool, estimated_like: float = 0.0):
        self.frames = frames
        self.guided = guided
        # Share of guided samples whose heatmap is shaped as the estimator's attention.
        self.estimated_like = estimated_like

    def epoch(self, rng: np.random.Generator) -> list[Sample]:
        samples = []
        for frame in self.frames:
            zero = np.zeros_like(frame.image)
            if not self.guided or not frame.instances:
                samples.append(Sample(frame.image, zero, frame.all_vessels))
                continue
            for instance, vessel_id in zip(frame.instances, frame.vessel_ids):
                if rng.random() < NO_HEATMAP_FRACTION:
                    samples.append(Sample(frame.image, zero, frame.all_vessels))
                else:
                    if rng.random() < self.estimated_like:
                        heat = estimated_like_heatmap(instance, rng)
                    else:
                        heat = pseudo_heatmap(instance, frame.image.shape[0], rng)
                    samples.append(Sample(frame.image, heat, instance, vessel_id))
        return samples

    def validation(self, seed: int = 1234) -> list[Sample]:
        """Deterministic samples for validation: every instance with a pseudo heatmap drawn from a
        fixed seed (no 10 % zero maps), or every vessel for the unguided model."""
        rng = np.random.default_rng(seed)
        samples = []
        for frame in self.frames:
            zero = np.zeros_like(frame.image)
            if not self.guided:
                samples.append(Sample(frame.image, zero, frame.all_vessels))
                continue
            for instance, vessel_id in zip(frame.instances, frame.vessel_ids):
                heat = pseudo_heatmap(instance, frame.image.shape[0], rng)
                samples.append(Sample(frame.image, heat, instance, vessel_id))
        return samples
