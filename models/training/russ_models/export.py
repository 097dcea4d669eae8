"""ONNX export, ONNX Runtime check, Rust test fixtures and the model manifest.

Every exported model is:
1. exported with fixed shapes (opset 17, one file, no external data),
2. run in ONNX Runtime on a fixed, reproducible fixture input and compared with PyTorch,
3. for the lite models, written as a fixture (inputs as uint8 .npy holding value * 255, the ONNX
   Runtime output as float32 .npy) under `models/fixtures/<name>/`, which the Rust tests replay,
4. entered in `models/manifest.toml` (replacing an entry of the same name) with its sha256.
"""

import hashlib
import subprocess
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import onnx
import onnx.numpy_helper
import onnxruntime as ort
import torch

from . import estimator

MODELS_DIR = Path(__file__).resolve().parents[2]
MANIFEST = MODELS_DIR / "manifest.toml"
FIXTURES = MODELS_DIR / "fixtures"
OPSET = 17
# Largest |ONNX Runtime - PyTorch| accepted at export.
EXPORT_TOLERANCE = 1e-4


@dataclass
class Tensor:
    name: str
    shape: tuple[int, ...]
    range: tuple[float, float] = (0.0, 1.0)


@dataclass
class Entry:
    name: str
    role: str  # segmenter | estimator | unet_baseline
    variant: str  # lite | paper
    trained: bool
    training_data: str
    notes: str
    inputs: list[Tensor]
    outputs: list[Tensor]
    validation_dice: float | None = None
    extra: dict = field(default_factory=dict)


def code_commit() -> str:
    """Short commit of the training code, `-dirty` when it has uncommitted changes."""
    root = MODELS_DIR.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "models/training"], cwd=root, capture_output=True, text=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("-dirty" if dirty else "")


