"""verify: a clean tiny dataset passes; each kind of damage is found and named."""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from servers import s3_bucket, s3_server  # noqa: F401

from lcprep.build import skipped_row
from lcprep.cli import cli
from lcprep.config import BuildConfig
from lcprep.datasets.verify import verify
from lcprep.format.manifest import ShardEntry
from lcprep.format.names import BUILD_JSON, dataset_name, shard_name
from lcprep.format.records import codecs_record, written_row
from lcprep.format.sample import NO_EVENT, encode_sample, quantise_flow
from lcprep.format.store import write_build_json, write_manifest
from lcprep.io.urls import read_bytes
from lcprep.pipeline.windows import Skipped, sample_key
from lcprep.prevention.model import CLASS_NAMES

N, S = 4, 16
CONFIG = BuildConfig(scales=(3,), ttes=(20,), horizon=N, size=S, shard_max_samples=2)
VERSIONS = {"lcprep": "0.1.0", "python": "3.11", "numpy": "2", "opencv": "5", "webdataset": "1.0.2"}


def sample_meta(key: str, label: int, split: str, track: int, last: int, tte: int = 20, scale: int = 3) -> dict:
    first = last - N + 1
    fe = last + tte if label else None
    return {
        "key": key,
        "lcprep_version": "0.1.0",
        "source": {"drive": "r1d1", "record": 1, "drive_index": 1, "video": "video_camera1.mp4"},
        "track_id": track,
        "category": 3,
        "label": label,
        "class_name": CLASS_NAMES[label],
        "tte": tte,
        "horizon": N,
        "first_frame": first,
        "last_frame": last,
        "frames_to_event": -1 if fe is None else fe - last,
        "event": NO_EVENT if fe is None else {
            "type": 2 + label, "type_name": "left-lc" if label == 1 else "right-lc",
            "f0": fe - 10, "fe": fe, "ff": fe + 10, "blinker": 1, "id_l": -1,
        },
        "split": split,
        "roi_scale": scale,
        "size": S,
        "boxes": [[10.0 + i, 20.0, 50.0 + i, 60.0] for i in range(N)],
        "roi_boxes": [[-30.0 + i, -20.0, 90.0 + i, 100.0] for i in range(N)],
        "padding_fraction": [0.2] * N,
        "interpolated": [False] * N,
        "n_frames": N,
        "flow": {"algorithm": "farneback", "params": dict(CONFIG.flow.params), "bound": CONFIG.flow.bound,
                 "clipped_fraction": 0.0},
        "codecs": codecs_record(CONFIG),
        "jitter": 0,
        "other_events": [0] * N,
        "other_event_types": [0] * N,
    }


def encoded(key: str, label: int, split: str, track: int, last: int, tte: int, scale: int) -> dict:
    rng = np.random.default_rng(track * 1000 + last)
    rgb = rng.integers(0, 256, (N, S, S, 3), dtype=np.uint8)
    flow = quantise_flow(rng.normal(0, 3, (N - 1, S, S, 2)).astype(np.float32), CONFIG.flow.bound)
    meta = sample_meta(key, label, split, track, last, tte, scale)
    return encode_sample(key, rgb, flow, label, meta, CONFIG.rgb_codec, CONFIG.flow_codec, CONFIG.jpeg_quality)


Mutate = Callable[[dict], dict]


def write_tar(path: Path, samples: list[dict]) -> None:
    import webdataset as wds

    with wds.TarWriter(str(path), mtime=0) as w:
        for s in samples:
            w.write(s)


