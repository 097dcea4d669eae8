"""The shipped segmenter, run in ONNX Runtime as the services run it: the frozen segmenter the
estimator is trained for and scored with. Its weights exist only as the committed ONNX file (the
export folds batch norms into the convolutions), so nothing here can drift from what is served."""

from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from .export import MODELS_DIR


class Segmenter:
    """`models/segmenter-lite.onnx` (or another export of it at `path`): (image, heatmap)
    [B, 1, 128, 128] -> mask [B, 1, 128, 128] (the model's batch is 1; a batch runs frame by
    frame)."""

    def __init__(self, path: Path = MODELS_DIR / "segmenter-lite.onnx", threads: int = 2):
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), options,
                                            providers=["CPUExecutionProvider"])

    def __call__(self, images: torch.Tensor, heatmaps: torch.Tensor) -> torch.Tensor:
        images = np.ascontiguousarray(images.numpy(), dtype=np.float32)
        heatmaps = np.ascontiguousarray(heatmaps.numpy(), dtype=np.float32)
        out = [self.session.run(None, {"image": images[i : i + 1], "heatmap": heatmaps[i : i + 1]})[0]
               for i in range(len(images))]
        return torch.from_numpy(np.concatenate(out))
