"""Manifest, build.json and samples.jsonl helpers: canonical, atomic, self-consistent, schema-valid."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from lcprep.build import skipped_row
from lcprep.config import BuildConfig
from lcprep.errors import FormatError, IntegrityError, MissingInputError
from lcprep.format.manifest import Manifest, ShardEntry, SplitEntry, parse_manifest
from lcprep.format.names import brace_pattern, dataset_name, shard_name
from lcprep.format.records import build_manifest, file_fingerprint, input_record, written_row
from lcprep.format.schemas_io import MANIFEST_SCHEMA, SAMPLE_SCHEMA, schema_errors, validator
from lcprep.format.store import (
    find_datasets,
    load_manifest,
    read_build_json,
    read_samples_index,
    shard_urls,
    write_build_json,
    write_manifest,
    write_samples_index,
)
from lcprep.io.jsonio import atomic_write_json, json_bytes
from lcprep.pipeline.windows import Skipped
from lcprep.prevention.model import DriveFiles

H = hashlib.sha256(b"x").hexdigest()
VERSIONS = {"lcprep": "0.1.0", "python": "3.11", "numpy": "2", "opencv": "5", "webdataset": "1.0.2"}


def rows_and_shards():
    rows = [
        written_row("r1d1-v000002-en-f000100", "train", 0, "train-000000.tar"),
        written_row("r1d1-v000001-e000130-f000110", "train", 1, "train-000000.tar"),
        written_row("r1d1-v000009-e000300-f000280", "val", 2, "val-000000.tar"),
        skipped_row(Skipped("r1d1-v000004-en-f000040", "r1d1", 4, 0, 20, 40, "gap", "5 missing frames")),
        skipped_row(Skipped("r1d1-v000005-e000010-f000000", "r1d1", 5, 1, 10, 0, "before-video-start")),
    ]
    shards = [ShardEntry("val-000000.tar", "val", 1, 2048, H), ShardEntry("train-000000.tar", "train", 2, 4096, H)]
    return rows, shards


def test_canonical_json_and_atomic_write(tmp_path):
    obj = {"b": 1, "a": [1, 2], "c": {"z": None, "y": "é"}}
    data = json_bytes(obj)
    assert data.endswith(b"}\n") and data.index(b'"a"') < data.index(b'"b"') and b'\n  "a"' in data
    assert json_bytes(json.loads(data)) == data
    p = atomic_write_json(tmp_path / "x.json", obj)
    assert p.read_bytes() == data and sorted(f.name for f in tmp_path.iterdir()) == ["x.json"]
    with pytest.raises(ValueError):  # NaN is not JSON: the old file must survive untouched
        atomic_write_json(p, {"v": float("nan")})
    assert p.read_bytes() == data and sorted(f.name for f in tmp_path.iterdir()) == ["x.json"]
    # lctrain's report.json and predict.json: json's own escapes and NaN, as they were always written
    report = {"b": float("nan"), "a": ["é", 1]}
    assert json_bytes(report, indent=1, ensure_ascii=True, allow_nan=True) == (
        json.dumps(report, indent=1, sort_keys=True) + "\n").encode()


def test_manifest_is_schema_valid_deterministic_and_counts_from_rows(tmp_path):
    rows, shards = rows_and_shards()
    cfg = BuildConfig(scales=(1, 3), ttes=(10, 20))
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = write_manifest(tmp_path / "a", config=cfg, scale=3, tte=20, inputs=[], shards=shards, rows=rows,
                          versions_=VERSIONS)
    b = write_manifest(tmp_path / "b", config=cfg, scale=3, tte=20, inputs=[], shards=list(reversed(shards)),
                          rows=list(reversed(rows)), versions_=VERSIONS)
    assert a.read_bytes() == b.read_bytes()
    assert (tmp_path / "a/samples.jsonl").read_bytes() == (tmp_path / "b/samples.jsonl").read_bytes()
    typed = load_manifest(tmp_path / "a", schema=True)
    assert typed.data == a.read_bytes()
    m = typed.raw
    assert schema_errors(m, MANIFEST_SCHEMA) == []
    assert typed.dataset == "roi-x3/tte-20" and typed.roi_scale == 3 and typed.tte == 20
    assert typed.horizon == 40 and typed.size == 112 and typed.classes == ("NLC", "LLC", "RLC")
    assert typed.split_entries == {
        "train": SplitEntry(2, 1, {"NLC": 1, "LLC": 1, "RLC": 0}, "train-000000.tar"),
        "val": SplitEntry(1, 1, {"NLC": 0, "LLC": 0, "RLC": 1}, "val-000000.tar"),
    }
    assert typed.skipped == {"before-video-start": 1, "gap": 1} and typed.total_samples == 3
    assert [s.file for s in typed.shards] == ["train-000000.tar", "val-000000.tar"]
    assert m["config"]["scales"] == [1, 3] and typed.config_fingerprint == cfg.fingerprint()
    assert m["codecs"]["rgb"] == {"member": "rgb.jpg", "codec": "jpg", "layout": "filmstrip-vertical",
                                  "lossy": True, "quality": 90, "sampling": "4:4:4"}
    assert typed.flow_bound == 20.0 and m["flow"]["lossy"] is True
    index = (tmp_path / "a/samples.jsonl").read_bytes()
    assert m["samples_index"] == {"file": "samples.jsonl", "bytes": len(index),
                                  "sha256": hashlib.sha256(index).hexdigest()}
    keys = [json.loads(line)["key"] for line in index.splitlines()]
    assert keys == sorted(keys) and len(keys) == 5
    assert read_samples_index(tmp_path / "a")[0] == json.loads(index.splitlines()[0])
    text = a.read_text()
    assert not re.search(r"\d{4}-\d{2}-\d{2}[T ]\d{2}:", text) and str(tmp_path) not in text  # no timestamps


def test_typed_fields_name_the_manifest_when_missing_or_ill_typed(tmp_path):
    rows, shards = rows_and_shards()
    write_manifest(tmp_path, config=BuildConfig(), scale=3, tte=20, inputs=[], shards=shards, rows=rows,
                   versions_=VERSIONS)
    doc = json.loads((tmp_path / "manifest.json").read_bytes())
    doc["horizon"] = "40"
    del doc["splits"]["val"]["classes"]
    m = parse_manifest(json_bytes(doc), "ds/manifest.json")  # no schema check: the fields say it
    with pytest.raises(FormatError,
                       match=r"^ds/manifest.json: expected \"horizon\" as a non-negative integer, got \"'40'\"$"):
        _ = m.horizon
    with pytest.raises(FormatError, match='"classes" as an object of counts'):
        _ = m.split_entries
    assert m.size == 112 and m.skipped == {"before-video-start": 1, "gap": 1}


def test_manifest_refuses_to_disagree_with_itself(tmp_path):
    rows, shards = rows_and_shards()
    short = [ShardEntry("train-000000.tar", "train", 1, 4096, H), shards[0]]
    with pytest.raises(IntegrityError, match="train shards hold 1 samples"):
        build_manifest(config=BuildConfig(), scale=3, tte=20, inputs=[], shards=short, rows=rows,
                          samples_index={}, versions_=VERSIONS)
    with pytest.raises(IntegrityError, match="appears twice"):
        write_samples_index(tmp_path, rows + rows[:1])
    assert not (tmp_path / "samples.jsonl").exists()


def test_fingerprints_inputs_and_build_json(tmp_path):
    src = tmp_path / "src" / "RECORD1" / "DRIVE1"
    src.mkdir(parents=True)
    (src / "video_camera1.mp4").write_bytes(b"v" * 3_000_000)  # several read chunks
    (src / "lane_changes.txt").write_bytes(b"000001 ...\n")
    assert file_fingerprint(src / "video_camera1.mp4") == {
        "bytes": 3_000_000, "sha256": hashlib.sha256(b"v" * 3_000_000).hexdigest()}
    with pytest.raises(MissingInputError):
        file_fingerprint(src / "nope")
    files = DriveFiles("r1d1", 1, 1, src, "web", src / "video_camera1.mp4", "mp4", None, src / "lane_changes.txt")
    rec = input_record(files, root=tmp_path / "src")
    assert rec["drive"] == "r1d1" and set(rec["files"]) == {"video", "lane_changes"}
    assert rec["files"]["video"]["path"] == "RECORD1/DRIVE1/video_camera1.mp4"
    assert rec["files"]["lane_changes"]["bytes"] == 11
    assert input_record(files)["files"]["video"]["path"] == (src / "video_camera1.mp4").as_posix()
    cfg = BuildConfig(scales=(3, 1))
    (tmp_path / "out").mkdir()
    p = write_build_json(tmp_path / "out", cfg, [rec], ["roi-x3/tte-20", "roi-x1/tte-20"], versions_=VERSIONS)
    b = json.loads(p.read_text())
    assert b == read_build_json(tmp_path / "out")
    assert set(b) == {"format", "format_version", "config", "config_fingerprint", "versions", "inputs", "datasets",
                      "manifests"}
    assert b["manifests"] == {}  # no dataset manifest written yet: nothing to pin
    assert b["format"] == "lcprep-build" and b["datasets"] == ["roi-x1/tte-20", "roi-x3/tte-20"]
    assert str(tmp_path) not in p.read_text()
    assert find_datasets(tmp_path / "out") == ["roi-x1/tte-20", "roi-x3/tte-20"]


def test_versions_and_no_torch_or_webdataset_import():
    code = (
        "import sys\n"
        "import lcprep.format.records, lcprep.format.store, lcprep.datasets.verify, lcprep.pipeline.plan, "
        "lcprep.datasets.stats, lcprep.pipeline.split, lcprep.format.schemas_io\n"
        "v = lcprep.format.records.versions()\n"
        "assert set(v) == {'lcprep', 'python', 'numpy', 'opencv', 'zlib', 'webdataset'}, v\n"
        "bad = [m for m in ('torch', 'webdataset') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_read_errors_name_file_and_line(tmp_path):
    with pytest.raises(MissingInputError):
        load_manifest(tmp_path, schema=True)
    (tmp_path / "manifest.json").write_text('{\n  "format": "lcprep-dataset",\n  "x": ,\n}\n')
    with pytest.raises(FormatError) as exc:
        load_manifest(tmp_path, schema=True)
    assert exc.value.line == 3 and exc.value.path.endswith("manifest.json") and '"x": ,' in str(exc.value)
    (tmp_path / "manifest.json").write_text('{"format": "something-else"}')
    with pytest.raises(FormatError, match="lcprep-dataset"):
        load_manifest(tmp_path, schema=True)
    (tmp_path / "samples.jsonl").write_text('{"key": "a", "status": "written", "split": "train", "label": 0, "shard": '
                                            '"train-000000.tar"}\nnot json\n')
    with pytest.raises(FormatError) as exc:
        read_samples_index(tmp_path)
    assert exc.value.line == 2 and "not json" in str(exc.value)


def test_names_and_brace_patterns():
    assert dataset_name(3, 20) == "roi-x3/tte-20"
    assert shard_name("val", 12) == "val-000012.tar"
    with pytest.raises(ValueError):
        shard_name("test", 0)
    names = [shard_name("train", i) for i in range(8)]
    assert brace_pattern(names) == "train-{000000..000007}.tar"
    assert brace_pattern(names[:1]) == "train-000000.tar"
    assert brace_pattern(names[:2] + names[3:]) is None
    assert brace_pattern(["train-000000.tar", "val-000001.tar"]) is None
    shards = (ShardEntry("train-000000.tar", "train", 1, 1, H), ShardEntry("val-000000.tar", "val", 1, 1, H))
    assert (shard_urls("s3://bucket/ds/", Manifest({}, b"", "manifest.json", shards), "val")
            == ["s3://bucket/ds/val-000000.tar"])


def test_schemas_are_valid_2020_12_and_strict():
    for name in (MANIFEST_SCHEMA, SAMPLE_SCHEMA):
        v = validator(name)
        assert v.schema["$schema"].endswith("2020-12/schema")
    assert schema_errors({}, SAMPLE_SCHEMA)  # everything required
    schema = json.loads((Path(__file__).parents[2] / "schemas/sample.schema.json").read_text())
    assert schema["additionalProperties"] is False
    # Every field required, except those of build options recorded only when used (then in every
    # sample of that build): --roi-anchor last, --mark-target.
    assert set(schema["properties"]) - set(schema["required"]) == {"roi_anchor", "mark"}
