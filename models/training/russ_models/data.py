"""Dataset loaders for the segmenters.

A loader yields `Frame`s: one resized B-mode image with its vessel instances (one binary mask
per vessel). `SegmentationSamples` turns frames into training samples: one sample per vessel
instance with a pseudo attention heatmap (target: that vessel), plus frames without a heatmap
(target: every vessel) -- 10 % of the instance samples are switched to an all-zero heatmap, as
in the paper. A loader for the simulated datasets of `russ dataset sim` only has to produce
`Frame`s too (add a `load_sim(path, size)` next to `load_usgra_seg`).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage

from .heatmap import pseudo_heatmap

VESSEL_LABEL = 2
# Components smaller than this (at model size) are label noise, not vessels.
MIN_INSTANCE_PX = 4
# Every VALIDATION_EVERY-th frame id (sorted), starting with the last of each group, validates.
VALIDATION_EVERY = 5
NO_HEATMAP_FRACTION = 0.10


@dataclass
class Frame:
    frame_id: str
    image: np.ndarray  # [size, size] float32 in [0, 1]
    instances: list[np.ndarray]  # each [size, size] float32 in {0, 1}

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


class SegmentationSamples:
    """Samples of the gaze-guided segmenter (or, with `guided=False`, of the image-only U-Net).

    Each call of `epoch(rng)` draws fresh pseudo heatmaps and a fresh 10 % of no-heatmap samples.
    Frames without vessels become no-heatmap samples with an empty target.
    """

    def __init__(self, frames: list[Frame], guided: bool):
        self.frames = frames
        self.guided = guided

    def epoch(self, rng: np.random.Generator) -> list[Sample]:
        samples = []
        for frame in self.frames:
            zero = np.zeros_like(frame.image)
            if not self.guided or not frame.instances:
                samples.append(Sample(frame.image, zero, frame.all_vessels))
                continue
            for instance in frame.instances:
                if rng.random() < NO_HEATMAP_FRACTION:
                    samples.append(Sample(frame.image, zero, frame.all_vessels))
                else:
                    heat = pseudo_heatmap(instance, frame.image.shape[0], rng)
                    samples.append(Sample(frame.image, heat, instance))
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
            for instance in frame.instances:
                samples.append(Sample(frame.image, pseudo_heatmap(instance, frame.image.shape[0], rng), instance))
        return samples