def fixture_inputs(specs: list[Tensor], seed: int = 7) -> list[np.ndarray]:
    """Reproducible, image-like uint8 inputs: smooth blobs on box-blurred noise."""
    rng = np.random.default_rng(seed)
    out = []
    for spec in specs:
        n = int(np.prod(spec.shape))
        spatial = spec.shape[-2:]
        lead = n // (spatial[0] * spatial[1])
        frames = rng.random((lead, *spatial))
        yy, xx = np.mgrid[0 : spatial[0], 0 : spatial[1]]
        for f in range(lead):
            cy, cx = (0.3 + 0.4 * rng.random(2)) * np.array(spatial)
            r = max(spatial) * 0.12
            frames[f] = 0.5 * frames[f] + np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r))
        frames /= frames.max()
        out.append(np.round(frames * 255).astype(np.uint8).reshape(spec.shape))
    return out


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def export(model: torch.nn.Module, entry: Entry, write_fixture: bool) -> Path:
    """Exports `model`, checks it in ONNX Runtime, writes the fixture and the manifest entry."""
    torch.backends.mha.set_fastpath_enabled(False)
    model.eval()
    path = MODELS_DIR / f"{entry.name}.onnx"
    quantised = fixture_inputs(entry.inputs)
    inputs = [torch.from_numpy(q.astype(np.float32) / 255.0) for q in quantised]
    with torch.no_grad():
        expected = model(*inputs)
        expected = [expected] if isinstance(expected, torch.Tensor) else list(expected)
        torch.onnx.export(
            model,
            tuple(inputs),
            str(path),
            input_names=[t.name for t in entry.inputs],
            output_names=[t.name for t in entry.outputs],
            opset_version=OPSET,
            dynamo=False,
            do_constant_folding=True,
        )
    onnx.checker.check_model(onnx.load(str(path)))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {t.name: x.numpy() for t, x in zip(entry.inputs, inputs)})
    for spec, g, e in zip(entry.outputs, got, expected):
        diff = float(np.abs(g - e.numpy()).max())
        if diff > EXPORT_TOLERANCE:
            raise RuntimeError(f"{entry.name}: ONNX Runtime output `{spec.name}` differs from PyTorch by {diff}")
        print(f"{entry.name}: ONNX Runtime vs PyTorch max |diff| on `{spec.name}` = {diff:.2e}")
    if write_fixture:
        fixture = FIXTURES / entry.name
        fixture.mkdir(parents=True, exist_ok=True)
        for spec, q in zip(entry.inputs, quantised):
            np.save(fixture / f"{spec.name}.npy", q)
        for spec, g in zip(entry.outputs, got):
            np.save(fixture / f"{spec.name}.npy", g.astype(np.float32))
    write_manifest_entry(entry, path)
    print(f"{entry.name}: wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return path


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _tensor_toml(t: dict) -> str:
    shape = ", ".join(str(d) for d in t["shape"])
    lo, hi = t["range"]
    return f'{{ name = {_toml_str(t["name"])}, shape = [{shape}], dtype = "f32", range = [{float(lo)}, {float(hi)}] }}'


def write_manifest_entry(entry: Entry, path: Path) -> None:
    """Replaces (or appends) the entry `entry.name` in the manifest, keeping the others."""
    models = tomllib.loads(MANIFEST.read_text())["model"] if MANIFEST.exists() else []
    new = {
        "name": entry.name,
        "role": entry.role,
        "variant": entry.variant,
        "file": path.name,
        "sha256": sha256(path),
        "trained": entry.trained,
        "training": {"data": entry.training_data, "commit": code_commit(), "notes": entry.notes},
        "inputs": [{"name": t.name, "shape": list(t.shape), "range": list(t.range)} for t in entry.inputs],
        "outputs": [{"name": t.name, "shape": list(t.shape), "range": list(t.range)} for t in entry.outputs],
    }
    if entry.validation_dice is not None:
        new["validation_dice"] = round(float(entry.validation_dice), 4)
    models = [m for m in models if m["name"] != entry.name] + [new]
    order = {"segmenter": 0, "unet_baseline": 1, "estimator": 2}
    models.sort(key=lambda m: (m["variant"] != "lite", order.get(m["role"], 9), m["name"]))
    lines = [
        "# Models shipped with gaze-russ. Written by models/training (russ_models/export.py);",
        "# russ-infer checks each model against its entry at load. Do not edit by hand: re-export.",
        "",
    ]
    for m in models:
        lines += [
            "[[model]]",
            f"name = {_toml_str(m['name'])}",
            f"role = {_toml_str(m['role'])}",
            f"variant = {_toml_str(m['variant'])}",
            f"file = {_toml_str(m['file'])}",
            f"sha256 = {_toml_str(m['sha256'])}",
            f"trained = {'true' if m['trained'] else 'false'}",
        ]
        if "validation_dice" in m:
            lines.append(f"validation_dice = {m['validation_dice']}")
        t = m["training"]
        lines.append(
            f"training = {{ data = {_toml_str(t['data'])}, commit = {_toml_str(t['commit'])}, "
            f"notes = {_toml_str(t.get('notes', ''))} }}"
        )
        lines.append("inputs = [\n" + "".join(f"    {_tensor_toml(x)},\n" for x in m["inputs"]) + "]")
        lines.append("outputs = [\n" + "".join(f"    {_tensor_toml(x)},\n" for x in m["outputs"]) + "]")
        lines.append("")
    MANIFEST.write_text("\n".join(lines))


def with_gaze_point(gate_input_shape) -> bool:
    """Whether an estimator-lite gate of this input weight shape reads the gaze point too."""
    return gate_input_shape[1] == estimator.gate_inputs(gaze_point=True)


def read_estimator_lite(path: Path) -> estimator.IntentionEstimator:
    """The lite estimator, in eval mode, with the weights of a train_estimator.py checkpoint
    (`.pt`) or of an exported ONNX file. The export keeps parameters under their state-dict names
    but folds `recent_logits` into its softmax, a [1, 8, 1, 1] constant; its logarithm gives the
    same softmax back. Checked against ONNX Runtime on the fixture inputs: a file of another
    architecture fails here, not in a misleading score or trace."""
    if path.suffix != ".onnx":
        weights = torch.load(path, weights_only=True)
        est = estimator.lite(gaze_point=with_gaze_point(weights["gate.inp.weight"].shape))
        est.load_state_dict(weights)
        return est.eval()
    arrays = {init.name: onnx.numpy_helper.to_array(init) for init in onnx.load(str(path)).graph.initializer}
    gate_inputs = arrays.get("gate.inp.weight")
    est = estimator.lite(gaze_point=gate_inputs is not None and with_gaze_point(gate_inputs.shape))
    state = est.state_dict()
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
