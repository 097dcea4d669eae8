"""Trains the lite intention estimator on the simulated gaze recordings of a `russ dataset sim
--gaze-recordings R` folder in two stages (paper sec. III-B, IV-A), then exports it to ONNX with
its fixture and manifest entry.

    .venv/bin/python train_estimator.py --sim /work/data/sim-gaze --select /work/data/sim-select \
        --direct-minutes 22 --max-minutes 38

Stage 1, direct supervision (`--direct-minutes`, no segmenter in the loop, ~10x cheaper a step):
the target is the pseudo attention heatmap (russ_models.heatmap, at 64x64) of the vessel the
operator intends at frame t, the loss BCE + soft Dice against it. Stage 2 (until `--max-minutes`)
fine-tunes through the frozen segmenter (runs/segmenter-lite.pt, from train_segmenter.py): the
estimator's attention (64x64, bilinearly upsampled to 128) is the segmenter's heatmap input, and
the loss is Dice + BCE of the segmenter's mask of frame t against the intended vessel.
Mask histories are drawn per window from the paper's mix: perfect (the intended vessel's labels),
imperfect and blank (zeros). The imperfect ones are label-made (the mask of the vessel the gaze
was on, wrong during glances; the intended vessel's mask shifted/dilated/eroded) and, for
`--imperfect-per-sweep` recordings, the frozen segmenter's masks from the raw gaze heatmaps.

The closed loop runs a recording as the live system does: frame by frame, the mask history fed
back from the segmenter's own masks. Model selection runs it on `--select`, a dataset of other
volunteers (another seed), one recording per sweep: after stage 1 and every `--select-every`
stage-2 steps; the weights with the best Dice are exported. Held out, never trained on nor
selected with: the last quarter of the `--sim` volunteers (of 8: 6 and 7); their closed-loop
Dice is the manifest's validation Dice, next to the segmenter given the raw gaze heatmap and
given the pseudo heatmap of the intended vessel, on the same frames. `--threads` torch threads.
"""

import argparse
import copy
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from russ_models import data, estimator, recordings, segmenter
from russ_models.export import Entry, Tensor, export
from russ_models.heatmap import pseudo_heatmap
from russ_models.recordings import (BLANK, GLANCED, HISTORY_FRAMES, HISTORY_SIZE, IMPERFECT, PERFECT,
                                   PERTURBED)
from train_segmenter import RUNS, dice_loss, dice_score


def training_windows(recs: list[recordings.Recording], stride: int) -> list[tuple[int, int]]:
    """(recording, frame) pairs every `stride` frames whose intended vessel is in view."""
    pairs = []
    for i, rec in enumerate(recs):
        for t in range(0, rec.frames, stride):
            if rec.target(t).sum() >= data.MIN_INSTANCE_PX:
                pairs.append((i, t))
    return pairs


def batch(recs, pairs, rng: np.random.Generator):
    """Stacked tensors (gaze history, mask history, image, target mask at 128, pseudo attention
    target at 64) of the windows `pairs`, each with a mask history kind drawn from the mix (blank
    1/4, perfect 1/4, imperfect 1/2 split over the imperfect kinds the recording has) and a random
    horizontal flip (of every input and target alike)."""
    gaze, masks, images, targets, attentions = [], [], [], [], []
    for i, t in pairs:
        rec = recs[i]
        imperfect = [GLANCED, PERTURBED] + ([IMPERFECT] if rec.imperfect is not None else [])
        kind = [PERFECT, BLANK, imperfect[rng.integers(len(imperfect))], imperfect[rng.integers(len(imperfect))]]
        g, m = recordings.window(rec, t, kind[rng.integers(4)], rng)
        image, target = rec.sweep.images[t], rec.target(t)
        attention = pseudo_heatmap(target, HISTORY_SIZE, rng)
        if rng.random() < 0.5:
            g, m, image, target, attention = (g[..., ::-1], m[..., ::-1], image[:, ::-1], target[:, ::-1],
                                              attention[:, ::-1])
        gaze.append(g)
        masks.append(m)
        images.append(image)
        targets.append(target)
        attentions.append(attention)

    def stack(arrays):
        return torch.from_numpy(np.ascontiguousarray(np.stack(arrays)[:, None], dtype=np.float32))

    return stack(gaze), stack(masks), stack(images), stack(targets), stack(attentions)


