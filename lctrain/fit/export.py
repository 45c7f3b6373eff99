"""ONNX export of a checkpoint's model, for runtimes without torch (`lctrain export --onnx`).

The exported graph is the whole model as evaluation runs it: every part of the checkpoint, fused
as ``lctrain eval`` and ``predict`` fuse them (the mean of the streams' softmax), so its one output
``probs`` (batch, classes) is what ``predictions.csv`` and ``predictions.parquet`` hold. The batch
size is dynamic; every other dimension is fixed by the checkpoint (docs/onnx.md gives the layout
and normalisation of each input). torch's own exporter (``torch.onnx.export``, the torch.export
path) does the work; it needs the ``onnx`` and ``onnxscript`` packages of the [onnx] extra, and
the check after the export needs ``onnxruntime`` (same extra).
"""

from __future__ import annotations

import json
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from lcprep.errors import ConfigError, needs_extra
from lcprep.io import atomic_path
from lctrain.models.bundle import CLIP_MODELS, fused_probs, part_logits, scored_logits

from . import checkpoint
from .config import FitConfig

OUTPUT = "probs"
MAX_BATCH = 1 << 16  # the dynamic batch dimension's upper bound, as torch.export wants one


@dataclass(frozen=True)
class Exported:
    path: Path
    model: str
    inputs: dict[str, tuple[str | int, ...]]  # name -> shape, "batch" first
    classes: tuple[str, ...]
    max_abs_diff: float | None  # onnxruntime vs torch on the check inputs; None without onnxruntime


def input_shapes(cfg: FitConfig, size: int) -> dict[str, tuple[int, ...]]:
    """Each input of the model's graph and its shape without the batch dimension."""
    rgb, flow = (3, size, size), (2 * cfg.flow_fields, size, size)
    if cfg.model == "trajectory":
        return {"trajectory": (cfg.horizon, 4)}
    if cfg.model == "multiplier":
        return {"spatial": (cfg.frames, *rgb), "temporal": (cfg.frames, *flow)}
    if cfg.model in CLIP_MODELS:
        clip = {"spatial": (cfg.clip_frames, *rgb)}
        return clip | {"trajectory": (cfg.horizon, 4)} if cfg.model == "fused" else clip
    shapes = {"spatial": rgb, "temporal": flow}
    return {k: v for k, v in shapes.items() if cfg.model in (k, "disjoint")}


class FusedModel(nn.Module):
    """The parts of a checkpoint as one module: inputs in :func:`input_shapes` order -> probs."""

    def __init__(self, parts: dict[str, nn.Module], names: tuple[str, ...]):
        super().__init__()
        self.parts = nn.ModuleDict(parts)
        self.names = names

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        batch = dict(zip(self.names, inputs, strict=True))
        logits: list[torch.Tensor] = []
        for name, module in self.parts.items():
            logits += scored_logits(name, part_logits(name, module, batch))
        return fused_probs(logits)


def _require(what: str) -> None:
    for module in ("onnx", "onnxscript"):
        try:
            __import__(module)
        except ModuleNotFoundError:
            raise needs_extra(what, module, "onnx") from None


def check_inputs(shapes: dict[str, tuple[int, ...]], batch: int = 3, seed: int = 0) -> dict[str, np.ndarray]:
    """Inputs of the scale the model sees (standard normal: normalised RGB, centred flow)."""
    rng = np.random.default_rng(seed)
    return {k: rng.standard_normal((batch, *s), dtype=np.float32) for k, s in shapes.items()}


def run_onnx(path: str | Path, inputs: dict[str, np.ndarray]) -> np.ndarray:
    """``probs`` of an exported model in onnxruntime (CPU)."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run([OUTPUT], inputs)[0]


def export_onnx(ckpt: str | Path, out: str | Path, opset: int | None = None, check: bool = True) -> Exported:
    """Write the checkpoint's model as ONNX to ``out`` (atomically), then, with onnxruntime
    installed and ``check``, run it beside torch on a batch of inputs and report the largest
    difference of their probabilities."""
    from .evaluate import parts_from_checkpoint

    _require("lctrain export --onnx")
    state = checkpoint.load(ckpt)
    cfg, parts = parts_from_checkpoint(state, torch.device("cpu"))
    size = int(state.get("input_size", 112))
    shapes = input_shapes(cfg, size)
    names = tuple(shapes)
    model = FusedModel(parts, names).eval()
    classes = tuple(state["classes"])
    example = tuple(torch.zeros((2, *s)) for s in shapes.values())
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    out = Path(out)
    if out.is_dir():
        raise ConfigError(f"--onnx {out}: is a folder; give the file to write, e.g. {out / 'model.onnx'}")
    # The exporter logs and warns about things that do not concern this graph (torchvision ops it
    # skips, its own deprecations); errors still raise.
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")
            program = torch.onnx.export(
                model, example, input_names=list(names), output_names=[OUTPUT],
                dynamic_shapes=(tuple({0: batch} for _ in names),), opset_version=opset, dynamo=True,
                external_data=False, verbose=False,
            )
    finally:
        quiet.setLevel(level)
    meta = program.model.metadata_props
    meta["lctrain.classes"] = json.dumps(list(classes))
    meta["lctrain.model"] = cfg.model
    meta["lctrain.inputs"] = json.dumps({k: ["batch", *s] for k, s in shapes.items()})
    meta["lctrain.config"] = json.dumps(state["config"], sort_keys=True)
    meta["lctrain.layout"] = "docs/onnx.md"
    with atomic_path(out) as tmp:
        program.save(str(tmp))
    diff = None
    if check:
        try:
            import onnxruntime  # noqa: F401
        except ModuleNotFoundError:
            pass
        else:
            inputs = check_inputs(shapes)
            with torch.no_grad():
                ref = model(*(torch.from_numpy(inputs[k]) for k in names)).numpy()
            diff = float(np.abs(run_onnx(out, inputs) - ref).max())
    return Exported(out, cfg.model, {k: ("batch", *s) for k, s in shapes.items()}, classes, diff)
