"""Trains the lite gaze-guided segmenter or the lite image-only U-Net on usgra-seg and, with
--sim, on a `russ dataset sim` folder too, then exports it to ONNX with its fixture and manifest
entry.

    .venv/bin/python train_segmenter.py --model segmenter --data ../../../shared/data/usgra-seg --sim /work/data/sim-train
    .venv/bin/python train_segmenter.py --model unet --data ../../../shared/data/usgra-seg --sim /work/data/sim-train

Images are resized to 128x128. Held out, never trained on: the real frames sorted by id, every
5th (20 %), and the last quarter of the simulated volunteers (at least one; of 8: 6 and 7, the
default of `russ eval seg --holdout-volunteers`). The reported Dice is the last epoch's (no model
selection on it), real and simulated separately, and per-instance per vessel class: each
validation vessel instance is the target; the segmenter gets its pseudo heatmap, the U-Net only
the image (it cannot choose a vessel, which is the point of the comparison).
Loss: Dice + BCE; Adam. One torch thread unless --threads, so other work on the machine keeps its cores.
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


def evaluate(model: torch.nn.Module, samples: list[data.Sample], guided: bool) -> dict[str, float]:
    """Mean Dice over `samples` ("all") and per vessel class of the target (simulated data)."""
    model.eval()
    scores: dict[str, list[float]] = {"all": []}
    with torch.no_grad():
        for s in samples:
            image = torch.from_numpy(s.image)[None, None]
            inputs = (image, torch.from_numpy(s.heatmap)[None, None]) if guided else (image,)
            score = dice_score(model(*inputs)[0, 0].numpy(), s.target)
            scores["all"].append(score)
            if s.vessel_id > 0:
                scores.setdefault(data.VESSEL_NAMES[s.vessel_id], []).append(score)
    model.train()
    return {k: float(np.mean(v)) for k, v in scores.items()}


def describe(scores: dict[str, float]) -> str:
    return " ".join(f"{k} {v:.3f}" for k, v in scores.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", choices=["segmenter", "unet"], required=True)
    parser.add_argument("--data", type=Path, required=True, help="usgra-seg folder (images/, masks/)")
    parser.add_argument("--sim", type=Path, help="`russ dataset sim` folder; its last quarter of volunteers is held out")
    parser.add_argument("--sim-every", type=int, default=4, help="train on every n-th simulated frame")
    parser.add_argument("--junction-every", type=int, help="also train on every n-th simulated frame at the bifurcation (vessel 1 and its branch within 4 px)")
    parser.add_argument("--sim-val-every", type=int, default=8, help="validate on every n-th held-out frame")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate (paper: 1e-5 at full size)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--init", type=Path, help="start from these weights (a runs/*.pt of the same model)")
    parser.add_argument("--max-minutes", type=float, default=25.0, help="stop after this many minutes")
    parser.add_argument("--estimated-like", type=float, default=0.0, help="share of training heatmaps shaped as the estimator's attention (wider, or the blurred mask; lower peak)")
    parser.add_argument("--cosine", action="store_true", help="decay the learning rate to 0 over --epochs (cosine), so the last epoch's weights are settled")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 leaves the other cores to other work)")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    guided = args.model == "segmenter"
    started = time.monotonic()

    train_frames, val_frames = data.split(data.load_usgra_seg(args.data, SIZE))
    real_train_count = len(train_frames)
    # Per-instance validation for both models: the instance is the target.
    val_sets = {"real": data.SegmentationSamples(val_frames, guided=True).validation()}
    sim_note = ""
    if args.sim is not None:
        volunteers = len(data.read_index(args.sim)["volunteers"])
        held = data.holdout_volunteers(volunteers)
        sim_train = data.load_sim(args.sim, SIZE, set(range(volunteers)) - set(held), args.sim_every, args.junction_every)
        sim_val = data.load_sim(args.sim, SIZE, set(held), args.sim_val_every)
        train_frames = train_frames + sim_train
        val_sets["sim"] = data.SegmentationSamples(sim_val, guided=True).validation()
        sim_note = (f"; sim {args.sim.name}: {len(sim_train)} frames (1 in {args.sim_every}"
                    + (f", at the bifurcation 1 in {args.junction_every}" if args.junction_every else "") + ") of volunteers "
                    f"0-{held[0] - 1}, held out volunteers {held} ({len(sim_val)} frames, 1 in {args.sim_val_every}, "
                    f"{len(val_sets['sim'])} instances)")
    train = data.SegmentationSamples(train_frames, guided, args.estimated_like)
    model = segmenter.lite() if guided else unet.lite()
    if args.init is not None:
        model.load_state_dict(torch.load(args.init, weights_only=True))
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, args.epochs) if args.cosine else None
    print(f"{args.model}: {real_train_count} real + {len(train_frames) - real_train_count} simulated training "
          f"frames; validation instances: " + ", ".join(f"{k} {len(v)}" for k, v in val_sets.items()), flush=True)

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
        if schedule is not None:
            schedule.step()
        epochs_done = epoch + 1
        elapsed = (time.monotonic() - started) / 60
        line = f"epoch {epochs_done:3d}  loss {np.mean(losses):.4f}  {elapsed:.1f} min"
        if epochs_done % 5 == 0:
            for name, samples in val_sets.items():
                line += f"  val {name}: {describe(evaluate(model, samples, guided))}"
        print(line, flush=True)
        if elapsed > args.max_minutes:
            print(f"stopping: over {args.max_minutes} minutes", flush=True)
            break

    minutes = (time.monotonic() - started) / 60
    results = {name: evaluate(model, samples, guided) for name, samples in val_sets.items()}
    # Every vessel of the frame as the target (the segmenter with an all-zero heatmap).
    all_vessels = evaluate(model, data.SegmentationSamples(val_frames, guided=False).validation(), guided)["all"]
    val_dice = results["real"]["all"]
    guidance = "its pseudo heatmap" if guided else "the image only"
    init_note = f"initialised from {args.init.name}, then " if args.init else ""
    notes = (f"{init_note}{epochs_done} epochs, batch {args.batch}, Adam lr {args.lr}{' cosine to 0' if args.cosine else ''}, Dice+BCE"
             f"{f', {args.estimated_like:.0%} of the heatmaps estimator-shaped' if args.estimated_like else ''}, seed {args.seed}, "
             f"{minutes:.1f} min on {args.threads} CPU thread{'s' if args.threads > 1 else ''}; {real_train_count} real training frames{sim_note}; "
             f"real validation: frames sorted by id, every 5th ({len(val_frames)} frames, "
             f"{len(val_sets['real'])} instances), never trained on; validation_dice: real, per instance "
             f"(target = one vessel instance, given {guidance}); " +
             "; ".join(f"{name} per instance: {describe(r)}" for name, r in results.items()) +
             f"; real, every vessel as target{' (all-zero heatmap)' if guided else ''}: {all_vessels:.3f}")
    print(notes, flush=True)

    RUNS.mkdir(exist_ok=True)
    torch.save(model.state_dict(), RUNS / f"{args.model}-lite.pt")
    img = (1, 1, SIZE, SIZE)
    entry = Entry(
        name="segmenter-lite" if guided else "unet-lite",
        role="segmenter" if guided else "unet_baseline",
        variant="lite",
        trained=True,
        training_data="usgra-seg (github tmkand/usgra-seg, commit 66dc77d, CC-BY 4.0), 128x128, label 2 instances"
        + (f" + russ dataset sim {args.sim.name} (seed {data.read_index(args.sim)['seed']})" if args.sim else ""),
        notes=notes,
        inputs=[Tensor("image", img), Tensor("heatmap", img)] if guided else [Tensor("image", img)],
        outputs=[Tensor("mask", img)],
        validation_dice=val_dice,
    )
    export(model, entry, write_fixture=True)


if __name__ == "__main__":
    main()
