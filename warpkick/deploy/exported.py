"""Exported networks as the runtime runs them: an ONNX file through onnxruntime or a TorchScript file
through torch, on one CPU thread, with the JSON metadata they carry.

    policy = load_policy("exports/chase/policy.onnx")
    action = policy(observation)          # (dim,) float32 -> (23,) float32
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from warpkick.learn import policy as policy_export
from warpkick.learn.policy import ExportError, PolicyMetadata


class ExportedModel:
    """One input, one output; a single sample in, a single sample out (the batch of 1 is added here)."""

    def __init__(self, path: str | Path, input_name: str, threads: int = 1):
        self.path = Path(path)
        self.input_name = input_name
        if not self.path.is_file():
            raise ExportError(f"exported model {self.path} does not exist")
        if self.path.suffix == ".onnx":
            import onnxruntime

            options = onnxruntime.SessionOptions()
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = threads
            self.session = onnxruntime.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
            self.module = None
        elif self.path.suffix == ".pt":
            self.module, _ = policy_export.load_torchscript(self.path, ())
            self.session = None
        else:
            raise ExportError(f"{self.path}: an exported model is a .onnx or .pt (TorchScript) file")

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, np.float32)[None]
        if self.session is not None:
            return self.session.run(None, {self.input_name: x})[0][0]
        with torch.inference_mode():
            return self.module(torch.from_numpy(x))[0].numpy()


class ExportedPolicy(ExportedModel):
    def __init__(self, path: str | Path, threads: int = 1):
        self.metadata: PolicyMetadata = policy_export.read_metadata(path)
        super().__init__(path, self.metadata.input_name, threads)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if x.shape != self.metadata.input_shape:
            raise ValueError(f"{self.path} takes {self.metadata.input_name} of shape {self.metadata.input_shape}, "
                             f"got {x.shape}")
        return super().__call__(x)


def load_policy(path: str | Path, threads: int = 1) -> ExportedPolicy:
    return ExportedPolicy(path, threads)
