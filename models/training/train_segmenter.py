"""Trains the lite gaze-guided segmenter or the lite image-only U-Net on usgra-seg, then exports it
to ONNX with its fixture and manifest entry.

    .venv/bin/python train_segmenter.py --model segmenter --data ../../../shared/data/usgra-seg
    .venv/bin/python train_segmenter.py --model unet --data ../../../shared/data/usgra-seg

Images are resized to 128x128. The validation split is fixed (frames sorted by id, every 5th);
it is never trained on, and the reported Dice is the last epoch's (no model selection on it).
Loss: Dice + BCE; Adam. One torch thread, so other work on the machine keeps its cores.
"""

import argparse
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from russ_models import data, segmenter, unet
from russ_models.export import Entry, Tensor, export

SIZE = 128
RUNS = Path(__file__).resolve().parent / "runs"


def dice_loss(pred: torch.Tensor, target: torch.Tensor, eps: float = 1.0) -> torch.Tensor:
    inter = (pred * target).sum(dim=(1, 2, 3))
    total = pred.sum(dim=(1, 2, 3)) + target.sum(dim=(1, 2, 3))
    return (1 - (2 * inter + eps) / (total + eps)).mean()


def dice_score(pred: np.ndarray, target: np.ndarray) -> float:
    """Dice of a thresholded (0.5) prediction; 1 when both are empty."""
    p, t = pred > 0.5, target > 0.5
    total = p.sum() + t.sum()
    return 1.0 if total == 0 else float(2 * (p & t).sum() / total)


def batches(samples: list[data.Sample], batch: int, rng: np.random.Generator, guided: bool):
    order = rng.permutation(len(samples))
    for start in range(0, len(order), batch):
        chosen = [samples[i] for i in order[start : start + batch]]
        flip = rng.random(len(chosen)) < 0.5
        gain = rng.uniform(0.8, 1.2, len(chosen))

        def stack(get, augment_gain=False):
            arrays = []
            for s, f, g in zip(chosen, flip, gain):
                a = get(s)[:, ::-1] if f else get(s)
                arrays.append(np.clip(a * g, 0, 1) if augment_gain else a)
            return torch.from_numpy(np.ascontiguousarray(np.stack(arrays)[:, None], dtype=np.float32))

        image = stack(lambda s: s.image, augment_gain=True)
        target = stack(lambda s: s.target)
        inputs = (image, stack(lambda s: s.heatmap)) if guided else (image,)
        yield inputs, target


def evaluate(model: torch.nn.Module, samples: list[data.Sample], guided: bool) -> float:
    model.eval()
    scores = []
    with torch.no_grad():
        for s in samples:
            image = torch.from_numpy(s.image)[None, None]
            inputs = (image, torch.from_numpy(s.heatmap)[None, None]) if guided else (image,)
            scores.append(dice_score(model(*inputs)[0, 0].numpy(), s.target))
    model.train()
    return float(np.mean(scores))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", choices=["segmenter", "unet"], required=True)
    parser.add_argument("--data", type=Path, required=True, help="usgra-seg folder (images/, masks/)")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (paper: 1e-5 at full size)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-minutes", type=float, default=25.0, help="stop after this many minutes")
    args = parser.parse_args()

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    guided = args.model == "segmenter"
    started = time.monotonic()

    train_frames, val_frames = data.split(data.load_usgra_seg(args.data, SIZE))
    train = data.SegmentationSamples(train_frames, guided)
    val_samples = data.SegmentationSamples(val_frames, guided).validation()
    model = segmenter.lite() if guided else unet.lite()
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    print(f"{args.model}: {len(train_frames)} training frames, {len(val_frames)} validation frames "
          f"({len(val_samples)} validation samples)", flush=True)

    epochs_done = 0
    for epoch in range(args.epochs):
        losses = []
        for inputs, target in batches(train.epoch(rng), args.batch, rng, guided):
            pred = model(*inputs)
            loss = dice_loss(pred, target) + F.binary_cross_entropy(pred, target)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())
        epochs_done = epoch + 1
        elapsed = (time.monotonic() - started) / 60
        line = f"epoch {epochs_done:3d}  loss {np.mean(losses):.4f}  {elapsed:.1f} min"
        if epochs_done % 5 == 0 or epochs_done == args.epochs:
            line += f"  val dice {evaluate(model, val_samples, guided):.4f}"
        print(line, flush=True)
        if elapsed > args.max_minutes:
            print(f"stopping: over {args.max_minutes} minutes", flush=True)
            break

    minutes = (time.monotonic() - started) / 60
    val_dice = evaluate(model, val_samples, guided)
    notes = (f"{epochs_done} epochs, batch {args.batch}, Adam lr {args.lr}, Dice+BCE, seed {args.seed}, "
             f"{minutes:.1f} min on 1 CPU thread; validation: frames sorted by id, every 5th "
             f"({len(val_frames)} frames, {len(val_samples)} samples), never trained on")
    if guided:
        all_vessels = data.SegmentationSamples(val_frames, guided=False).validation()
        zero_dice = evaluate(model, all_vessels, guided)
        notes += (f"; validation_dice: target vessel with a pseudo heatmap; "
                  f"with an all-zero heatmap (every vessel) Dice {zero_dice:.3f}")
        print(f"val dice with zero heatmap (all vessels): {zero_dice:.4f}")
    else:
        notes += "; validation_dice: every vessel, image only"
    print(f"final val dice {val_dice:.4f}; {minutes:.1f} min", flush=True)

    RUNS.mkdir(exist_ok=True)
    torch.save(model.state_dict(), RUNS / f"{args.model}-lite.pt")
    img = (1, 1, SIZE, SIZE)
    entry = Entry(
        name="segmenter-lite" if guided else "unet-lite",
        role="segmenter" if guided else "unet_baseline",
        variant="lite",
        trained=True,
        training_data="usgra-seg (github tmkand/usgra-seg, commit 66dc77d, CC-BY 4.0), 128x128, label 2 instances",
        notes=notes,
        inputs=[Tensor("image", img), Tensor("heatmap", img)] if guided else [Tensor("image", img)],
        outputs=[Tensor("mask", img)],
        validation_dice=val_dice,
    )
    export(model, entry, write_fixture=True)


if __name__ == "__main__":
    main()