def selection_recordings(root: Path) -> list[recordings.Recording]:
    """One recording per sweep of the selection dataset, cycling through the recording kinds
    (start on the superficial or the deep vessel, with or without a switch) by volunteer."""
    recs = recordings.load_recordings(root, set(range(len(data.read_index(root)["volunteers"]))))
    per_sweep = 1 + max(rec.index for rec in recs)
    return [rec for rec in recs if rec.index == rec.sweep.volunteer % per_sweep]


def closed_loop(est, seg, recs: list[recordings.Recording], rng: np.random.Generator, every: int,
                baselines: bool = True) -> dict[str, list[float]]:
    """Runs the recordings side by side (one batch row each), each as the live system does; Dice
    per scored frame (every `every`-th with the intended vessel in view) of the segmenter given
    the estimated attention and, with `baselines`, the raw gaze heatmap and the pseudo heatmap of
    the intended vessel. A recording that has ended keeps running on blank frames, unscored."""
    n = len(recs)
    gaze_ring = torch.zeros(n, 1, HISTORY_FRAMES, HISTORY_SIZE, HISTORY_SIZE)
    mask_ring = torch.zeros_like(gaze_ring)
    previous_masks = torch.zeros(n, HISTORY_SIZE, HISTORY_SIZE)
    blank_gaze = np.zeros((HISTORY_SIZE, HISTORY_SIZE), dtype=np.uint8)
    blank_image = np.zeros((recordings.SEGMENTER_SIZE,) * 2, dtype=np.float32)
    scores = {"estimated": []} | ({"raw gaze": [], "pseudo": []} if baselines else {})
    with torch.no_grad():
        for t in range(max(rec.frames for rec in recs)):
            live = [t < rec.frames for rec in recs]
            gaze = torch.from_numpy(np.stack([rec.gaze[t] if on else blank_gaze for rec, on in zip(recs, live)])
                                    .astype(np.float32) / 255.0)
            images = torch.from_numpy(np.stack([rec.sweep.images[t] if on else blank_image
                                                for rec, on in zip(recs, live)]))[:, None]
            gaze_ring = torch.roll(gaze_ring, -1, dims=2)
            mask_ring = torch.roll(mask_ring, -1, dims=2)
            gaze_ring[:, 0, -1] = gaze
            mask_ring[:, 0, -1] = previous_masks
            masks = seg(images, recordings.upsample(est(gaze_ring, mask_ring)))[:, 0]
            previous_masks = torch.from_numpy(recordings.halve((masks > 0.5).numpy()))
            scored = [i for i, (rec, on) in enumerate(zip(recs, live))
                      if on and t % every == 0 and rec.target(t).sum() >= data.MIN_INSTANCE_PX]
            if not scored:
                continue
            targets = [recs[i].target(t) for i in scored]
            scores["estimated"] += [dice_score(masks[i].numpy(), target) for i, target in zip(scored, targets)]
            if not baselines:
                continue
            raw = seg(images[scored], recordings.upsample(gaze[scored, None]))[:, 0]
            pseudo = torch.from_numpy(np.stack([pseudo_heatmap(target, recordings.SEGMENTER_SIZE, rng)
                                                for target in targets]))[:, None]
            given_pseudo = seg(images[scored], pseudo)[:, 0]
            scores["raw gaze"] += [dice_score(m.numpy(), target) for m, target in zip(raw, targets)]
            scores["pseudo"] += [dice_score(m.numpy(), target) for m, target in zip(given_pseudo, targets)]
    return scores


def validate(est, seg, recs, every: int, baselines: bool = True) -> dict[str, float]:
    est.eval()
    totals = closed_loop(est, seg, recs, np.random.default_rng(1234), every, baselines)
    est.train()
    return {name: float(np.mean(v)) for name, v in totals.items()} | {"frames": len(totals["estimated"])}


