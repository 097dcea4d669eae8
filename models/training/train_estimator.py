"""Trains the lite intention estimator on the simulated gaze recordings of a `russ dataset sim
--gaze-recordings R` folder, then exports it to ONNX with its fixture and manifest entry.

    .venv/bin/python train_estimator.py --sim /work/data/sim-gaze-train --select /work/data/sim-select --steps 2500

Target: the pseudo attention heatmap (russ_models.heatmap, at 64x64) of the *committed* vessel at
frame t (recordings.commit: after a deliberate switch the old vessel stays the target until the
gaze has been on the new one for `--commit-ms`); loss BCE + soft Dice against it. The segmenter is
not in the training loop: it is frozen, and its weights exist only as the served ONNX file, which
runs in the closed loops below (russ_models.served).

Mask histories are drawn per window from the paper's mix: perfect (the committed vessel's labels:
what a working closed loop feeds back), imperfect and blank (zeros), and lagging (the committed
labels 1-45 frames late: a loop that has not switched yet). The imperfect ones are the
frozen segmenter's masks given the raw gaze heatmaps (followers of every glance), the mask of the
vessel the gaze was on (`gaze_target`), and the committed vessel's mask shifted/dilated/eroded.
Windows around switches and glances are drawn `--event-weight` times as often as others: they
are where the estimator has to decide, and a few percent of the frames.

The closed loop runs a recording as the live system does: frame by frame, the mask history fed
back from the segmenter's own masks. Model selection runs it on `--select`, a dataset of other
volunteers (another seed), one recording per sweep, every `--select-every` steps; the weights
with the best Dice are exported. Held out, never trained on nor selected with: the last quarter
of the `--sim` volunteers (of 8: 6 and 7); their closed-loop Dice is the manifest's validation
Dice, next to the segmenter given the raw gaze heatmap and given the pseudo heatmap of the
intended vessel, on the same frames. Scores are against the intention itself, not the committed
label. `--threads` torch and ONNX Runtime threads.
"""

import argparse
import copy
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from russ_models import data, estimator, recordings, served
from russ_models.export import Entry, Tensor, export, read_estimator_lite
from russ_models.heatmap import pseudo_heatmap
from russ_models.recordings import (BLANK, GLANCED, HISTORY_FRAMES, HISTORY_SIZE, IMPERFECT, LAG_FRAMES,
                                   LAGGING, PERFECT, PERTURBED)
from train_segmenter import RUNS, dice_loss, dice_score

# Frame rate of the recordings (`russ dataset sim --fps 30`).
FPS = 30.0
# Mask history kinds and how often each is drawn.
KINDS = {PERFECT: 0.3, LAGGING: 0.25, BLANK: 0.1, PERTURBED: 0.15, IMPERFECT: 0.1, GLANCED: 0.1}
# Frames after a glance that still count as its event window.
EVENT_TAIL_FRAMES = 20


def training_windows(recs: list[recordings.Recording], stride: int, event_weight: float
                     ) -> tuple[list[tuple[int, int]], np.ndarray]:
    """(recording, frame) pairs every `stride` frames (every frame inside events) whose committed
    vessel is in view, and their sampling probabilities (events `event_weight` times the rest).
    Events: from a switch of intention to `LAG_FRAMES` after its committed switch (the lagging
    mask histories still show the old vessel until then), and from each glancing frame to
    `EVENT_TAIL_FRAMES` after it."""
    pairs, weights = [], []
    for i, rec in enumerate(recs):
        labels = rec.labels()
        event = np.zeros(rec.frames, dtype=bool)
        for t in range(1, rec.frames):
            if rec.intention[t] != rec.intention[t - 1] and rec.intention[t] and rec.intention[t - 1]:
                until = next((u for u in range(t, rec.frames) if labels[u] == rec.intention[t]), rec.frames)
                event[t : until + LAG_FRAMES] = True
        glancing = (rec.gaze_target != 0) & (rec.gaze_target != labels)
        for t in np.flatnonzero(glancing):
            event[t : t + EVENT_TAIL_FRAMES] = True
        for t in range(rec.frames):
            if not event[t] and t % stride:
                continue
            if rec.label(t).sum() >= data.MIN_INSTANCE_PX:
                pairs.append((i, t))
                weights.append(event_weight if event[t] else 1.0)
    w = np.asarray(weights)
    return pairs, w / w.sum()


