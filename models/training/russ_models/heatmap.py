"""Pseudo attention heatmaps from labels (paper eqs. 1-2), the segmenter's training guidance.

At the paper's 256x256 scale: the heatmap centroid is drawn from N(label centre, diag(15, 15)),
N points from N(centroid, diag(25, 25)) are set to one, the point image is convolved with a 30x30
all-ones kernel and normalised to [0, 1]. The diagonals are variances (px^2). The result is then
average-pooled to the model's size (2x for the lite 128x128 segmenter).
"""

import numpy as np

PAPER_SIZE = 256
CENTROID_VARIANCE_PX2 = 15.0
POINT_VARIANCE_PX2 = 25.0
KERNEL_PX = 30
POINTS = 50


def box_filter(image: np.ndarray, k: int) -> np.ndarray:
    """'Same'-size convolution with a k x k all-ones kernel (zero padding), via a summed-area table."""
    h, w = image.shape
    pad_before, pad_after = k // 2, k - 1 - k // 2
    padded = np.pad(image, ((pad_before, pad_after), (pad_before, pad_after)))
    sat = np.zeros((h + k, w + k), dtype=np.float64)
    sat[1:, 1:] = padded.cumsum(0).cumsum(1)
    return sat[k:, k:] - sat[:-k, k:] - sat[k:, :-k] + sat[:-k, :-k]


def pseudo_heatmap(instance: np.ndarray, out_size: int, rng: np.random.Generator, points: int = POINTS,
                   spread: float = 1.0) -> np.ndarray:
    """Heatmap in [0, 1], `out_size` x `out_size`, for a binary `instance` mask (any square size);
    `spread` scales both variances."""
    ys, xs = np.nonzero(instance)
    if len(ys) == 0:
        return np.zeros((out_size, out_size), dtype=np.float32)
    scale = PAPER_SIZE / instance.shape[0]
    centre = np.array([ys.mean(), xs.mean()]) * scale
    centroid = rng.normal(centre, np.sqrt(CENTROID_VARIANCE_PX2 * spread))
    samples = rng.normal(centroid, np.sqrt(POINT_VARIANCE_PX2 * spread), size=(points, 2))
    samples = np.round(samples).astype(int)
    inside = np.all((samples >= 0) & (samples < PAPER_SIZE), axis=1)
    canvas = np.zeros((PAPER_SIZE, PAPER_SIZE), dtype=np.float64)
    canvas[samples[inside, 0], samples[inside, 1]] = 1.0
    heat = box_filter(canvas, KERNEL_PX)
    if heat.max() > 0:
        heat /= heat.max()
    factor = PAPER_SIZE // out_size
    heat = heat.reshape(out_size, factor, out_size, factor).mean(axis=(1, 3))
    return heat.astype(np.float32)


def estimated_like_heatmap(instance: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A heatmap shaped as the intention estimator's attention rather than the paper's pseudo one:
    either a pseudo heatmap of up to 4x the variances or the instance's own mask blurred, scaled to
    a peak in [0.4, 1]."""
    if rng.random() < 0.5:
        heat = pseudo_heatmap(instance, instance.shape[0], rng, spread=rng.uniform(1.0, 4.0))
    else:
        heat = blurred_mask(instance, int(rng.integers(3, 10)))
    return (heat * rng.uniform(0.4, 1.0)).astype(np.float32)


def blurred_mask(instance: np.ndarray, k: int) -> np.ndarray:
    """The instance's mask box-filtered by k x k and normalised to [0, 1]: a mask-shaped heatmap."""
    heat = box_filter(instance.astype(np.float64), k)
    if heat.max() > 0:
        heat /= heat.max()
    return heat.astype(np.float32)