def write_dataset(out: Path, scale: int = 3, tte: int = 20, mutate: Mutate | None = None,
                  build_json: bool = True) -> Path:
    """A dataset of 5 written samples (3 train, 2 val) and 2 skipped windows, as the packer writes it."""
    d = out / dataset_name(scale, tte)
    d.mkdir(parents=True, exist_ok=True)
    plan = [(1, "train", 11, 100), (0, "train", 12, 140), (2, "train", 13, 200), (0, "val", 20, 90),
            (1, "val", 21, 300)]
    rows, by_split = [], {"train": [], "val": []}
    for label, split, track, last in plan:
        key = sample_key(1, 1, track, last + tte if label else None, last)
        s = encoded(key, label, split, track, last, tte, scale)
        by_split[split].append(mutate(s) if mutate else s)
    shards = []
    for split, samples in by_split.items():
        for i in range(0, len(samples), CONFIG.shard_max_samples):
            name = shard_name(split, i // CONFIG.shard_max_samples)
            chunk = samples[i : i + CONFIG.shard_max_samples]
            write_tar(d / name, chunk)
            shards.append(ShardEntry.of_file(d / name, split, len(chunk)))
            rows += [written_row(s["__key__"], split, int(s["cls"]), name) for s in chunk]
    rows.append(skipped_row(Skipped(sample_key(1, 1, 30, 400, 380), "r1d1", 30, 1, tte, 380, "gap", "5 missing")))
    rows.append(skipped_row(Skipped(sample_key(1, 1, 31, None, 50), "r1d1", 31, 0, tte, 50, "past-video-end")))
    write_manifest(d, config=CONFIG, scale=scale, tte=tte, inputs=[], shards=shards, rows=rows,
                      versions_=VERSIONS)
    if build_json:
        names = sorted({*json.loads(read_bytes(out / BUILD_JSON)).get("datasets", []),
                        dataset_name(scale, tte)}) if (out / BUILD_JSON).exists() else [dataset_name(scale, tte)]
        write_build_json(out, CONFIG, [], names, versions_=VERSIONS)
    return d


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("clean")
    write_dataset(out)
    return out


@pytest.fixture
def build(clean, tmp_path) -> Path:
    """A fresh copy of the clean build to damage."""
    shutil.copytree(clean, tmp_path / "b")
    return tmp_path / "b"


def messages(report) -> list[str]:
    return [str(f) for f in report.findings]


def test_clean_dataset_passes_from_root_and_from_dataset_folder(clean):
    r = verify(clean)
    assert r.ok, messages(r)
    assert (r.datasets, r.shards, r.samples) == (["roi-x3/tte-20"], 3, 5)
    r = verify(clean / "roi-x3" / "tte-20")
    assert r.ok and r.samples == 5 and r.datasets == ["."]
    res = CliRunner().invoke(cli, ["verify", str(clean), "--no-progress"])
    assert res.exit_code == 0 and "5 sample(s) checked: OK" in res.output


def test_a_flipped_byte_is_named_by_shard(build):
    shard = build / "roi-x3/tte-20/train-000001.tar"
    data = bytearray(shard.read_bytes())
    data[700] ^= 0xFF  # inside the first member's data
    shard.write_bytes(bytes(data))
    msgs = messages(verify(build))
    assert any("train-000001.tar" in m and "sha256" in m for m in msgs), msgs
    assert not any("train-000000.tar" in m for m in msgs)


def test_truncated_shard_reports_size_count_and_unreadable(build):
    shard = build / "roi-x3/tte-20/val-000000.tar"
    shard.write_bytes(shard.read_bytes()[:3000])
    msgs = messages(verify(build))
    assert any("val-000000.tar" in m and "size 3000 bytes" in m for m in msgs), msgs
    assert any("val-000000.tar" in m and ("unreadable" in m or "holds" in m) for m in msgs), msgs


def test_stray_shard_and_leftover_tmp_are_reported(build):
    d = build / "roi-x3/tte-20"
    shutil.copy(d / "train-000000.tar", d / "train-000007.tar")
    (d / "val-000001.tar.tmp").write_bytes(b"partial")
    msgs = messages(verify(build))
    assert any("train-000007.tar" in m and "does not list" in m for m in msgs), msgs
    assert any("val-000001.tar.tmp" in m and "leftover" in m for m in msgs), msgs


def test_missing_shard_and_missing_manifest(build):
    (build / "roi-x3/tte-20/train-000000.tar").unlink()
    msgs = messages(verify(build))
    assert any("train-000000.tar" in m and "missing" in m for m in msgs), msgs
    assert any("in no shard" in m for m in msgs)
    other = build / "roi-x1/tte-20"
    other.mkdir(parents=True)
    write_build_json(build, CONFIG, [], ["roi-x1/tte-20", "roi-x3/tte-20"], versions_=VERSIONS)
    r = verify(build)
    assert not r.ok and any("1 of 2 dataset(s) without manifest.json: roi-x1/tte-20" in m for m in r.incomplete), r


def _relabel(s: dict) -> dict:
    if s["__key__"].endswith("f000140"):
        s["cls"] = b"2"
    return s


def _extra_field(s: dict) -> dict:
    meta = json.loads(s["json"])
    meta["surprise"] = 1
    meta["padding_fraction"][0] = 1.5
    s["json"] = json.dumps(meta).encode()
    return s


def _bad_jpeg(s: dict) -> dict:
    if s["__key__"].endswith("f000090"):
        s["rgb.jpg"] = b"\xff\xd8 not a jpeg"
    return s


def _wrong_shape(s: dict) -> dict:
    meta = json.loads(s["json"])
    meta["size"] = 32  # json says 32 px, the strip holds 16 px frames
    s["json"] = json.dumps(meta).encode()
    return s


@pytest.mark.parametrize(
    ("mutate", "expect"),
    [
        (_relabel, "labels disagree"),
        (_extra_field, "json: (top): Additional properties"),
        (_extra_field, "padding_fraction/0"),
        (_bad_jpeg, "does not decode"),
        (_wrong_shape, "json size 32, expected 16"),
    ],
)
def test_sample_level_problems_name_the_key(tmp_path, mutate, expect):
    write_dataset(tmp_path, mutate=mutate)
    r = verify(tmp_path)
    hits = [f for f in r.findings if expect in f.message]
    assert hits, messages(r)
    assert all(f.key.startswith("r1d1-v0000") and f.file.endswith(".tar") for f in hits)


def test_unsafe_member_names_are_reported(build):
    d = build / "roi-x3/tte-20"
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for name in ("../evil.json", "sub/dir.cls"):
            info = tarfile.TarInfo(name)
            info.size = 2
            tar.addfile(info, io.BytesIO(b"{}"))
    (d / "val-000000.tar").write_bytes(buf.getvalue())
    msgs = messages(verify(build))
    assert any("'../evil.json'" in m and ("separator" in m or "'..'" in m) for m in msgs), msgs
    assert any("'sub/dir.cls'" in m for m in msgs)


def test_manifest_and_index_tampering(build):
    d = build / "roi-x3/tte-20"
    m = json.loads((d / "manifest.json").read_text())
    m["shards"][0]["samples"] = 5
    del m["codecs"]["rgb"]["lossy"]
    (d / "manifest.json").write_text(json.dumps(m))
    with open(d / "samples.jsonl", "a") as f:
        f.write('{"key":"zzz","status":"written","split":"train","label":0,"shard":"train-000000.tar"}\n')
    msgs = messages(verify(build))
    assert any("manifest.json" in m and "codecs/rgb" in m and "lossy" in m for m in msgs), msgs
    assert any("train-000000.tar" in m and "holds 2 sample(s), manifest says 5" in m for m in msgs), msgs
    assert any("samples.jsonl" in m and "sha256" in m for m in msgs), msgs
    assert any("zzz" in m and "in no shard" in m for m in msgs), msgs


def test_cli_exits_non_zero_with_one_summary_line_and_names_missing_dirs(build, tmp_path):
    (build / "roi-x3/tte-20/val-000000.tar").write_bytes(b"")
    res = CliRunner().invoke(cli, ["verify", str(build), "--no-progress"], standalone_mode=False,
                             catch_exceptions=True)
    assert res.exception is not None and "problem(s)" in str(res.exception)
    assert "val-000000.tar" in res.output
    from lcprep.cli import main

    for target in (build, tmp_path / "nope", tmp_path):
        with pytest.raises(SystemExit) as exc:
            main(["verify", str(target), "--no-progress"])
        assert exc.value.code != 0


def test_a_file_url_is_read_through_fsspec(clean):
    r = verify("file://" + str(clean))
    assert r.ok and r.samples == 5, messages(r)


def test_shard_numbering_holes_and_index_split_mismatch(build):
    d = build / "roi-x3/tte-20"
    (d / "train-000001.tar").rename(d / "train-000003.tar")
    m = json.loads((d / "manifest.json").read_text())
    for sh in m["shards"]:
        sh["file"] = sh["file"].replace("train-000001", "train-000003")
    (d / "manifest.json").write_text(json.dumps(m))
    lines = (d / "samples.jsonl").read_text().splitlines()
    rows = [json.loads(line) for line in lines]
    victim = next(r for r in rows if r.get("shard") == "val-000000.tar")
    victim["split"] = "train"
    (d / "samples.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    msgs = messages(verify(build))
    assert any("train shards are not numbered 0..1" in m for m in msgs), msgs
    assert any(victim["key"] in m and "split 'train', the shard is val" in m for m in msgs), msgs


def test_build_json_fields_are_checked(build):
    b = json.loads((build / "build.json").read_text())
    b["created"] = "today"
    del b["versions"]
    (build / "build.json").write_text(json.dumps(b))
    msgs = messages(verify(build))
    assert any(m.startswith("build.json") and "['versions']" in m and "['created']" in m for m in msgs), msgs


@pytest.mark.parametrize(("opencv", "apply", "kernel", "warned"),
                         [("4.10.0", True, "cubic", True), ("4.10.0", True, None, True),
                          ("5.0.0", True, "cubic", False), ("4.10.0", False, None, False),
                          ("4.10.0", True, "linear", False)])
def test_undistorted_drives_built_under_another_cubic_remap_are_named(build, monkeypatch, opencv, apply, kernel,
                                                                      warned):
    # What a rebuild would change is said, not failed: the build is still valid as built. The linear
    # kernel's fixed-point remap gives the same pixels on every OpenCV; cubic, and a drive built
    # before the kernel was recorded (float maps), do not.
    import cv2

    monkeypatch.setattr(cv2, "__version__", "5.1.0")
    names = json.loads((build / "build.json").read_text())["datasets"]
    undistort = {"mode": "auto", "apply": apply, **({"kernel": kernel} if kernel else {})}
    inputs = [{"drive": "r1d1", "undistort": undistort}, {"drive": "r1d2", "undistort": None}]
    manifests = {n: (build / n / "manifest.json").read_bytes() for n in names}
    write_build_json(build, CONFIG, inputs, names, versions_={**VERSIONS, "opencv": opencv}, manifests=manifests)
    r = verify(build)
    assert r.ok, messages(r)
    lens = [w for w in r.warnings if "undistorted with OpenCV" in w]
    if warned:
        assert len(lens) == 1 and "1 drive(s)" in lens[0] and "4.10.0" in lens[0] and "5.1.0" in lens[0], lens
    else:
        assert not lens


def test_verify_takes_a_manifest_or_build_json_path_and_says_what_to_pass_for_another_file(clean, capsys):
    from lcprep.cli import main

    for path in (clean / "roi-x3" / "tte-20" / "manifest.json", clean / "build.json"):
        if not path.exists():
            continue
        res = CliRunner().invoke(cli, ["verify", str(path), "--no-progress"])
        assert res.exit_code == 0 and "5 sample(s) checked: OK" in res.output, res.output
    shard = next((clean / "roi-x3" / "tte-20").glob("*.tar"))
    with pytest.raises(SystemExit) as exc:
        main(["verify", str(shard), "--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "pass the dataset folder" in err and len(err.strip().splitlines()) == 1


def _interrupted_build(mini_root: Path, out: Path, monkeypatch) -> None:
    """A real build of two datasets that stops after the first is packed (an interrupt in the
    packer, where a kill would stop it too: one manifest, no build.json, .work/ left)."""
    import lcprep.build.finish as b
    from lcprep.cli import main

    args = ["build", str(mini_root), "--out", str(out), "--roi", "x1,x3", "--tte", "10", "--horizon", "10",
            "--nlc-stride", "10", "--size", "32", "--workers", "1", "-q"]
    pack, calls = b.pack, []

    def interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # what Ctrl-C does there
        return pack(*a, **k)

    monkeypatch.setattr(b, "pack", interrupted)
    with pytest.raises(SystemExit):
        main(args)
    monkeypatch.setattr(b, "pack", pack)
    assert len(list(out.glob("roi-x*/tte-*/manifest.json"))) == 1 and not (out / "build.json").exists()


def test_an_interrupted_build_root_is_incomplete_with_the_resume_that_completes_it(mini_root, tmp_path, monkeypatch,
                                                                                 capsys):
    from lcprep.cli import main

    out = tmp_path / "out"
    _interrupted_build(mini_root, out, monkeypatch)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["verify", "--no-progress", str(out)])
    err = capsys.readouterr().err
    assert exc.value.code == 1 and len(err.strip().splitlines()) == 1, err
    assert "incomplete build" in err and "no build.json" in err and ".work/ is still there" in err
    assert "1 of 2 dataset(s) without manifest.json: roi-x3/tte-10" in err
    resume = err.split("complete it with: ")[1].strip()
    assert resume == (f"lcprep build SRC... --out {out} --horizon 10 --nlc-stride 10 --roi x1,x3 --size 32 "
                      "--tte 10 --resume")
    # the line, with the drives given again, completes the build; then verify passes
    main(resume.split()[1:2] + [str(mini_root)] + resume.split()[3:] + ["-q", "--workers", "1"])
    assert verify(out).ok and (out / "build.json").exists()


def test_a_root_without_build_json_or_missing_a_listed_dataset_is_incomplete(build):
    d = build / "roi-x3/tte-20"
    assert verify(d).ok  # a dataset folder on its own verifies as before
    (build / BUILD_JSON).unlink()
    r = verify(build)
    assert not r.ok and r.incomplete == ["no build.json (written last, when every dataset is done)"]
    assert r.findings == [] and "--resume" in r.resume and r.summary().endswith("INCOMPLETE")
    assert verify(d).ok


def test_an_interrupted_root_at_a_url_is_incomplete_too(build, s3_bucket):  # noqa: F811
    """The remote path copies the root before checking it: a root uploaded before its build
    finished (no build.json, a .work/ left) must not come back from the copy looking whole."""
    import s3fs

    (build / BUILD_JSON).unlink()
    (build / ".work").mkdir()
    (build / ".work" / "units.json").write_text("{}")
    url = f"{s3_bucket}/roots/interrupted"
    s3fs.S3FileSystem(anon=False).put(str(build), url, recursive=True)
    r = verify(url)
    assert not r.ok and r.root == url
    assert r.incomplete[:2] == ["no build.json (written last, when every dataset is done)",
                                ".work/ is still there (removed only once the build finished)"], r.incomplete
    assert r.summary().endswith("INCOMPLETE") and f"--out {url} --resume" in r.resume