def batch(recs, pairs, rng: np.random.Generator):
    """Stacked tensors (gaze history, mask history, pseudo attention target at 64) of the windows
    `pairs`, each with a mask history kind drawn from `KINDS` (imperfect only where the recording
    has the segmenter's masks) and a random horizontal flip (of every input and target alike)."""
    gaze, masks, attentions = [], [], []
    kinds, p = list(KINDS), np.array(list(KINDS.values()))
    for i, t in pairs:
        rec = recs[i]
        kind = kinds[rng.choice(len(kinds), p=p)]
        if kind == IMPERFECT and rec.imperfect is None:
            kind = GLANCED
        g, m = recordings.window(rec, t, kind, rng)
        attention = pseudo_heatmap(rec.label(t), HISTORY_SIZE, rng)
        if rng.random() < 0.5:
            g, m, attention = g[..., ::-1], m[..., ::-1], attention[:, ::-1]
        gaze.append(g)
        masks.append(m)
        attentions.append(attention)

    def stack(arrays):
        return torch.from_numpy(np.ascontiguousarray(np.stack(arrays)[:, None], dtype=np.float32))

    return stack(gaze), stack(masks), stack(attentions)


def attention_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-sample BCE + soft Dice of [B, C, H, W] maps against [B, 1, H, W] targets: [B, C]."""
    p = pred.clamp(1e-6, 1 - 1e-6)
    bce = F.binary_cross_entropy(p, target.expand_as(p), reduction="none").mean(dim=(2, 3))
    inter = (p * target).sum(dim=(2, 3))
    dice = 1 - (2 * inter + 1) / (p.sum(dim=(2, 3)) + target.sum(dim=(2, 3)) + 1)
    return bce + dice


def gate_loss(weights: torch.Tensor, maps: torch.Tensor, target: torch.Tensor, temperature: float
              ) -> torch.Tensor:
    """Cross-entropy of the gate's weights against the hypotheses' own fit to the target (a
    softmax of their negative losses at `temperature`, the loss difference, BCE + Dice, that makes
    one hypothesis e times more right than another): a direct signal for the gate, whose softmax
    otherwise saturates on the hypothesis right most often (the dwell) and stops learning the
    rarer cases where another is right."""
    return -(fit(attention_loss(maps, target), temperature) * torch.log(weights + 1e-6)).sum(dim=1).mean()


def fit(losses: torch.Tensor, temperature: float) -> torch.Tensor:
    """How right each hypothesis is in each window: a softmax of the negative losses [B, 3] at
    `temperature`, outside the graph (a target, not something to train)."""
    return torch.softmax(-losses.detach() / temperature, dim=1)


def expert_loss(maps: torch.Tensor, target: torch.Tensor, temperature: float) -> torch.Tensor:
    """Each hypothesis's own loss, weighted by how right it is in the window (the gate's target):
    without it a hypothesis net learns only through its gate weight, and one the gate stops
    choosing early never becomes good enough to be chosen (models/training/RUNS.md, runs 32, 34)."""
    losses = attention_loss(maps, target)
    return (fit(losses, temperature) * losses).sum(dim=1).mean()


def selection_recordings(root: Path) -> list[recordings.Recording]:
    """One recording per sweep of the selection dataset, cycling through the recording kinds
    (start on the superficial or the deep vessel, with or without a switch) by volunteer."""
    recs = recordings.load_recordings(root, set(range(len(data.read_index(root)["volunteers"]))))
    per_sweep = 1 + max(rec.index for rec in recs)
    return [rec for rec in recs if rec.index == rec.sweep.volunteer % per_sweep]


# The follow statistics of `russ eval estimator` (services/russ/src/eval/switches.rs): attention
# below this maximum points at no vessel; a glance is a false switch at this many consecutive
# frames on the glanced vessel; a switch is followed at the first of this many on the new one.
ATTENTION_FLOOR, FALSE_SWITCH_FRAMES, FOLLOW_FRAMES = 0.1, 3, 10


def attended_vessel(rec: recordings.Recording, t: int, attention: np.ndarray) -> int:
    """The vessel id whose mask (at 128) holds the most of `attention`'s mass (128x128), 0: none."""
    if attention.max() < ATTENTION_FLOOR:
        return 0
    best, mass = 0, 0.0
    for i, vessel in enumerate(rec.sweep.vessel_ids):
        mask = rec.sweep.masks[t, i + 1]
        if mask.sum() < data.MIN_INSTANCE_PX:
            continue
        m = float(attention[mask > 0].sum())
        if m > mass:
            best, mass = vessel, m
    return best


