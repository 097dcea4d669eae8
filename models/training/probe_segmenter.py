"""Probes a gaze-guided segmenter ONNX model on the held-out simulated volunteers (6 and 7) of a
`russ dataset sim` folder, with the two questions the intention estimator depends on:

- **heatmap shape**: mean per-instance Dice when the target instance's heatmap is the paper's
  pseudo heatmap, the same at half its peak, with 4x its variances, shifted 4 px sideways, or the
  instance's mask blurred by a 5x5 box (a mask-shaped map, as the estimator's *followed*
  hypothesis starts from), at full and at half peak. A segmenter that answers only heatmaps of
  the pseudo heatmap's height and shape constrains what the estimator may output.
- **junction spill**: in the frames at the bifurcation (`data.at_junction`: vessel 1 and its
  branch within 4 px at 128x128), given the pseudo heatmap of one, the predicted pixels on the
  other's mask outside the target's own, and the target's Dice.

    .venv/bin/python probe_segmenter.py ../segmenter-lite.onnx --sim /work/data/sim-gaze   # 15 s a model
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from russ_models import data, heatmap, served
from train_segmenter import dice_score

SIZE = 128
PARTNER = {1: 3, 3: 1}


def heatmap_kinds(instance: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    pseudo = heatmap.pseudo_heatmap(instance, SIZE, rng)
    blurred = heatmap.blurred_mask(instance, 5)
    return {
        "pseudo": pseudo,
        "pseudo, half peak": pseudo * 0.5,
        "pseudo, 4x variances": heatmap.pseudo_heatmap(instance, SIZE, rng, spread=4.0),
        "pseudo, 4 px sideways": np.roll(pseudo, 4, axis=1),
        "blurred mask": blurred,
        "blurred mask, half peak": blurred * 0.5,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("models", type=Path, nargs="+", help="segmenter ONNX files")
    parser.add_argument("--sim", type=Path, required=True, help="`russ dataset sim` folder")
    parser.add_argument("--every", type=int, default=2, help="probe every n-th held-out frame")
    args = parser.parse_args()

    volunteers = len(data.read_index(args.sim)["volunteers"])
    frames = data.load_sim(args.sim, SIZE, set(data.holdout_volunteers(volunteers)), args.every)
    for path in args.models:
        seg = served.Segmenter(path)

        def segment(image: np.ndarray, heat: np.ndarray) -> np.ndarray:
            return seg(torch.from_numpy(image[None, None]), torch.from_numpy(heat[None, None]))[0, 0].numpy() > 0.5

        rng = np.random.default_rng(7)
        by_kind: dict[str, list[float]] = {}
        spills: dict[int, list[tuple[int, float]]] = {1: [], 3: []}
        for frame in frames:
            masks = dict(zip(frame.vessel_ids, frame.instances))
            for vessel_id, instance in masks.items():
                target = instance > 0.5
                for kind, heat in heatmap_kinds(instance, rng).items():
                    pred = segment(frame.image, heat)
                    by_kind.setdefault(kind, []).append(dice_score(pred, target))
                    partner = PARTNER.get(vessel_id)
                    if kind == "pseudo" and partner is not None and data.at_junction(frame):
                        other = masks[partner] > 0.5
                        spills[vessel_id].append((int((pred & other & ~target).sum()), dice_score(pred, target)))
        print(f"{path}: {len(frames)} held-out frames (1 in {args.every})")
        print("  Dice by heatmap: " + ", ".join(f"{k} {np.mean(v):.3f}" for k, v in by_kind.items()))
        for vessel_id, rows in spills.items():
            if not rows:
                continue
            px = np.array([r[0] for r in rows])
            print(f"  junction, target {data.VESSEL_NAMES[vessel_id]} ({len(rows)} instances): spill onto "
                  f"{data.VESSEL_NAMES[PARTNER[vessel_id]]} {px.mean():.1f} px mean, {int((px >= 10).sum())} "
                  f"with >= 10 px; Dice {np.mean([r[1] for r in rows]):.3f}")


if __name__ == "__main__":
    main()
