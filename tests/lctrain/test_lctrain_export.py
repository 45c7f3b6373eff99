"""`lctrain export --onnx`: every model kind, run in onnxruntime on real inputs, equals torch."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from lctrain_fixtures import write_dataset

from lctrain import MODELS
from lctrain.cli import main
from lctrain.data.manifest import load_verified
from lctrain.fit import checkpoint
from lctrain.fit.config import FitConfig
from lctrain.fit.distributed import Dist
from lctrain.fit.evaluate import eval_stream, parts_from_checkpoint
from lctrain.fit.export import FusedModel, input_shapes, run_onnx
from lctrain.fit.options import FitOptions
from lctrain.fit.train import fit

pytestmark = [pytest.mark.torch, pytest.mark.slow]
onnx = pytest.importorskip("onnx", reason="the [onnx] extra is not installed")
pytest.importorskip("onnxruntime", reason="the [onnx] extra is not installed")

FAST = dict(width=0.125, batch_size=4, resnet_layers=(2, 2, 2, 2), frames=2, horizon=8, flow_fields=4, epochs=1)
RUN = dict(workers=0, progress=False)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("onnx") / "ds", n_train=6, n_val=5, train_shards=1,
                         val_shards=1, horizon=8, size=48)


def _real_inputs(state: dict, ds) -> tuple[dict[str, np.ndarray], FitConfig]:
    cfg, opts = FitConfig.from_dict(state["config"]), FitOptions.from_dict(state["config"]).with_(workers=0)
    stream, _ = eval_stream(load_verified(str(ds), None), "val", cfg, opts, Dist())
    items = list(stream)
    names = input_shapes(cfg, int(state["input_size"]))
    return {k: torch.stack([it[k] for it in items]).numpy() for k in names}, cfg


@pytest.mark.parametrize("model", MODELS)
def test_export_runs_in_onnxruntime_as_in_torch(ds, tmp_path, model, capsys):
    run = tmp_path / "run"
    fit(FitConfig(model=model, **FAST), FitOptions(str(ds), str(run), **RUN))
    out = tmp_path / "model.onnx"
    main(["export", str(run / "best.pt"), "--onnx", str(out)])
    printed = capsys.readouterr().out
    assert "largest difference" in printed and "probs" in printed

    state = checkpoint.load(run / "best.pt")
    inputs, cfg = _real_inputs(state, ds)
    names = tuple(inputs)
    graph = onnx.load(str(out))
    assert [i.name for i in graph.graph.input] == list(names) and [o.name for o in graph.graph.output] == ["probs"]
    assert json.loads({p.key: p.value for p in graph.metadata_props}["lctrain.classes"]) == ["NLC", "LLC", "RLC"]
    # the batch dimension is dynamic: the 5 validation samples at once, then one at a time
    _, parts = parts_from_checkpoint(state, torch.device("cpu"))
    torch_model = FusedModel(parts, names).eval()
    with torch.no_grad():
        ref = torch_model(*(torch.from_numpy(inputs[k]) for k in names)).numpy()
    got = run_onnx(out, inputs)
    assert got.shape == (5, 3)
    np.testing.assert_allclose(got, ref, atol=1e-4, rtol=0)
    one = run_onnx(out, {k: v[:1] for k, v in inputs.items()})
    np.testing.assert_allclose(one, ref[:1], atol=1e-4, rtol=0)
    # and torch's side is what `lctrain eval` computes: its fused probabilities per sample
    assert np.allclose(ref.sum(axis=1), 1.0, atol=1e-5)


def test_export_to_a_folder_or_from_a_missing_checkpoint_is_one_line(ds, tmp_path, capsys):
    for args in (["export", str(tmp_path / "nope.pt"), "--onnx", str(tmp_path / "m.onnx")],
                 ["export", str(tmp_path / "nope.pt"), "--onnx", str(tmp_path)]):
        with pytest.raises(SystemExit) as exc:
            main(args)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "m.onnx").exists()