def follow_stats(rec: recordings.Recording, attended: list[int]) -> tuple[int, int, list[float]]:
    """(glances, false switches, switch latencies in ms) of one recording, as `russ eval
    estimator` counts them."""
    visible = lambda t, v: v in rec.sweep.vessel_ids and \
        rec.sweep.masks[t, rec.sweep.vessel_ids.index(v) + 1].sum() >= data.MIN_INSTANCE_PX  # noqa: E731
    # After a switch, the gaze still on the old vessel until it first reaches the new one is
    # the reaction time, not a glance.
    reacting_from = np.zeros(rec.frames, dtype=int)
    for t in range(1, rec.frames):
        i, before = int(rec.intention[t]), int(rec.intention[t - 1])
        reacting_from[t] = (before if i and before else 0) if i != before else reacting_from[t - 1]
        if rec.gaze_target[t] == i:
            reacting_from[t] = 0
    glancing = lambda t, g, i: g and g != i and visible(t, g) and g != reacting_from[t]  # noqa: E731
    glances, false, t, n = 0, 0, 0, rec.frames
    while t < n:
        g, i = int(rec.gaze_target[t]), int(rec.intention[t])
        if glancing(t, g, i):
            end = t + 1
            while end < n and rec.gaze_target[end] == g and rec.intention[end] == i and glancing(end, g, i):
                end += 1
            glances += 1
            run = best = 0
            for u in range(t, end):
                run = run + 1 if attended[u] == g else 0
                best = max(best, run)
            false += best >= FALSE_SWITCH_FRAMES
            t = end
        else:
            t += 1
    starts = [u for u in range(1, n) if rec.intention[u] != rec.intention[u - 1] and rec.intention[u]
              and rec.intention[u - 1]]
    latencies = []
    for k, s in enumerate(starts):
        end, run = (starts[k + 1] if k + 1 < len(starts) else n), 0
        for u in range(s, end):
            run = run + 1 if attended[u] == rec.intention[s] else 0
            if run >= FOLLOW_FRAMES:
                latencies.append((u + 1 - FOLLOW_FRAMES - s) * 1000.0 / FPS)
                break
        else:
            latencies.append(float("inf"))
    return glances, false, latencies


def closed_loop(est, seg, recs: list[recordings.Recording], rng: np.random.Generator, every: int,
                baselines: bool = True, trace=None) -> dict[str, list[float]]:
    """Runs the recordings side by side (one batch row each), each as the live system does; Dice
    per scored frame (every `every`-th with the intended vessel in view) of the segmenter given
    the estimated attention and, with `baselines`, the raw gaze heatmap and the pseudo heatmap of
    the intended vessel. A recording that has ended keeps running on blank frames, unscored.
    `trace(t, gaze, weights, maps, attention, masks)`, if given, sees every frame's tensors (the
    gaze [B, 64, 64], the gate's weights [B, 3], the hypotheses' maps [B, 3, 64, 64], the
    attention [B, 1, 128, 128] and the segmenter's masks [B, 128, 128])."""
    n = len(recs)
    gaze_ring = torch.zeros(n, 1, HISTORY_FRAMES, HISTORY_SIZE, HISTORY_SIZE)
    mask_ring = torch.zeros_like(gaze_ring)
    previous_masks = torch.zeros(n, HISTORY_SIZE, HISTORY_SIZE)
    blank_gaze = np.zeros((HISTORY_SIZE, HISTORY_SIZE), dtype=np.uint8)
    blank_image = np.zeros((recordings.SEGMENTER_SIZE,) * 2, dtype=np.float32)
    scores = {"estimated": []} | ({"raw gaze": [], "pseudo": []} if baselines else {})
    attended = [[] for _ in recs]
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
            weights, maps = est.parts(gaze_ring, mask_ring)
            attention = recordings.upsample(estimator.combine(weights, maps))
            masks = seg(images, attention)[:, 0]
            if trace is not None:
                trace(t, gaze, weights, maps, attention, masks)
            for i, (rec, on) in enumerate(zip(recs, live)):
                if on:
                    attended[i].append(attended_vessel(rec, t, attention[i, 0].numpy()))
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
    stats = [follow_stats(rec, seq) for rec, seq in zip(recs, attended)]
    scores["glances"] = [sum(s[0] for s in stats)]
    scores["false switches"] = [sum(s[1] for s in stats)]
    latencies = [x for s in stats for x in s[2]]
    scores["switch median ms"] = [float(np.median(latencies)) if latencies else float("nan")]
    scores["switch max ms"] = [max(latencies, default=float("nan"))]
    return scores