def describe(scores: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.3f}" if k != "frames" else f"{v} frames" for k, v in scores.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sim", type=Path, required=True, help="`russ dataset sim` folder with gaze recordings")
    parser.add_argument("--segmenter", type=Path, default=RUNS / "segmenter-lite.pt", help="frozen segmenter weights")
    parser.add_argument("--recordings-per-sweep", type=int, default=4, help="training recordings used per sweep")
    parser.add_argument("--imperfect-per-sweep", type=int, default=1,
                        help="recordings per sweep whose imperfect (raw-gaze) masks are precomputed")
    parser.add_argument("--stride", type=int, default=3, help="training windows every n frames")
    parser.add_argument("--val-recordings-per-sweep", type=int, default=1)
    parser.add_argument("--val-every", type=int, default=4, help="score every n-th frame of the closed loop")
    parser.add_argument("--direct-minutes", type=float, default=22.0,
                        help="stage 1 (direct supervision by pseudo attention) until this many minutes")
    parser.add_argument("--direct-batch", type=int, default=16)
    parser.add_argument("--epochs", type=int, default=3, help="most epochs of stage 2")
    parser.add_argument("--batch", type=int, default=8, help="stage 2 batch")
    parser.add_argument("--lr", type=float, default=1e-3, help="stage 1 Adam learning rate")
    parser.add_argument("--finetune-lr", type=float, default=3e-4, help="stage 2 Adam learning rate")
    parser.add_argument("--select", type=Path, required=True,
                        help="`russ dataset sim` folder (another seed) whose recordings choose the exported weights")
    parser.add_argument("--select-every", type=int, default=400, help="stage 2 steps between selection checks")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-minutes", type=float, default=38.0,
                        help="stop training (stage 2) after this many minutes from the start")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--resume", type=Path,
                        help="start from these estimator weights (e.g. runs/estimator-lite-stage1.pt of an earlier "
                             "run); parameters the file lacks keep their initial values")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    started = time.monotonic()

    seg = segmenter.lite()
    seg.load_state_dict(torch.load(args.segmenter, weights_only=True))
    seg.eval()
    for p in seg.parameters():
        p.requires_grad_(False)

    volunteers = len(data.read_index(args.sim)["volunteers"])
    held = data.holdout_volunteers(volunteers)
    train_recs = recordings.load_recordings(args.sim, set(range(volunteers)) - set(held), args.recordings_per_sweep)
    val_recs = recordings.load_recordings(args.sim, set(held), args.val_recordings_per_sweep)
    for rec in train_recs:
        if rec.index < args.imperfect_per_sweep:
            recordings.precompute_imperfect(rec, seg)
    select_recs = selection_recordings(args.select)
    pairs = training_windows(train_recs, args.stride)
    print(f"estimator: {len(train_recs)} training recordings ({len(pairs)} windows), {len(val_recs)} held-out "
          f"recordings of volunteers {held}; imperfect masks of {sum(r.imperfect is not None for r in train_recs)} "
          f"recordings; {len(select_recs)} selection recordings; {(time.monotonic() - started) / 60:.1f} min", flush=True)

    est = estimator.lite()
    resumed = ""
    if args.resume:
        missing, unexpected = est.load_state_dict(torch.load(args.resume, weights_only=True), strict=False)
        if unexpected:
            raise ValueError(f"{args.resume}: parameters {unexpected} are not in the lite estimator")
        resumed = f"initialised from {args.resume.name}" + (f" (new: {', '.join(missing)})" if missing else "") + "; "
        print(resumed, flush=True)
    optimiser = torch.optim.Adam(est.parameters(), lr=args.lr)
    direct_steps, direct_losses = 0, []
    while (time.monotonic() - started) / 60 < args.direct_minutes:
        chosen = rng.choice(len(pairs), size=args.direct_batch, replace=False)
        gaze, masks, _, _, attention = batch(train_recs, [pairs[i] for i in chosen], rng)
        pred = est(gaze, masks)
        loss = F.binary_cross_entropy(pred, attention) + dice_loss(pred, attention)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        direct_losses.append(loss.item())
        direct_steps += 1
        if direct_steps % 100 == 0:
            print(f"  stage 1 step {direct_steps}  loss {np.mean(direct_losses[-100:]):.4f}  "
                  f"{(time.monotonic() - started) / 60:.1f} min", flush=True)
    direct_minutes = (time.monotonic() - started) / 60
    print(f"stage 1: {direct_steps} steps of batch {args.direct_batch}, {direct_minutes:.1f} min", flush=True)
    torch.save(est.state_dict(), RUNS / "estimator-lite-stage1.pt")

    best = {"dice": -1.0, "state": None, "step": 0}

    def select(when: str, step: int) -> None:
        """Scores the current weights on the selection recordings and keeps them if best."""
        dice = validate(est, seg, select_recs, args.val_every, baselines=False)["estimated"]
        print(f"selection closed loop {when}: estimated {dice:.3f}  {(time.monotonic() - started) / 60:.1f} min",
              flush=True)
        if dice > best["dice"]:
            best.update(dice=dice, state=copy.deepcopy(est.state_dict()), step=step)

    # Model selection: the stage-1 model and every `--select-every` stage-2 steps compete on the
    # selection recordings; the best is exported. Stage 2 gets a fresh, slower Adam: the
    # segmenter's gradient is a different and noisier signal than stage 1's, and at stage 1's
    # rate it undid the stage-1 gains in one run (models/training/runs-estimator.log, run 5).
    select("after stage 1", 0)
    optimiser = torch.optim.Adam(est.parameters(), lr=args.finetune_lr)
    epochs_done, steps, selected_at = 0, 0, 0
    stopped = (time.monotonic() - started) / 60 > args.max_minutes
    for epoch in range(0 if stopped else args.epochs):
        losses = []
        order = rng.permutation(len(pairs))
        for start in range(0, len(order), args.batch):
            gaze, masks, image, target, _ = batch(train_recs, [pairs[i] for i in order[start : start + args.batch]], rng)
            pred = seg(image, recordings.upsample(est(gaze, masks)))
            loss = dice_loss(pred, target) + F.binary_cross_entropy(pred, target)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())
            steps += 1
            if steps % 100 == 0:
                print(f"  step {steps}  loss {np.mean(losses[-100:]):.4f}  "
                      f"{(time.monotonic() - started) / 60:.1f} min", flush=True)
            if steps % args.select_every == 0 or (time.monotonic() - started) / 60 > args.max_minutes:
                selected_at = steps
                select(f"at stage 2 step {steps}", steps)
            stopped = (time.monotonic() - started) / 60 > args.max_minutes
            if stopped:
                break
        epochs_done = epoch + 1
        print(f"epoch {epochs_done}  loss {np.mean(losses):.4f}  {(time.monotonic() - started) / 60:.1f} min",
              flush=True)
        if stopped:
            print(f"stopping: over {args.max_minutes} minutes (epoch {epochs_done} partial)", flush=True)
            break
    if steps > selected_at:
        select(f"at the last stage 2 step {steps}", steps)
    est.load_state_dict(best["state"])
    chosen = f"stage 2 step {best['step']}" if best["step"] else "the end of stage 1"
    print(f"selected: {chosen} (selection closed loop {best['dice']:.3f})", flush=True)
    train_minutes = (time.monotonic() - started) / 60

    scores = validate(est, seg, val_recs, args.val_every)
    print(f"held-out closed loop: {describe(scores)}", flush=True)
    notes = (f"gaze and mask residuals; {resumed}stage 1: {direct_steps} steps of batch {args.direct_batch}, "
             f"BCE+soft Dice against the pseudo attention of the intended vessel, Adam lr {args.lr}; stage 2: "
             f"{epochs_done} epochs{' (last partial)' if stopped else ''}, {steps} steps of batch {args.batch}, "
             f"Dice+BCE through the frozen segmenter-lite, Adam lr {args.finetune_lr}; exported: the weights at "
             f"{chosen}, the best of the selection checks (every {args.select_every} stage-2 steps, closed loop "
             f"on {len(select_recs)} recordings of {args.select.name}, Dice {best['dice']:.3f}); seed {args.seed}, "
             f"{train_minutes:.1f} min on {args.threads} CPU threads (with loading and selection); "
             f"{len(train_recs)} recordings of volunteers 0-{held[0] - 1}, windows every {args.stride} frames "
             f"({len(pairs)}), mask histories perfect/imperfect/blank (imperfect: gaze-target vessel masks, "
             f"shifted/dilated/eroded intended masks, segmenter masks for {args.imperfect_per_sweep} "
             f"recording(s) per sweep); "
             f"validation_dice: held-out volunteers {held}, {len(val_recs)} recordings run closed loop "
             f"(fed-back masks), 1 in {args.val_every} frames with the intended vessel in view; "
             f"on the same frames the segmenter with: {describe(scores)}")
    hist = (1, 1, HISTORY_FRAMES, HISTORY_SIZE, HISTORY_SIZE)
    torch.save(est.state_dict(), RUNS / "estimator-lite.pt")
    entry = Entry(
        name="estimator-lite",
        role="estimator",
        variant="lite",
        trained=True,
        training_data=f"russ dataset sim {args.sim.name} (seed {data.read_index(args.sim)['seed']}), gaze recordings",
        notes=notes,
        inputs=[Tensor("gaze_history", hist), Tensor("mask_history", hist)],
        outputs=[Tensor("attention", (1, 1, HISTORY_SIZE, HISTORY_SIZE))],
        validation_dice=scores["estimated"],
    )
    export(est, entry, write_fixture=True)


if __name__ == "__main__":
    main()
