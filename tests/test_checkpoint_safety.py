"""Checkpoints hold no pickle: a crafted file never runs code, never allocates past its own size,
and every way of being wrong is one IntegrityError line (issue 12 item 1)."""

from __future__ import annotations

import io
import json
import math
import pickle
import random
import struct

import numpy as np
import pytest
import torch
from lctrain_fixtures import write_dataset

from lcprep.errors import IntegrityError
from lctrain import checkpoint
from lctrain.cli import main
from lctrain.config import FitConfig
from lctrain.train import fit

pytestmark = pytest.mark.torch


class _RunsCode:
    """What an attacker pickles: unpickling it calls open() on a marker file."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _state(**extra) -> dict:
    return {
        "epoch": 1, "config": FitConfig("d", "o").to_dict(), "classes": ["NLC", "LLC", "RLC"],
        "parts": {}, "optimizers": {}, "scalers": {}, "history": [], "best_macro_f1": 0.5,
        "rng": checkpoint.rng_state(), "manifest_sha256": "0" * 64, **extra,
    }


def test_round_trip_keeps_values_and_types(tmp_path):
    p = tmp_path / "c.pt"
    tensors = {str(d): torch.arange(6).reshape(2, 3).to(d) for d in
               (torch.float32, torch.float64, torch.float16, torch.bfloat16, torch.int64, torch.uint8, torch.bool)}
    tensors["scalar"] = torch.tensor(3.5)
    tensors["empty"] = torch.zeros(0, 4)
    opt = {"state": {0: {"step": torch.tensor(2.0), "exp_avg": torch.ones(3)}},
           "param_groups": [{"lr": 0.1, "betas": (0.9, 0.999), "params": [0], "foreach": None}]}
    state = _state(parts={"spatial": tensors}, optimizers={"spatial": opt},
                   history=[{"loss": float("nan"), "f1": float("inf"), "neg": -math.inf}],
                   weird={"$x": 1, 3: "int key"})
    checkpoint.save(p, state)
    back = checkpoint.load(p)
    for k, t in tensors.items():
        got = back["parts"]["spatial"][k]
        assert got.dtype == t.dtype and got.shape == t.shape and torch.equal(got, t), k
    assert back["optimizers"]["spatial"]["state"][0]["exp_avg"].tolist() == [1, 1, 1]
    assert back["optimizers"]["spatial"]["param_groups"][0]["betas"] == (0.9, 0.999)
    h = back["history"][0]
    assert math.isnan(h["loss"]) and h["f1"] == math.inf and h["neg"] == -math.inf
    assert back["weird"] == {"$x": 1, 3: "int key"}
    # RNG state: restoring it gives the same draws
    checkpoint.set_rng_state(back["rng"])
    a = (torch.rand(3).tolist(), np.random.rand(3).tolist(), random.random())
    checkpoint.set_rng_state(state["rng"])
    assert a == (torch.rand(3).tolist(), np.random.rand(3).tolist(), random.random())
    assert pickle.PROTO not in p.read_bytes()[:16] and not list(tmp_path.glob(".*tmp"))


@pytest.mark.parametrize("how", ["torch.save", "pickle"])
def test_pickled_checkpoint_is_refused_without_running_it(tmp_path, how):
    marker = tmp_path / "pwned"
    p = tmp_path / "evil.pt"
    payload = {"format": "lctrain-checkpoint", "format_version": 1, "x": _RunsCode(str(marker))}
    if how == "torch.save":
        torch.save(payload, p)
    else:
        p.write_bytes(pickle.dumps(payload))
    with pytest.raises(IntegrityError, match="pickle-based checkpoint") as exc:
        checkpoint.load(p)
    assert not marker.exists() and len(str(exc.value).splitlines()) == 1


def _craft(tmp_path, header: dict | bytes, data: bytes = b"", length: int | None = None):
    h = header if isinstance(header, bytes) else json.dumps(header).encode()
    p = tmp_path / "crafted.pt"
    pad = b"\0" * (-(16 + len(h)) % 64)
    p.write_bytes(checkpoint.MAGIC + struct.pack("<Q", len(h) if length is None else length) + h + pad + data)
    return p


def _hdr(tree, arrays=()):
    return {"format": checkpoint.FORMAT, "format_version": checkpoint.VERSION, "tree": tree, "arrays": list(arrays)}


@pytest.mark.parametrize("header, length, expect", [
    (_hdr({}), 10**15, "header of"),
    (b"{" * 10, None, "not JSON"),
    (b"[" * 200_000 + b"]" * 200_000, None, "not JSON|nests deeper"),
    (_hdr(json.loads("[" * 100 + "]" * 100)), None, "nests deeper"),
    (_hdr({"$tensor": 0}, [{"dtype": "float32", "shape": [10**6, 10**6], "offset": 0, "nbytes": 4 * 10**12}]),
     None, "past the end of the file|not an integer"),
    (_hdr({"$tensor": 0}, [{"dtype": "float32", "shape": [4], "offset": 0, "nbytes": 8}]), None, "needs 16"),
    (_hdr({"$tensor": 0}, [{"dtype": "object", "shape": [1], "offset": 0, "nbytes": 8}]), None, "dtype"),
    (_hdr({"$ndarray": 0}, [{"dtype": "|O", "shape": [1], "offset": 0, "nbytes": 8}]), None, "dtype"),
    (_hdr({"$pickle": "gASV"}), None, "unknown tag"),
    (_hdr({"$tensor": 5}), None, "not an integer"),
    (_hdr({"format": "lctrain-checkpoint", "format_version": 2}), None, "'epoch'"),
    ({**_hdr({}), "format_version": 1}, None, "format version 1"),
])
def test_crafted_headers_are_one_line_errors(tmp_path, header, length, expect):
    p = _craft(tmp_path, header, b"\0" * 8, length)
    with pytest.raises(IntegrityError, match=expect) as exc:
        checkpoint.load(p)
    assert len(str(exc.value).splitlines()) == 1


def test_ill_typed_state_fields_are_refused(tmp_path):
    good = _state()
    for change, expect in (
        ({"epoch": "1"}, "'epoch'"),
        ({"classes": [1, 2]}, "classes"),
        ({"parts": {"spatial": {"w": 3}}}, "not a tensor"),
        ({"config": {**good["config"], "width": "wide"}}, "'width'"),
        ({"config": {**good["config"], "resnet_layers": [3, "x"]}}, "resnet_layers"),
        ({"rng": {**good["rng"], "numpy": ("MT19937", np.zeros(3, np.uint32), 0, 0, 0.0)}}, "numpy"),
    ):
        p = tmp_path / "c.pt"
        checkpoint.save(p, {**good, **change})
        with pytest.raises(IntegrityError, match=expect):
            checkpoint.load(p)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    ds = write_dataset(tmp_path_factory.mktemp("ck") / "ds", n_train=6, n_val=3, train_shards=1,
                       val_shards=1, horizon=8, size=48)
    out = tmp_path_factory.mktemp("ck") / "run"
    fit(FitConfig(str(ds), str(out), model="temporal", epochs=1, width=0.125, batch_size=4, workers=0,
                  progress=False, resnet_layers=(1, 1, 1, 1), horizon=8, flow_fields=4))
    return ds, out


def test_cli_eval_and_resume_refuse_a_code_running_checkpoint(tiny, tmp_path, capsys):
    ds, run = tiny
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    torch.save({"x": _RunsCode(str(marker))}, evil)
    out = tmp_path / "resume"
    out.mkdir()
    torch.save({"x": _RunsCode(str(marker))}, out / "last.pt")
    for args in (["eval", str(evil), str(ds), "--out", str(tmp_path / "ev"), "--workers", "0", "--quiet"],
                 ["fit", str(ds), "--out", str(out), "--resume", "--model", "temporal", "--horizon", "8", "--flow-fields", "4",
                  "--workers", "0", "--quiet"]):
        with pytest.raises(SystemExit) as exc:
            main(args)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and "pickle-based checkpoint" in err and len(err.strip().splitlines()) == 1, err
    assert not marker.exists()


def test_config_asking_for_a_bigger_model_than_the_file_holds_is_refused(tiny, tmp_path, capsys):
    ds, run = tiny
    state = checkpoint.load(run / "last.pt")
    state["config"]["width"] = 64.0  # ~4000x the weights: would allocate GBs before load_state_dict
    checkpoint.save(tmp_path / "big.pt", state)
    with pytest.raises(SystemExit) as exc:
        main(["eval", str(tmp_path / "big.pt"), str(ds), "--out", str(tmp_path / "ev"), "--workers", "0", "--quiet"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "holds" in err and len(err.strip().splitlines()) == 1, err
    # and a part whose tensors do not fit the architecture
    state = checkpoint.load(run / "last.pt")
    name = next(iter(state["parts"]))
    key = next(iter(state["parts"][name]))
    state["parts"][name][key] = torch.zeros(10**4)
    checkpoint.save(tmp_path / "shape.pt", state)
    with pytest.raises(SystemExit):
        main(["eval", str(tmp_path / "shape.pt"), str(ds), "--out", str(tmp_path / "ev2"), "--workers", "0", "--quiet"])
    err = capsys.readouterr().err
    assert "does not fit model part" in err and len(err.strip().splitlines()) == 1, err


def test_encoder_refuses_unstorable_values(tmp_path):
    with pytest.raises(TypeError, match="not storable"):
        checkpoint.save(tmp_path / "x.pt", _state(obj=io.BytesIO()))
    assert not (tmp_path / "x.pt").exists()
