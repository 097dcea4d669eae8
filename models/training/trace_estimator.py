"""Traces an estimator frame by frame through one recording's closed loop: per frame, the vessel
the simulated operator looks at (`gaze_target`) and the one whose mask holds most of the raw gaze
heatmap (`gaze_on`; they differ where vessels meet), the vessel each of the three hypotheses
points at, the gate's weights, the vessel the attention points at and the one the segmenter then
segments, with how many of that mask's pixels lie on each vessel (a mask of one vessel that
spills onto a neighbour shows there). It shows *why* a switch or a glance goes wrong
(models/training/RUNS.md, "Where the v005 r13 switch goes wrong"); `russ eval estimator` says
*that* it does, from the Rust services.

    .venv/bin/python trace_estimator.py --weights ../estimator-lite.onnx --data /work/data/sim-sel16 \\
        --volunteer 5 --recording 13 --frames 120:215 --out v005r13.csv

The closed loop is train_estimator.py's (the recording's own gaze, the served segmenter), so
frames are the recording's and the gaze is the training operator's as recorded. `--weights` is a
`runs/*.pt` of train_estimator.py or an exported estimator-lite ONNX file
(russ_models.export.read_estimator_lite).
"""

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
import torch

from russ_models import recordings, served
from russ_models.export import read_estimator_lite
from train_estimator import attended_vessel, closed_loop

COLUMNS = ("frame", "intention", "gaze_target", "gaze_on", "followed_on", "looked_at_on", "dwelt_on_on",
           "w_followed", "w_looked_at", "w_dwelt_on", "attention_on", "segmented", "segmented_px")


def on_vessels(rec: recordings.Recording, t: int, mask: np.ndarray) -> str:
    """The pixels of a 128x128 mask on each vessel's ground truth, in the sweep's vessel order
    ("12/0/5"), then those on none ("+3")."""
    truth = [rec.sweep.masks[t, i + 1] > 0 for i in range(len(rec.sweep.vessel_ids))]
    off = mask & ~np.any(truth, axis=0)
    return "/".join(str(int((mask & vessel).sum())) for vessel in truth) + f"+{int(off.sum())}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", type=Path, required=True, help="runs/*.pt or an estimator-lite .onnx")
    parser.add_argument("--data", type=Path, required=True, help="`russ dataset sim --gaze-recordings` folder")
    parser.add_argument("--volunteer", type=int, required=True)
    parser.add_argument("--recording", type=int, required=True, help="recording index within the sweep")
    parser.add_argument("--frames", default=":", help="FIRST:LAST frames written (default all)")
    parser.add_argument("--out", type=Path, help="CSV file (default: standard output)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    est = read_estimator_lite(args.weights)
    recs = [rec for rec in recordings.load_recordings(args.data, {args.volunteer}) if rec.index == args.recording]
    if not recs:
        raise SystemExit(f"{args.data}: volunteer {args.volunteer} has no recording {args.recording}")
    rec = recs[0]
    try:
        first, _, last = args.frames.partition(":")
        first, last = int(first or 0), int(last or rec.frames)
    except ValueError:
        raise SystemExit(f"--frames {args.frames!r}: expected FIRST:LAST, frame numbers (either may be left out)")

    rows = []

    def trace(t, gaze, weights, maps, attention, masks) -> None:
        if not first <= t < last:
            return
        on = lambda heat: attended_vessel(rec, t, recordings.upsample(heat)[0, 0].numpy())  # noqa: E731
        rows.append([t, int(rec.intention[t]), int(rec.gaze_target[t]), on(gaze[:1, None]),
                     *(on(maps[:1, k:k + 1]) for k in range(3)),
                     *(f"{w:.3f}" for w in weights[0].tolist()), attended_vessel(rec, t, attention[0, 0].numpy()),
                     attended_vessel(rec, t, masks[0].numpy()), on_vessels(rec, t, masks[0].numpy() > 0.5)])

    closed_loop(est, served.Segmenter(threads=args.threads), [rec], np.random.default_rng(0), 1,
                baselines=False, trace=trace)
    out = open(args.out, "w", newline="") if args.out else sys.stdout
    writer = csv.writer(out)
    writer.writerow(COLUMNS)
    writer.writerows(rows)
    if args.out:
        out.close()
        print(f"{args.out}: {len(rows)} frames of volunteer {args.volunteer} recording {args.recording} "
              f"(vessels {rec.sweep.vessel_ids}; 0: none)")


if __name__ == "__main__":
    main()