def validate(est, seg, recs, every: int, baselines: bool = True) -> dict[str, float]:
    est.eval()
    totals = closed_loop(est, seg, recs, np.random.default_rng(1234), every, baselines)
    est.train()
    return {name: float(np.mean(v)) for name, v in totals.items()} | {"frames": len(totals["estimated"])}


def follows(scores: dict[str, float]) -> str:
    return (f"false switches {scores['false switches']:.0f}/{scores['glances']:.0f}, switches followed in "
            f"median {scores['switch median ms']:.0f} ms, at most {scores['switch max ms']:.0f} ms")


DICE_KEYS = ("estimated", "raw gaze", "pseudo")


def describe(scores: dict[str, float]) -> str:
    return ", ".join(f"{k} {scores[k]:.3f}" for k in DICE_KEYS if k in scores) + f", {scores['frames']} frames"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sim", type=Path, required=True, help="`russ dataset sim` folder with gaze recordings")
    parser.add_argument("--select", type=Path, required=True,
                        help="`russ dataset sim` folder (another seed) whose recordings choose the exported weights")
    parser.add_argument("--commit-ms", type=float, default=560.0,
                        help="the gaze's time on a new vessel after which a switch is the target")
    parser.add_argument("--recordings-per-sweep", type=int, help="training recordings used per sweep (default all)")
    parser.add_argument("--imperfect-per-sweep", type=int, default=2,
                        help="recordings per sweep whose imperfect (raw-gaze) masks are precomputed")
    parser.add_argument("--stride", type=int, default=3, help="training windows every n frames outside events")
    parser.add_argument("--event-weight", type=float, default=4.0,
                        help="how much more often windows at switches and glances are drawn")
    parser.add_argument("--val-recordings-per-sweep", type=int, default=4)
    parser.add_argument("--val-every", type=int, default=2, help="score every n-th frame of the closed loop")
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--gate-loss", type=float, default=1.0, help="weight of the gate's own loss")
    parser.add_argument("--gate-temperature", type=float, default=0.05,
                        help="loss difference that makes one hypothesis e times more right than another in "
                             "the gate's target (lower: the target is nearer the best hypothesis alone)")
    parser.add_argument("--gate-temperature-end", type=float,
                        help="the gate temperature at the last step, reached geometrically from --gate-temperature "
                             "(default: constant); a low one from the start starves all but one hypothesis")
    parser.add_argument("--expert-loss", type=float, default=0.0,
                        help="weight of each hypothesis's own loss where it is the right one")
    parser.add_argument("--gaze-point", action="store_true",
                        help="the gate also reads where each frame's gaze points (its heatmap's centre)")
    parser.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate (cosine decay to 1/20)")
    parser.add_argument("--steps", type=int, default=2500, help="training steps")
    parser.add_argument("--select-every", type=int, default=500, help="steps between selection checks")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-minutes", type=float, default=40.0,
                        help="stop training after this many minutes from the start")
    parser.add_argument("--threads", type=int, default=2, help="torch and ONNX Runtime threads")
    parser.add_argument("--evaluate", type=Path,
                        help="only run the held-out closed loop of these weights (a runs/*.pt or an exported "
                             ".onnx), no training")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    started = time.monotonic()
    minutes = lambda: (time.monotonic() - started) / 60  # noqa: E731
    commit_frames = round(args.commit_ms * FPS / 1000.0)

    seg = served.Segmenter(threads=args.threads)
    volunteers = len(data.read_index(args.sim)["volunteers"])
    held = data.holdout_volunteers(volunteers)
    val_recs = recordings.load_recordings(args.sim, set(held), args.val_recordings_per_sweep)
    if args.evaluate:
        est = read_estimator_lite(args.evaluate)
        scores = validate(est, seg, val_recs, args.val_every)
        print(f"{args.evaluate}: held-out closed loop: {describe(scores)}; {follows(scores)}", flush=True)
        return
    train_recs = recordings.load_recordings(args.sim, set(range(volunteers)) - set(held), args.recordings_per_sweep)
    for rec in train_recs:
        recordings.commit(rec, commit_frames)
        if rec.index < args.imperfect_per_sweep:
            recordings.precompute_imperfect(rec, seg)
    select_recs = selection_recordings(args.select)
    pairs, weights = training_windows(train_recs, args.stride, args.event_weight)
    print(f"estimator: {len(train_recs)} training recordings ({len(pairs)} windows), {len(val_recs)} held-out "
          f"recordings of volunteers {held}; imperfect masks of {sum(r.imperfect is not None for r in train_recs)} "
          f"recordings; {len(select_recs)} selection recordings; commit after {commit_frames} frames; "
          f"{minutes():.1f} min", flush=True)

    est = estimator.lite(gaze_point=args.gaze_point)
    optimiser = torch.optim.Adam(est.parameters(), lr=args.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, args.steps, eta_min=args.lr / 20)
    best = {"dice": -1.0, "state": None, "step": 0}

    def select(step: int) -> None:
        """Scores the current weights on the selection recordings and keeps them if best."""
        scores = validate(est, seg, select_recs, args.val_every, baselines=False)
        dice = scores["estimated"]
        print(f"selection closed loop at step {step}: estimated {dice:.3f}, {follows(scores)}  {minutes():.1f} min",
              flush=True)
        RUNS.mkdir(exist_ok=True)
        torch.save(est.state_dict(), RUNS / f"estimator-lite-step{step}.pt")
        if dice > best["dice"]:
            best.update(dice=dice, state=copy.deepcopy(est.state_dict()), step=step)

    def gate_temperature(step: int) -> float:
        end = args.gate_temperature if args.gate_temperature_end is None else args.gate_temperature_end
        return args.gate_temperature * (end / args.gate_temperature) ** (step / args.steps)

    steps, losses = 0, []
    while steps < args.steps and minutes() < args.max_minutes:
        chosen = rng.choice(len(pairs), size=args.batch, replace=False, p=weights)
        gaze, masks, attention = batch(train_recs, [pairs[i] for i in chosen], rng)
        weights_, maps = est.parts(gaze, masks)
        pred = estimator.combine(weights_, maps)
        gate = gate_loss(weights_, maps, attention, gate_temperature(steps))
        loss = attention_loss(pred, attention).mean() + args.gate_loss * gate
        if args.expert_loss:
            loss = loss + args.expert_loss * expert_loss(maps, attention, gate_temperature(steps))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        losses.append(loss.item())
        steps += 1
        if steps % 100 == 0:
            print(f"  step {steps}  loss {np.mean(losses[-100:]):.4f}  {minutes():.1f} min", flush=True)
        if steps % args.select_every == 0:
            select(steps)
    if steps % args.select_every:
        select(steps)
    stopped = "" if steps == args.steps else f" (stopped at {args.max_minutes} min)"
    est.load_state_dict(best["state"])
    print(f"trained {steps} steps{stopped}; selected: step {best['step']} (selection closed loop "
          f"{best['dice']:.3f})", flush=True)
    train_minutes = minutes()

    scores = validate(est, seg, val_recs, args.val_every)
    print(f"held-out closed loop: {describe(scores)}; {follows(scores)}  {minutes():.1f} min", flush=True)
    temperature = f"{args.gate_temperature:g}" + (
        "" if args.gate_temperature_end is None else f" to {args.gate_temperature_end:g}")
    notes = (f"gated: followed / looked at / dwelt on, chosen by a temporal gate; {steps} steps of batch "
             f"{args.batch}{stopped}, BCE+soft Dice against the pseudo attention of the committed vessel "
             f"(switch committed {args.commit_ms:.0f} ms after the gaze reached the new vessel), Adam lr {args.lr} "
             f"cosine, gate loss x{args.gate_loss:g} at temperature {temperature}"
             f"{f', expert loss x{args.expert_loss:g}' if args.expert_loss else ''}"
             f"{', the gaze point read by the gate' if args.gaze_point else ''}; exported: the weights at step "
             f"{best['step']}, the best of the selection checks (every "
             f"{args.select_every} steps, closed loop on {len(select_recs)} recordings of {args.select.name}, "
             f"Dice {best['dice']:.3f}); seed {args.seed}, {train_minutes:.1f} min on {args.threads} CPU threads "
             f"(with loading and selection); {len(train_recs)} recordings of volunteers 0-{held[0] - 1}, "
             f"{len(pairs)} windows (every {args.stride} frames, every frame at switches and glances, drawn "
             f"{args.event_weight:g}x as often), mask histories {', '.join(f'{k} {v:g}' for k, v in KINDS.items())}; "
             f"validation_dice: held-out volunteers {held}, {len(val_recs)} recordings run closed loop "
             f"(fed-back masks), 1 in {args.val_every} frames with the intended vessel in view; "
             f"on the same frames the segmenter with: {describe(scores)}; learned: {follows(scores)}")
    hist = (1, 1, HISTORY_FRAMES, HISTORY_SIZE, HISTORY_SIZE)
    RUNS.mkdir(exist_ok=True)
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
