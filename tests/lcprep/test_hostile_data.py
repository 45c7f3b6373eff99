"""Hostile content that a manifest vouches for (issue 12 items 2, 6, 8): bombs are refused from
their headers, bad samples are one line naming shard and key, ill-typed manifests and
samples.jsonl values are one line (never a traceback), and only files inside the dataset that
the manifest lists with their sha256 are opened."""

from __future__ import annotations

import json
import random
import shutil

import numpy as np
import pytest
from hostile import (
    deep_json,
    jpeg_claiming,
    npy_claiming,
    pickled_npy,
    png_claiming,
    read_samples,
    rewrite_shard,
    sparse_member,
    tar_of,
    vouch,
    with_json,
)
from lctrain_fixtures import sample_meta
from servers import write_tiny_dataset

from lcprep.cli import main as lcprep_main
from lcprep.datasets.verify import verify
from lcprep.errors import IntegrityError
from lcprep.format import tar as remote
from lcprep.format.sample import SampleError, decode_sample, encode_sample, quantise_flow

N, S = 4, 16


def good(rgb_codec: str = "jpg", flow_codec: str = "npy", label: int = 1) -> dict:
    rng = np.random.default_rng(0)
    key = "r1d1-v000001-e000120-f000100"
    rgb = rng.integers(0, 256, (N, S, S, 3), dtype=np.uint8)
    flow = quantise_flow(rng.normal(0, 2, (N - 1, S, S, 2)).astype(np.float32), 20.0)
    meta = sample_meta(key, label, "train", N, S, last=100, rgb_codec=rgb_codec, flow_codec=flow_codec)
    enc = encode_sample(key, rgb, flow, label, meta, rgb_codec=rgb_codec, flow_codec=flow_codec)
    return {**{k: v for k, v in enc.items()}, "__url__": "train-000000.tar"}


def test_a_good_sample_decodes_with_the_manifests_size_and_horizon():
    for rgb_codec, flow_codec in (("jpg", "npy"), ("png", "png"), ("npy", "npy")):
        s = decode_sample(good(rgb_codec, flow_codec), size=S, n_frames=N)
        assert s.rgb.shape == (N, S, S, 3) and s.flow.shape == (N - 1, S, S, 2) and s.label == 1


def _jpg_bomb(raw):
    return {**raw, "rgb.jpg": jpeg_claiming(raw["rgb.jpg"], 32000, 32000)}


@pytest.mark.parametrize("mutate, expect", [
    (lambda r: {**r, "cls": b"7"}, "cls member is b'7'"),
    (lambda r: {**r, "cls": b"abc"}, "expected 0, 1 or 2"),
    (lambda r: {**r, "cls": b"-1"}, "expected 0, 1 or 2"),  # the flip table would make it LLC
    (lambda r: {**r, "cls": b"2"}, "labels disagree"),
    (_jpg_bomb, "image header says 32000x32000"),
    (lambda r: {**r, "rgb.jpg": png_claiming(30000, 30000)}, "holds a PNG"),
    (lambda r: {k: v for k, v in {**r, "rgb.png": png_claiming(30000, 30000)}.items() if k != "rgb.jpg"},
     "image header says 30000x30000"),
    (lambda r: {**r, "flow.npy": pickled_npy()}, "Python objects"),
    (lambda r: {**r, "flow.npy": npy_claiming((10**6, 10**6))}, "header says shape (1000000, 1000000)"),
    (lambda r: {**r, "flow.npy": npy_claiming((N - 1, S, S, 2), "<f8")}, "expected uint8"),
    (lambda r: {**r, "flow.npy": npy_claiming((N - 1, S, S, 2))}, "data bytes"),
    (lambda r: {**r, "flow.npy": b"\x93NUMPY\x01\x00" + b"\xff" * 40}, "not a readable .npy"),
    (lambda r: with_json(r, n_frames=10**9), "n_frames 1000000000, expected 4"),
    (lambda r: with_json(r, size=32000), "json size 32000, expected 16"),
    (lambda r: with_json(r, n_frames="abc"), "sample schema"),
    (lambda r: with_json(r, flow=None), "sample schema"),
    (lambda r: {**r, "json": deep_json()}, "nests too deep"),
    # parses; the validator would recurse
    (lambda r: with_json(r, boxes=json.loads(deep_json(900))), "nests deeper than 64"),
    (lambda r: {**r, "json": b"\xff\xfe"}, "not JSON"),
    (lambda r: {k: v for k, v in r.items() if k != "cls"}, "has no cls member"),
    (lambda r: {k: v for k, v in r.items() if k != "rgb.jpg"}, "has no rgb.* member"),
])
def test_bad_samples_are_one_line_naming_shard_and_key(mutate, expect):
    raw = mutate(good())
    with pytest.raises(SampleError) as exc:
        decode_sample(raw, size=S, n_frames=N)
    msg = str(exc.value)
    assert expect in msg and len(msg.splitlines()) == 1, msg
    assert msg.startswith("train-000000.tar: sample 'r1d1-v000001-e000120-f000100': ")


