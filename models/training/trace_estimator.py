"""Traces an estimator frame by frame through one recording's closed loop: per frame, the vessel
the simulated operator looks at (`gaze_target`) and the one whose mask holds most of the raw gaze
heatmap (`gaze_on`; they differ where vessels meet), the vessel each of the three hypotheses
points at, the gate's weights, the vessel the attention points at and the one the segmenter then
segments. It shows *why* a switch or a glance goes wrong (models/training/RUNS.md, "Where the
v005 r13 switch goes wrong"); `russ eval estimator` says *that* it does, from the Rust services.

    .venv/bin/python trace_estimator.py --weights ../estimator-lite.onnx --data /work/data/sim-sel16 \\
        --volunteer 5 --recording 13 --frames 120:215 --out v005r13.csv

The closed loop is train_estimator.py's (the recording's own gaze, the served segmenter), so
frames are the recording's and the gaze is the training operator's as recorded. `--weights` is a
`runs/*.pt` of train_estimator.py or an exported estimator-lite ONNX file, whose weights are
read back from its initializers and checked against ONNX Runtime before anything is traced.
"""

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import numpy_helper

from russ_models import estimator, recordings, served
from russ_models.export import EXPORT_TOLERANCE, Tensor, fixture_inputs
from train_estimator import attended_vessel, closed_loop

COLUMNS = ("frame", "intention", "gaze_target", "gaze_on", "followed_on", "looked_at_on", "dwelt_on_on",
           "w_followed", "w_looked_at", "w_dwelt_on", "attention_on", "segmented")


def lite_from_onnx(path: Path) -> estimator.IntentionEstimator:
    """The lite estimator with the weights of an exported ONNX file. The export keeps parameters
    under their state-dict names but folds `recent_logits` into its softmax, a [1, 8, 1, 1]
    constant; its logarithm gives the same softmax back. Checked against ONNX Runtime on the
    fixture inputs: a file of another architecture fails here, not in a misleading trace."""
    est = estimator.lite()
    state = est.state_dict()
    arrays = {init.name: numpy_helper.to_array(init) for init in onnx.load(str(path)).graph.initializer}
    missing = [name for name in state if name != "recent_logits" and name not in arrays]
    recent = [a for name, a in arrays.items() if name not in state and a.shape == (1, estimator.RECENT_FRAMES, 1, 1)]
    problems = ([f"{len(missing)} of its {len(state) - 1} parameters missing, the first {missing[0]}"] if missing
                else []) + ([f"{len(recent)} folded recent-frame weights, not 1"] if len(recent) != 1 else [])
    if problems:
        raise SystemExit(f"{path}: not an estimator-lite export: {'; '.join(problems)}")
    for name in state:
        state[name] = torch.from_numpy(np.log(recent[0].reshape(-1)).copy() if name == "recent_logits"
                                       else arrays[name].copy()).reshape(state[name].shape)
    est.load_state_dict(state)
    est.eval()
    specs = [Tensor("gaze_history", (1, 1, est.frames, est.size, est.size)),
             Tensor("mask_history", (1, 1, est.frames, est.size, est.size))]
    gaze, masks = (x.astype(np.float32) / 255.0 for x in fixture_inputs(specs))
    masks = (masks > 0.5).astype(np.float32)
    expected = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(
        None, {"gaze_history": gaze, "mask_history": masks})[0]
    with torch.no_grad():
        diff = float(np.abs(est(torch.from_numpy(gaze), torch.from_numpy(masks)).numpy() - expected).max())
    if diff > EXPORT_TOLERANCE:
        raise SystemExit(f"{path}: weights read back differ from ONNX Runtime by {diff:.2e}")
    return est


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

    if args.weights.suffix == ".onnx":
        est = lite_from_onnx(args.weights)
    else:
        est = estimator.lite()
        est.load_state_dict(torch.load(args.weights, weights_only=True))
        est.eval()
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
                     attended_vessel(rec, t, masks[0].numpy())])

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
