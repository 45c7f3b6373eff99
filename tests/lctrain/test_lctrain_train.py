"""Training end to end on tiny datasets: overfitting, exact resume, outputs, eval, CLI errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
from lctrain_fixtures import write_dataset

from lcprep.errors import ConfigError, IntegrityError
from lctrain.cli import main
from lctrain.fit import checkpoint
from lctrain.fit.config import FitConfig
from lctrain.fit.evaluate import evaluate_checkpoint
from lctrain.fit.metrics import majority_baseline, summarise
from lctrain.fit.options import FitOptions
from lctrain.fit.train import class_weights, fit

pytestmark = pytest.mark.torch

FAST = dict(width=0.125, batch_size=8, resnet_layers=(2, 2, 2, 2), frames=2)
RUN = dict(workers=0, progress=False)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("lct") / "roi-x3" / "tte-20", n_train=24, n_val=12,
                         train_shards=4, val_shards=2, horizon=20, size=64)


def test_tiny_dataset_overfits_and_writes_the_run(ds, tmp_path):
    out = tmp_path / "run"
    rep = fit(FitConfig(model="disjoint", epochs=8, optimizer="adamw", lr=2e-3, dropout=0.0, augment=False, **FAST),
              FitOptions(str(ds), str(out), **RUN))
    history = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [h["epoch"] for h in history] == list(range(1, 9))
    assert min(h["train"]["loss"] for h in history) < 0.5 * history[0]["train"]["loss"]
    assert all(h["train"]["samples"] == 24 for h in history)
    assert set(history[0]["train"]["loss_parts"]) == {"spatial", "temporal"}
    train_rep = evaluate_checkpoint(out / "best.pt", str(ds), tmp_path / "ev", split="train", workers=0, progress=False)
    assert train_rep["metrics"]["accuracy"] >= 0.9  # it fits its training set
    assert rep["split"] == "val" and rep["metrics"]["samples"] == 12
    assert rep["majority_baseline"]["accuracy"] == pytest.approx(1 / 3)
    saved = json.loads((out / "report.json").read_text())
    assert saved["metrics"]["confusion_matrix"] == rep["metrics"]["confusion_matrix"]
    for png in ("confusion.png", "curves.png"):
        img = cv2.imread(str(out / png))
        assert img is not None and img.shape[0] > 100
    state = checkpoint.load(out / "best.pt")
    f1 = [h["val"]["macro_f1"] for h in history]
    assert state["epoch"] == f1.index(max(f1)) + 1  # best.pt kept from the best epoch, not the last
    assert checkpoint.load(out / "last.pt")["epoch"] == 8
    assert state["manifest_sha256"] == rep["manifest_sha256"] and state["config"]["model"] == "disjoint"
    assert set(state["optimizers"]) == {"spatial", "temporal"}  # each stream its own optimiser
    assert not list(out.glob("*.tmp"))


@pytest.fixture(scope="module")
def small_ds(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("lct") / "small", n_train=12, n_val=4,
                         train_shards=2, val_shards=1, horizon=12, size=48)


@pytest.mark.parametrize("model", ["temporal", "multiplier"])
def test_resume_gives_the_same_weights_as_uninterrupted(small_ds, tmp_path, model):
    ds = small_ds
    base = dict(model=model, optimizer="sgd", lr=1e-2, dropout=0.3, augment=True, seed=3,
                **(FAST | {"batch_size": 4, "flow_fields": 4}), horizon=12)
    full = tmp_path / "full"
    fit(FitConfig(epochs=2, **base), FitOptions(str(ds), str(full), **RUN))
    part = tmp_path / "part"
    fit(FitConfig(epochs=1, **base), FitOptions(str(ds), str(part), **RUN))
    fit(FitConfig(epochs=2, **base), FitOptions(str(ds), str(part), resume=True, **RUN))
    a, b = checkpoint.load(full / "last.pt"), checkpoint.load(part / "last.pt")
    for name in a["parts"]:
        for key, t in a["parts"][name].items():
            assert torch.equal(t, b["parts"][name][key]), f"{name}.{key} differs after resume"
    assert (full / "metrics.jsonl").read_text() == (part / "metrics.jsonl").read_text()


def test_resume_refuses_other_options_and_other_data(ds, tmp_path):
    out = tmp_path / "run"
    cfg, opts = FitConfig(model="spatial", epochs=1, **FAST), FitOptions(str(ds), str(out), **RUN)
    fit(cfg, opts)
    with pytest.raises(ConfigError, match="already holds a run"):
        fit(cfg, opts)
    with pytest.raises(ConfigError, match="different lr"):
        fit(cfg.with_(epochs=2, lr=0.5), opts.with_(resume=True))
    other = write_dataset(tmp_path / "other", n_train=6, n_val=3, train_shards=1, val_shards=1, seed=9)
    with pytest.raises(IntegrityError, match="manifest sha256"):
        fit(cfg.with_(epochs=2), opts.with_(dataset=str(other), resume=True))


def test_cli_fit_eval_and_one_line_errors(ds, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["fit", str(ds), "--model", "temporal", "--epochs", "1", "--width", "0.125", "--batch-size", "8",
            "--workers", "2", "--quiet", "--out", str(out), "--class-weights", "auto"]
    main(args)
    printed = capsys.readouterr().out
    assert "macro-F1" in printed and "majority (NLC)" in printed
    main(["eval", str(out / "best.pt"), str(ds), "--out", str(tmp_path / "ev"), "--workers", "0", "--quiet"])
    assert json.loads((tmp_path / "ev" / "report.json").read_text())["split"] == "val"
    assert f"written to {tmp_path / 'ev'}" in capsys.readouterr().err
    for bad, expect in (
        (["fit", str(tmp_path / "nope"), "--out", str(tmp_path / "x")], "no such file"),
        (["fit", str(ds), "--out", str(tmp_path / "y"), "--workers", "5", "--width", "0.125"], "readers"),
        (["fit", str(ds), "--out", str(tmp_path / "z"), "--horizon", "41"], "--horizon 41"),
        (["eval", str(tmp_path / "none.pt"), str(ds), "--out", str(tmp_path / "e")], "no such checkpoint"),
    ):
        with pytest.raises(SystemExit) as exc:
            main(bad)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and expect in err and len(err.strip().splitlines()) == 1, err


def test_metrics_and_majority_baseline_on_the_papers_balance():
    cm = np.array([[3110, 0, 0], [342, 0, 0], [438, 0, 0]])
    s = summarise(cm, ["NLC", "LLC", "RLC"])
    assert s["accuracy"] == pytest.approx(0.7995, abs=1e-4)
    assert s["balanced_accuracy"] == pytest.approx(1 / 3)
    assert majority_baseline([3110, 342, 438], cm, ["NLC", "LLC", "RLC"])["accuracy"] == pytest.approx(0.7995, abs=1e-4)
    cm2 = np.array([[8, 2, 0], [1, 3, 0], [0, 0, 4]])
    s2 = summarise(cm2, ["NLC", "LLC", "RLC"])
    assert s2["per_class"]["LLC"]["precision"] == pytest.approx(0.6)
    assert s2["per_class"]["LLC"]["recall"] == pytest.approx(0.75)
    assert s2["macro_f1"] == pytest.approx((2 * 0.8 * 8 / 9 / (0.8 + 8 / 9) + 2 * 0.6 * 0.75 / 1.35 + 1.0) / 3)
    assert [round(w, 3) for w in class_weights([3110, 342, 438])] == [0.417, 3.791, 2.96]


def test_model_options_are_recorded_and_rebuilt_from_the_checkpoint(small_ds, tmp_path, capsys):
    from lctrain.fit.evaluate import parts_from_checkpoint

    out = tmp_path / "st"
    main(["fit", str(small_ds), "--model", "multiplier", "--epochs", "1", "--width", "0.125", "--resnet-layers",
          "2,2,2,2", "--frames", "2", "--flow-fields", "4", "--horizon", "12", "--batch-size", "4", "--workers", "0",
          "--quiet", "--st-pool", "space-first", "--appearance-loss-weight", "0.75", "--max-shift", "2",
          "--crop-scale-min", "0.9", "--out", str(out)])
    state = checkpoint.load(out / "last.pt")
    cfg = state["config"]
    assert (cfg["st_pool"], cfg["appearance_loss_weight"], cfg["max_shift"], cfg["crop_scale_min"]) == (
        "space-first", 0.75, 2, 0.9)
    assert cfg["dropout"] is None and cfg["dropout_used"] == 0.8  # the multiplier's default, recorded
    assert cfg["cnn_init"] == "kaiming"
    assert json.loads((out / "report.json").read_text())["config"]["st_pool"] == "space-first"
    fit_cfg, parts = parts_from_checkpoint(state, torch.device("cpu"))
    net = parts["multiplier"]
    assert net.pool == "space-first" and net.appearance.dropout.p == 0.8
    assert fit_cfg.input_spec(train=True).max_shift == 2 and fit_cfg.input_spec(train=True).crop_scale == (0.9, 1.0)
    assert FitConfig(model="temporal").dropout_used == 0.5
    assert FitConfig(model="temporal").with_(model="multiplier").dropout_used == 0.8
    for bad, expect in (
        (["--max-shift", "-1"], "--max-shift"),
        (["--dropout", "1"], "--dropout"),
        (["--appearance-loss-weight", "-0.5"], "--appearance-loss-weight"),
        (["--crop-scale-min", "0"], "--crop-scale-min"),
        (["--cnn-init", "xavier"], "--cnn-init"),
        (["--st-pool", "mean"], "--st-pool"),
    ):
        with pytest.raises(SystemExit) as exc:
            main(["fit", str(small_ds), "--out", str(tmp_path / "bad"), *bad])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and expect in err, err


def test_cosine_schedule_falls_per_step_is_recorded_and_fixes_the_epochs_of_a_resume(ds, tmp_path):
    from lctrain.fit.config import lr_factor

    assert lr_factor("constant", 0.7) == 1.0
    assert lr_factor("cosine", 0.0) == 1.0 and abs(lr_factor("cosine", 0.5) - 0.5) < 1e-12
    assert 0 < lr_factor("cosine", 0.99) < 0.001
    out = tmp_path / "cos"
    cfg, opts = FitConfig(model="spatial", epochs=2, lr_schedule="cosine", **FAST), FitOptions(str(ds), str(out), **RUN)
    fit(cfg, opts)
    state = checkpoint.load(out / "last.pt")
    assert state["config"]["lr_schedule"] == "cosine"
    last_lr = state["optimizers"]["spatial"]["param_groups"][0]["lr"]
    assert 0 < last_lr < 0.5 * cfg.lr  # the last step of the second half of the run
    const = tmp_path / "const"
    fit(cfg.with_(lr_schedule="constant", epochs=1), FitOptions(str(ds), str(const), **RUN))
    assert "lr_schedule" not in checkpoint.load(const / "last.pt")["config"]  # recorded only when used
    with pytest.raises(ConfigError, match="epochs"):  # the cosine spans the run: its length is fixed
        fit(cfg.with_(epochs=3), opts.with_(resume=True))
    fit(cfg.with_(lr_schedule="constant", epochs=2), FitOptions(str(ds), str(const), resume=True, **RUN))