def test_without_manifest_values_the_json_bounds_the_pixels():
    raw = with_json(_jpg_bomb(good()), n_frames=2000, size=32000, horizon=2000)
    with pytest.raises(SampleError, match="over lcprep's bound"):
        decode_sample(raw)


# ----------------------------------------------------------------------- the reader's caps
def test_sparse_members_are_refused_by_the_reader_and_by_verify(tmp_path):
    ds = write_tiny_dataset(tmp_path / "out")
    bombs = b"".join(sparse_member(f"r1d1-v00000{i}-en-f000100.flow.npy", 250 << 20) for i in range(7))
    rewrite_shard(ds, "train-000000.tar", lambda k, m: None, extra=bombs)
    assert (ds / "train-000000.tar").stat().st_size < 600 << 10  # 7 x 250 MiB in a few KB
    with pytest.raises(IntegrityError, match="is a sparse file"):
        list(remote.iter_tar_samples(ds / "train-000000.tar"))
    msgs = [str(f) for f in verify(ds).findings]
    assert sum("is a sparse file" in m for m in msgs) == 7, msgs


def test_verify_has_the_readers_member_cap(tmp_path):
    ds = write_tiny_dataset(tmp_path / "out")
    huge = tarfile_header_only("r1d1-v000000-en-f000100.rgb.png", 3 << 30)
    rewrite_shard(ds, "train-000001.tar", lambda k, m: None, extra=huge)
    msgs = [str(f) for f in verify(ds).findings]
    assert any("is 3221225472 bytes, over the limit" in m for m in msgs), msgs


def tarfile_header_only(name: str, size: int) -> bytes:
    import tarfile

    info = tarfile.TarInfo(name)
    info.size, info.mode, info.mtime = size, 0o444, 0
    return info.tobuf(format=tarfile.GNU_FORMAT)


def test_verify_reports_bombs_by_shard_and_key_from_headers(tmp_path, capsys):
    ds = write_tiny_dataset(tmp_path / "out")
    rewrite_shard(ds, "train-000000.tar", lambda k, m: {**m, "rgb.png": png_claiming(30000, 30000)})
    rewrite_shard(ds, "train-000001.tar", lambda k, m: {**m, "cls": b"-1"})
    rewrite_shard(ds, "train-000002.tar", lambda k, m: {**m, "flow.npy": npy_claiming((10**12,))})
    with pytest.raises(SystemExit) as exc:
        lcprep_main(["verify", str(ds)])
    out, err = capsys.readouterr()
    assert exc.value.code == 2 and "Traceback" not in out + err
    assert "train-000000.tar: r1d1-v000000-en-f000100: does not decode: rgb image header says 30000x30000" in out
    assert "train-000001.tar: r1d1-v000002-en-f000102: does not decode: cls member is b'-1'" in out
    assert ("train-000002.tar: r1d1-v000004-en-f000104: does not decode: "
            "flow .npy header says shape (1000000000000,)") in out


