"""Checkpoints hold no pickle: a crafted file never runs code, never allocates past its own size,
damage is refused rather than served, and every way of being wrong is one IntegrityError line
(issue 12 item 1, issue 21 D4, issue 23: safetensors)."""

from __future__ import annotations

import hashlib
import io
import json
import math
import pickle
import random
import struct
from pathlib import Path

import numpy as np
import pytest
import torch
from lctrain_fixtures import write_dataset
from safetensors import safe_open

from lcprep.errors import IntegrityError
from lctrain.cli import main
from lctrain.fit import checkpoint, checkpoint_v2
from lctrain.fit.config import FitConfig, record
from lctrain.fit.options import FitOptions
from lctrain.fit.train import fit

pytestmark = pytest.mark.torch


class _RunsCode:
    """What an attacker pickles: unpickling it calls open() on a marker file."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _state(**extra) -> dict:
    return {
        "epoch": 1, "config": record(FitConfig(), FitOptions("d", "o")), "classes": ["NLC", "LLC", "RLC"],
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
    p.write_bytes(checkpoint_v2.MAGIC + struct.pack("<Q", len(h) if length is None else length) + h + pad + data)
    return p


def _hdr(tree, arrays=()):
    return {"format": checkpoint.FORMAT, "format_version": checkpoint_v2.VERSION, "tree": tree, "arrays": list(arrays)}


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
def test_crafted_version_2_headers_are_one_line_errors(tmp_path, header, length, expect):
    p = _craft(tmp_path, header, b"\0" * 8, length)
    with pytest.raises(IntegrityError, match=expect) as exc:
        checkpoint.load(p)
    assert len(str(exc.value).splitlines()) == 1


FIXTURE_V2 = Path(__file__).parent / "fixtures" / "checkpoint_v2.pt"  # written by lctrain's version-2 writer


def test_a_checkpoint_of_the_earlier_container_still_loads():
    state = checkpoint.load(FIXTURE_V2)
    assert state["epoch"] == 3 and state["manifest_sha256"] == "ab" * 32
    part = state["parts"]["trajectory"]
    assert part["net.0.weight"].shape == (4, 6) and part["count"].item() == 5
    assert state["optimizers"]["trajectory"]["state"][0]["exp_avg"].tolist() == [[1.0] * 6] * 4
    assert math.isnan(state["history"][0]["loss"])
    checkpoint.set_rng_state(state["rng"])  # a usable RNG state


def test_a_version_2_checkpoint_converts_by_a_load_and_save(tmp_path):
    state = checkpoint.load(FIXTURE_V2)
    checkpoint.save(tmp_path / "c.pt", state)
    back = checkpoint.load(tmp_path / "c.pt")
    assert torch.equal(back["parts"]["trajectory"]["net.0.weight"], state["parts"]["trajectory"]["net.0.weight"])
    assert back["rng"]["python"] == state["rng"]["python"]
    assert not (tmp_path / "c.pt").read_bytes().startswith(checkpoint_v2.MAGIC)


def _saved(tmp_path) -> tuple[Path, dict]:
    state = _state(parts={"spatial": {"conv.weight": torch.randn(8, 3, 3, 3),
                                      "bn.num_batches_tracked": torch.tensor(4)}})
    p = tmp_path / "c.pt"
    checkpoint.save(p, state)
    return p, state


def test_the_weights_open_with_safetensors_alone(tmp_path):
    p, state = _saved(tmp_path)
    with safe_open(str(p), "pt") as f:
        spatial = {k.removeprefix("parts.spatial."): f.get_tensor(k)
                   for k in f.keys() if k.startswith("parts.spatial.")}  # noqa: SIM118
        meta = f.metadata()
    assert spatial.keys() == state["parts"]["spatial"].keys()
    assert all(torch.equal(spatial[k], t) for k, t in state["parts"]["spatial"].items())
    doc = json.loads(meta["lctrain"])
    assert doc["format"] == "lctrain-checkpoint" and doc["state"]["epoch"] == 1
    # the recorded digest is the sha256 of every byte after the header, as documented
    blob = p.read_bytes()
    n = struct.unpack("<Q", blob[:8])[0]
    assert doc["tensor_data_sha256"] == hashlib.sha256(blob[8 + n:]).hexdigest()


def test_the_same_state_gives_the_same_bytes_in_every_process(tmp_path):
    import subprocess
    import sys

    code = ("import torch; from lctrain.fit import checkpoint; from lctrain.fit.config import FitConfig, record; "
            "from lctrain.fit.options import FitOptions; torch.manual_seed(0); "
            "s = {'epoch': 1, 'config': record(FitConfig(), FitOptions('d', 'o')), 'parts': "
            "{'p': {'w': torch.randn(3)}}, 'history': [{'a': 1.0}], 'rng': torch.get_rng_state()}; "
            "import sys; checkpoint.save(sys.argv[1], s)")
    for i in range(3):  # safetensors writes metadata keys in a per-process hash order
        subprocess.run([sys.executable, "-c", code, str(tmp_path / f"{i}.pt")], check=True, timeout=120)
    assert len({(tmp_path / f"{i}.pt").read_bytes() for i in range(3)}) == 1


def test_flipped_tensor_bytes_are_refused(tmp_path):
    p, _ = _saved(tmp_path)
    blob = bytearray(p.read_bytes())
    start = 8 + struct.unpack("<Q", blob[:8])[0]
    for i in range(start, len(blob), 997):  # every 997th data byte (the audit's damage)
        blob[i] ^= 0xFF
    p.write_bytes(bytes(blob))
    with pytest.raises(IntegrityError, match="damaged checkpoint") as exc:
        checkpoint.load(p)
    assert len(str(exc.value).splitlines()) == 1
    # one flipped bit in the last byte is enough
    (tmp_path / "one").mkdir()
    p2, _ = _saved(tmp_path / "one")
    b2 = bytearray(p2.read_bytes())
    b2[-1] ^= 1
    p2.write_bytes(bytes(b2))
    with pytest.raises(IntegrityError, match="damaged checkpoint"):
        checkpoint.load(p2)


@pytest.mark.parametrize("junk", [b"\0", b"x" * (1 << 20)])
def test_trailing_bytes_are_refused(tmp_path, junk):
    p, _ = _saved(tmp_path)
    with open(p, "ab") as f:
        f.write(junk)
    with pytest.raises(IntegrityError, match="damaged checkpoint|bytes after") as exc:
        checkpoint.load(p)
    assert len(str(exc.value).splitlines()) == 1


def _st_file(tmp_path, header: dict, data: bytes, length: int | None = None) -> Path:
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    p = tmp_path / "crafted.safetensors"
    p.write_bytes(struct.pack("<Q", len(h) if length is None else length) + h + data)
    return p


def _st_meta(state: dict | str = "{}", **extra) -> dict:
    body = extra.pop("data", b"\0" * 16)
    doc = json.dumps({"format": checkpoint.FORMAT, "format_version": checkpoint.VERSION,
                      "tensor_data_sha256": hashlib.sha256(body).hexdigest(), "state": "@STATE@"})
    return {"__metadata__": {"lctrain": doc.replace('"@STATE@"',
                                                    state if isinstance(state, str) else json.dumps(state))},
            **extra}


@pytest.mark.parametrize("header, length, expect", [
    ({"a": {"dtype": "F32", "shape": [10**6, 10**6], "data_offsets": [0, 16]}}, None, "safetensors"),
    ({"a": {"dtype": "F32", "shape": [4], "data_offsets": [0, 4 * 10**12]}}, None, "safetensors|bytes after"),
    ({"a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]},
      "b": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]}},
     None, "safetensors|bytes after"),
    ({}, 10**15, "header of"),
    ({"__metadata__": {"format": "pt"}}, None, "not an lctrain checkpoint"),
    ({"__metadata__": {"lctrain": '{"format": "other"}'}}, None, "not an lctrain checkpoint"),
    ({"__metadata__": {"lctrain": "{" * 10}}, None, "not JSON"),
])
def test_lying_safetensors_headers_are_one_line_errors(tmp_path, header, length, expect):
    p = _st_file(tmp_path, header, b"\0" * 16 if set(header) - {"__metadata__"} else b"", length)
    with pytest.raises(IntegrityError, match=expect) as exc:
        checkpoint.load(p)
    assert len(str(exc.value).splitlines()) == 1


@pytest.mark.parametrize("state, tensors, expect", [
    ({"x": {"$tensor": "missing"}}, {}, "does not hold"),
    ({"x": {"$tensor": "a"}, "y": {"$tensor": "a"}}, {"a": [0, 16]}, "referenced twice"),
    ({}, {"a": [0, 16]}, "does not name"),
    ({"x": {"$pickle": "gASV"}}, {"a": [0, 16]}, "unknown tag"),
    ({"x": {"$ndarray": ["a", "|O"]}}, {"a": [0, 16]}, "dtype"),
    ("[" * 100_000 + "]" * 100_000, {"a": [0, 16]}, "not JSON|not a JSON object|nests deeper"),
])
def test_lying_checkpoint_states_are_one_line_errors(tmp_path, state, tensors, expect):
    data = b"\0" * 16 if tensors else b""
    header = _st_meta(state, data=data,
                      **{k: {"dtype": "F32", "shape": [4], "data_offsets": v} for k, v in tensors.items()})
    p = _st_file(tmp_path, header, data)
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
    fit(FitConfig(model="temporal", epochs=1, width=0.125, batch_size=4, resnet_layers=(1, 1, 1, 1), horizon=8,
                  flow_fields=4), FitOptions(str(ds), str(out), workers=0, progress=False))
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
                 ["fit", str(ds), "--out", str(out), "--resume", "--model", "temporal", "--horizon", "8",
                  "--flow-fields", "4", "--workers", "0", "--quiet"]):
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
    want = list(checkpoint.load(run / "last.pt")["parts"][name][key].shape)
    assert f"parameter {key!r} is expected as {want}, the checkpoint holds [10000]" in err, err


def test_a_checkpoint_with_fifty_class_names_is_named_in_a_short_line(tiny, tmp_path, capsys):
    _, run = tiny
    state = checkpoint.load(run / "last.pt")
    state["classes"] = [f"class-{i:02d}" for i in range(50)]
    checkpoint.save(tmp_path / "fifty.pt", state)
    with pytest.raises(SystemExit) as exc:
        main(["predict", str(tmp_path / "fifty.pt"), str(tmp_path), "--out", str(tmp_path / "pred")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, err
    assert "50 classes" in err and "(42 more)" in err and "class-49" not in err and len(err) < 400, err


def test_encoder_refuses_unstorable_values(tmp_path):
    with pytest.raises(TypeError, match="not storable"):
        checkpoint.save(tmp_path / "x.pt", _state(obj=io.BytesIO()))
    assert not (tmp_path / "x.pt").exists()


def test_cli_eval_refuses_a_damaged_checkpoint_in_one_line(tiny, tmp_path, capsys):
    ds, run = tiny
    blob = bytearray((run / "best.pt").read_bytes())
    start = 8 + struct.unpack("<Q", blob[:8])[0]
    for i in range(start, len(blob), 997):
        blob[i] ^= 0xFF
    bad = tmp_path / "flipped.pt"
    bad.write_bytes(bytes(blob))
    junk = tmp_path / "junk.pt"
    junk.write_bytes((run / "best.pt").read_bytes() + b"\0" * (1 << 20))
    for p in (bad, junk):
        with pytest.raises(SystemExit) as exc:
            main(["eval", str(p), str(ds), "--out", str(tmp_path / "ev"), "--workers", "0", "--quiet"])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and str(p) in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "ev").exists()