def test_deep_json_anywhere_is_one_line_never_a_recursion_error(tmp_path, capsys):
    ds = write_tiny_dataset(tmp_path / "out")
    # 30,000 deep: under this tiny dataset's member cap (200,000 deep is refused by the cap)
    rewrite_shard(ds, "train-000000.tar", lambda k, m: {**m, "json": deep_json(30_000)})
    rewrite_shard(ds, "train-000001.tar", lambda k, m: with_json(m, boxes=json.loads(deep_json(900))))
    with pytest.raises(SystemExit) as exc:
        lcprep_main(["verify", str(ds)])
    out, err = capsys.readouterr()
    assert exc.value.code == 2 and "Traceback" not in out + err
    assert "train-000000.tar: r1d1-v000000-en-f000100: json member unreadable: nests too deep" in out
    assert "train-000001.tar: r1d1-v000002-en-f000102: json: (top): nests deeper than 64 levels" in out
    for doc in (deep_json(), b'{"format": "lcprep-dataset", "format_version": 1, "x": ' + deep_json(900) + b"}"):
        (ds / "manifest.json").write_bytes(doc)
        for args in (["verify", str(ds)], ["stats", str(ds)],
                     ["export-mcap", str(ds), "--out", str(tmp_path / "x.mcap")]):
            with pytest.raises(SystemExit) as exc:
                lcprep_main(args)
            out, err = capsys.readouterr()
            assert (exc.value.code == 2 and "Traceback" not in out + err
                    and len(err.strip().splitlines()) == 1), (args, err)


def test_shuffle_buffer_is_bounded_by_bytes():
    from lctrain.data.stream import bounded_shuffle

    pulled = [0]

    def stream():
        for i in range(200):
            pulled[0] += 1
            yield {"i": i, "n": 10 if i % 50 else 400}  # every 50th sample is big

    held_max = 0
    out = []
    for item in bounded_shuffle(stream(), random.Random(0), 64, 500, size_of=lambda r: r["n"]):
        out.append(item["i"])
        held_max = max(held_max, pulled[0] - len(out))
    assert sorted(out) == list(range(200)) and out != list(range(200))
    assert held_max <= 500 // 10  # never more bytes held than the bound (one big sample aside)
    # small samples: the same order as a count-only buffer of 64
    small = list(bounded_shuffle(({"i": i} for i in range(200)), random.Random(3), 64, 10**9, lambda r: 1))
    ref, buf, rng = [], [], random.Random(3)
    for i in range(200):
        if len(buf) < 64:
            buf.append(i)
            continue
        j = rng.randrange(len(buf))
        buf[j], i = i, buf[j]
        ref.append(i)
    rng.shuffle(buf)
    assert [x["i"] for x in small] == ref + buf


# ----------------------------------------------------------------- ill-typed manifests
ILL_TYPED = [
    ("codecs", 5), ("splits", []), ("shards", "train-000000.tar"), ("size", "big"), ("flow", None),
    ("samples_index", 3), ("horizon", "20"), ("classes", {"a": 1}), ("skipped", [1]),
    ("shards", [{"file": "../../etc/passwd", "split": "train", "samples": 1, "bytes": 1, "sha256": "0" * 64}]),
]


@pytest.mark.parametrize("field, value", ILL_TYPED, ids=[f for f, _ in ILL_TYPED])
def test_ill_typed_manifest_fields_are_one_line_errors(tmp_path, capsys, field, value):
    ds = write_tiny_dataset(tmp_path / "out")
    m = json.loads((ds / "manifest.json").read_text())
    m[field] = value
    (ds / "manifest.json").write_text(json.dumps(m))
    for args in (["verify", str(ds)], ["stats", str(ds)],
                 ["export-mcap", str(ds), "--out", str(tmp_path / "x.mcap"), "--limit", "1", "--quiet"],
                 ["preview", str(ds), "r1d1-v000000-en-f000100", "--out", str(tmp_path / "x.png")]):
        with pytest.raises(SystemExit) as exc:
            lcprep_main(args)
        out, err = capsys.readouterr()
        assert exc.value.code != 0 and "Traceback" not in out + err, (args, out, err)
        assert len(err.strip().splitlines()) == 1 and field.split("_")[0] in out + err, (args, out, err)
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x.png").exists()


ROWS = [
    ({"label": "x"}, '"label" as int'),
    ({"label": -1}, '"label" 0, 1 or 2'),
    ({"shard": 5}, '"shard" as str'),
    ({"shard": "/etc/passwd"}, "shard name like"),
    ({"shard": "../../outside/train-000000.tar"}, "shard name like"),
    ({"key": None}, '"key" as str'),
    ({"status": "written!"}, '"status" is'),
]


@pytest.mark.parametrize("change, expect", ROWS, ids=[str(c) for c, _ in ROWS])
def test_ill_typed_samples_jsonl_values_are_one_line_errors(tmp_path, capsys, change, expect):
    ds = write_tiny_dataset(tmp_path / "out")
    lines = (ds / "samples.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    first.update(change)
    lines[0] = json.dumps(first)
    (ds / "samples.jsonl").write_text("\n".join(lines) + "\n")
    # the manifest vouches for the edited index: only the content check stands in the way
    m = json.loads((ds / "manifest.json").read_text())
    data = (ds / "samples.jsonl").read_bytes()
    import hashlib

    m["samples_index"].update(bytes=len(data), sha256=hashlib.sha256(data).hexdigest())
    (ds / "manifest.json").write_text(json.dumps(m))
    for args in (["verify", str(ds)],
                 ["export-mcap", str(ds), "--out", str(tmp_path / "x.mcap"), "--quiet"],
                 ["preview", str(ds), "r1d1-v000001-en-f000101", "--out", str(tmp_path / "x.png")]):
        with pytest.raises(SystemExit) as exc:
            lcprep_main(args)
        out, err = capsys.readouterr()
        assert exc.value.code != 0 and "Traceback" not in out + err, (args, out, err)
        assert expect in out + err and "samples.jsonl:1" in out + err, (args, out, err)


def test_export_and_preview_open_only_vouched_shards_inside_the_dataset(tmp_path, capsys):
    ds = write_tiny_dataset(tmp_path / "out")
    outside = tmp_path / "elsewhere.tar"
    shutil.copy(ds / "train-000000.tar", outside)
    # a shard replaced by a link to a file outside the dataset, the manifest re-signed for it
    (ds / "train-000000.tar").unlink()
    (ds / "train-000000.tar").symlink_to(outside)
    vouch(ds)
    for args in (["export-mcap", str(ds), "--out", str(tmp_path / "x.mcap"), "--keys",
                  "r1d1-v000000-en-f000100", "--quiet"],
                 ["preview", str(ds), "r1d1-v000000-en-f000100", "--out", str(tmp_path / "x.png")]):
        with pytest.raises(SystemExit):
            lcprep_main(args)
        err = capsys.readouterr().err
        assert "resolves outside the dataset folder" in err and len(err.strip().splitlines()) == 1, err
    # a shard the manifest does not vouch for (changed after signing) is not read
    (ds / "train-000000.tar").unlink()
    shutil.copy(outside, ds / "train-000000.tar")
    rows = read_samples(ds / "train-000000.tar")
    (ds / "train-000000.tar").write_bytes(tar_of([(k, [(e, d) for e, d in m if e != "json"] + [("json", b"{}")])
                                                   for k, m in rows]))
    with pytest.raises(SystemExit):
        lcprep_main(["preview", str(ds), "r1d1-v000000-en-f000100", "--out", str(tmp_path / "x.png")])
    assert "size or sha256 differs from the manifest" in capsys.readouterr().err
    # a shard on disk that samples.jsonl names but the manifest does not list
    m = json.loads((ds / "manifest.json").read_text())
    m["shards"] = [s for s in m["shards"] if s["file"] != "train-000000.tar"]
    (ds / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(SystemExit):
        lcprep_main(["preview", str(ds), "r1d1-v000000-en-f000100", "--out", str(tmp_path / "x.png")])
    assert "which the manifest does not list; not opened" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x.png").exists()


def test_verify_never_follows_build_json_names_outside_the_root(tmp_path):
    ds = write_tiny_dataset(tmp_path / "out" / "root")
    root = ds.parent.parent
    secret = tmp_path / "out" / "secret" / "tte-1"
    secret.mkdir(parents=True)
    (secret / "manifest.json").write_text('{"format": "lcprep-dataset"}')
    b = json.loads((root / "build.json").read_text())
    b["datasets"] += ["../secret/tte-1", "/etc", "roi-x3/../../secret/tte-1"]
    (root / "build.json").write_text(json.dumps(b))
    r = verify(root)
    assert r.datasets == ["roi-x3/tte-20"]
    msgs = [str(f) for f in r.findings]
    assert sum("not followed" in m for m in msgs) == 3, msgs
    assert not any("secret" in m and "manifest.json:" in m for m in msgs)
