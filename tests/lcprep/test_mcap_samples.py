"""Sample export to MCAP from a hand-made dataset folder (real shards, manifest, samples.jsonl)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lcprep.config import BuildConfig, FlowConfig
from lcprep.errors import ConfigError, IntegrityError, MissingInputError
from lcprep.format.manifest import ShardEntry
from lcprep.format.sample import NO_EVENT, decode_sample, encode_sample, quantise_flow
from lcprep.format.store import write_manifest
from lcprep.mcap.dataset import open_dataset, select
from lcprep.mcap.flowviz import flow_to_rgb
from lcprep.mcap.readback import read_mcap
from lcprep.mcap.samples import export_samples
from lcprep.pipeline.pack import write_tar
from lcprep.pipeline.roi import square_roi

N, S, BOUND = 6, 32, 20.0
BOX = (100.0, 50.0, 119.0, 69.0)  # 20 x 20 vehicle; its x3 ROI is the 60 px square at (80, 30)
RED, GREY = (220, 30, 30), (90, 90, 90)


def sample_arrays(speed: float) -> tuple[np.ndarray, np.ndarray]:
    rgb = np.zeros((N, S, S, 3), np.uint8)
    rgb[:] = GREY
    rgb[:, 11:21, 11:21] = RED  # the vehicle sits in the middle third of the crop
    flow = np.zeros((N - 1, S, S, 2), np.float32)
    for j in range(N - 1):
        flow[j, ..., 0] = speed * (j + 1) / (N - 1)  # speeds up along the window
    return rgb, flow


def meta_for(key: str, label: int, split: str, event: dict | None) -> dict:
    roi = square_roi(BOX, 3)
    last = 30
    return {
        "key": key, "lcprep_version": "test", "track_id": 7, "category": 3, "label": label,
        "class_name": ["NLC", "LLC", "RLC"][label], "tte": 20, "horizon": N,
        "source": {"drive": "r1d1", "record": 1, "drive_index": 1, "video": "video_camera1.mp4"},
        "first_frame": last - N + 1, "last_frame": last,
        "frames_to_event": -1 if event is None else event["fe"] - last, "event": event or NO_EVENT,
        "split": split, "roi_scale": 3, "size": S, "boxes": [list(BOX)] * N,
        "roi_boxes": [list(roi.box)] * N, "padding_fraction": [0.0] * N,
        "interpolated": [f == 27 for f in range(last - N + 1, last + 1)], "n_frames": N,
        "flow": {"algorithm": "farneback", "params": {}, "bound": BOUND, "clipped_fraction": 0.0},
        "codecs": {"rgb": {"member": "rgb.jpg", "codec": "jpg", "layout": "jpg", "lossy": True},
                   "flow": {"member": "flow.npy", "codec": "npy", "layout": "npy", "lossy": False}},
        "jitter": 0, "other_events": [0] * N, "other_event_types": [0] * N,
    }


EVENT = {"type": 3, "type_name": "left-lc", "f0": 40, "fe": 50, "ff": 60, "blinker": 1, "id_l": -1}
SPECS = [  # key, label, split, event, speed
    ("r1d1-v000007-e000050-f000030", 1, "train", EVENT, 4.0),
    ("r1d1-v000007-en-f000030", 0, "train", None, 2.0),
    ("r1d1-v000009-e000050-f000030", 2, "val", dict(EVENT, type=4, type_name="right-lc"), 8.0),
]
SKIPPED = "r1d1-v000011-en-f000030"


def make_dataset(folder: Path, name: str = "roi-x3/tte-20") -> Path:
    root = folder / name
    root.mkdir(parents=True)
    shards: dict[str, list] = {"train-000000.tar": [], "val-000000.tar": []}
    rows = []
    for key, label, split, event, speed in SPECS:
        rgb, flow = sample_arrays(speed)
        enc = encode_sample(key, rgb, quantise_flow(flow, BOUND), label, meta_for(key, label, split, event))
        shard = f"{split}-000000.tar"
        shards[shard].append((key, [(k, v) for k, v in enc.items() if k != "__key__"]))
        rows.append({"key": key, "status": "written", "split": split, "label": label, "shard": shard})
    rows.append({"key": SKIPPED, "status": "skipped", "reason": "gap>3", "detail": "frames 20-25",
                 "label": 0})
    for shard, samples in shards.items():
        buf = io.BytesIO()
        write_tar(buf, samples)
        (root / shard).write_bytes(buf.getvalue())
    rows.sort(key=lambda r: r["key"])
    # A real manifest (schema-valid: readers check it before use), written as the build does.
    scale, tte = (int(x) for x in name.replace("roi-x", "").replace("tte-", "").split("/"))
    config = BuildConfig(scales=(scale,), ttes=(tte,), size=S, horizon=N, flow=FlowConfig(bound=BOUND))
    infos = [ShardEntry.of_file(root / sh, sh.split("-")[0], len(samples)) for sh, samples in shards.items()]
    write_manifest(root, config=config, scale=scale, tte=tte, inputs=[], shards=infos, rows=rows,
                      versions_={"lcprep": "test", "python": "3", "numpy": "2", "opencv": "4", "webdataset": "0"})
    return root


def _vouch(root: Path) -> None:
    """Rewrite the manifest's size and sha256 of every shard: a manifest that vouches for the
    shards as they are now (what an attacker who re-signs a dataset can do)."""
    import hashlib

    m = json.loads((root / "manifest.json").read_text())
    for sh in m["shards"]:
        data = (root / sh["file"]).read_bytes()
        sh["bytes"], sh["sha256"] = len(data), hashlib.sha256(data).hexdigest()
    (root / "manifest.json").write_text(json.dumps(m))


def decode_png(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]


def ns(ts) -> int:
    return ts.seconds * 1_000_000_000 + ts.nanos


@pytest.fixture
def dataset(tmp_path: Path):
    return open_dataset(make_dataset(tmp_path / "build"))


def test_every_sample_on_its_own_stretch(dataset, tmp_path: Path) -> None:
    out = tmp_path / "samples.mcap"
    res = export_samples(dataset, select(dataset), out)
    c = read_mcap(out)
    assert c.compression == {"zstd"}
    assert c.counts == {"/events": 3, "/sample/rgb": 3 * N, "/sample/annotations": 3 * N,
                        "/sample/flow": 3 * (N - 1), "/sample/label": 3 * N}
    assert c.schemas["/sample/label"] == ("lcprep.SampleLabel", "jsonschema")
    assert c.schemas["/sample/flow"] == ("foxglove.CompressedImage", "protobuf")
    # Shard by shard (train first, keys in order), each sample on whole seconds, >= 1 s apart.
    assert res.keys == [SPECS[0][0], SPECS[1][0], SPECS[2][0]]
    assert res.starts == [0, 2_000_000_000, 4_000_000_000]
    labels = c.topic("/sample/label")
    for i, key in enumerate(res.keys):
        times = [m.log_time for m in labels if m.value["key"] == key]
        assert times == [res.starts[i] + j * 100_000_000 for j in range(N)]
        flow_times = [m.log_time for m in c.topic("/sample/flow") if res.starts[i] <= m.log_time
                      <= times[-1]]
        assert flow_times == times[1:]  # flow j-1 -> j shown at frame j
    rgb = c.by_time("/sample/rgb")
    for ann in c.topic("/sample/annotations"):
        assert ns(ann.value.timestamp) == ns(rgb[ann.log_time].value.timestamp) == ann.log_time
        assert all(ns(p.timestamp) == ann.log_time for p in ann.value.points)
    md = [m for name, m in c.metadata if name.startswith("lcprep.sample/")]
    assert [m["key"] for m in md] == res.keys
    names = [name for name, _ in c.metadata]
    assert len(names) == len(set(names))  # each sample's record named by its key: no duplicate names
    assert [n for n in names if n.startswith("lcprep.sample/")] == [f"lcprep.sample/{k}" for k in res.keys]
    assert c.data_crc != 0  # data-section CRC written (and checked by read_mcap)
    assert json.loads(md[1]["start_time"]) == {"sec": 2, "nsec": 0}
    ds_md = dict(c.metadata)["lcprep.dataset"]
    assert ds_md["dataset"] == "roi-x3/tte-20" and ds_md["flow_colour_scale_px"] == "8.0"


def test_data_section_crc_catches_a_change_outside_chunks(dataset, tmp_path: Path) -> None:
    out = tmp_path / "samples.mcap"
    export_samples(dataset, select(dataset, limit=2), out)
    data = bytearray(out.read_bytes())
    # Metadata records lie outside chunks: no chunk CRC covers them, the data-section CRC does.
    at = data.index(b"lcprep.sample/") + len("lcprep.sample/")
    data[at] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="data section CRC"):
        read_mcap(bad)


def test_label_messages(dataset, tmp_path: Path) -> None:
    out = tmp_path / "samples.mcap"
    export_samples(dataset, select(dataset), out)
    by_key: dict[str, list[dict]] = {}
    for m in read_mcap(out).topic("/sample/label"):
        by_key.setdefault(m.value["key"], []).append(m.value)
    llc = by_key[SPECS[0][0]]
    assert {(r["class_name"], r["label"], r["tte"], r["frames_to_event"]) for r in llc} == {
        ("LLC", 1, 20, 20)}
    assert [r["frame"] for r in llc] == list(range(25, 31))
    assert [r["frames_to_event_here"] for r in llc] == [25, 24, 23, 22, 21, 20]
    assert llc[-1]["time_to_event_s"] == pytest.approx(2.0)
    assert [r["interpolated"] for r in llc] == [False, False, True, False, False, False]
    nlc = by_key[SPECS[1][0]]
    assert all(r["class_name"] == "NLC" and "frames_to_event" not in r for r in nlc)
    assert by_key[SPECS[2][0]][0]["event_type"] == "right-lc"


def test_decoded_box_lands_on_the_vehicle_in_the_roi(dataset, tmp_path: Path) -> None:
    out = tmp_path / "samples.mcap"
    export_samples(dataset, select(dataset), out)
    c = read_mcap(out)
    rgb = c.by_time("/sample/rgb")
    for ann in c.topic("/sample/annotations"):
        img = decode_png(rgb[ann.log_time].value.data)
        assert img.shape == (S, S, 3)
        (box,) = ann.value.points
        xs, ys = [p.x for p in box.points], [p.y for p in box.points]
        assert (min(xs), max(xs)) == pytest.approx((20 * S / 60, 40 * S / 60))  # 10.67 .. 21.33
        x0, x1, y0, y1 = int(np.ceil(min(xs))), int(max(xs)), int(np.ceil(min(ys))), int(max(ys))
        # JPEG smears saturated red at 32 px, so look 1 px inside the box and 2 px outside.
        inside = img[y0 + 1:y1 - 1, x0 + 1:x1 - 1].reshape(-1, 3).mean(0)
        assert np.abs(inside - RED).max() < 30
        assert np.abs(img[y0:y1, x1 + 2].mean(0) - GREY).max() < 30
        assert np.abs(img[y0 - 3, x0:x1].mean(0) - GREY).max() < 30
        assert ann.value.texts[0].text.split()[0] in ("LLC", "NLC", "RLC")


def test_flow_images_share_one_fixed_scale(dataset, tmp_path: Path) -> None:
    out = tmp_path / "samples.mcap"
    res = export_samples(dataset, select(dataset), out, flow_scale=8.0)
    flows = read_mcap(out).topic("/sample/flow")
    # Decoded PNG == flowviz of the decoded sample's flow: lossless, nothing renormalised.
    from lcprep.mcap.dataset import iter_raw

    entries = select(dataset)
    raw = dict(iter_raw(dataset, entries))
    by_key = {e.key: decode_sample(r) for e, r in raw.items()}
    values = {}
    for i, key in enumerate(res.keys):
        mine = [m for m in flows if res.starts[i] <= m.log_time < res.starts[i] + N * 100_000_000]
        assert len(mine) == N - 1
        for j, m in enumerate(mine):
            img = decode_png(m.value.data)
            assert np.array_equal(img, flow_to_rgb(by_key[key].flow[j], 8.0))
            values[(key, j)] = int(img.max())
    # The NLC sample moves at half the LLC speed: half as bright, not renormalised to full.
    slow, fast = SPECS[1][0], SPECS[0][0]
    assert values[(slow, N - 2)] == pytest.approx(255 * 2 / 8, abs=3)
    assert values[(fast, N - 2)] == pytest.approx(255 * 4 / 8, abs=3)
    assert values[(slow, 0)] < values[(slow, N - 2)]


def test_selection(dataset) -> None:
    assert [e.key for e in select(dataset, keys=[SPECS[2][0]])] == [SPECS[2][0]]
    assert [e.label for e in select(dataset, class_name="llc")] == [1]
    assert [e.key for e in select(dataset, limit=2)] == sorted(k for k, *_ in SPECS)[:2]
    with pytest.raises(ConfigError, match=r"unknown sample key 'r1d1-v000007-en-f000031'.*3 samples"
                                          r".*same vehicle: r1d1-v000007"):
        select(dataset, keys=["r1d1-v000007-en-f000031"])
    with pytest.raises(ConfigError, match=r"skipped \(gap>3: frames 20-25\)"):
        select(dataset, keys=[SKIPPED])
    with pytest.raises(ConfigError, match="cannot be combined"):
        select(dataset, keys=[SPECS[0][0]], limit=1)
    with pytest.raises(ConfigError, match="unknown class 'XLC'"):
        select(dataset, class_name="XLC")


def test_dataset_resolution(tmp_path: Path) -> None:
    one = tmp_path / "one"
    make_dataset(one)
    (one / "build.json").write_text(json.dumps({"format": "lcprep-build", "format_version": 1,
                                                "datasets": ["roi-x3/tte-20"]}))
    assert open_dataset(one).root == one / "roi-x3" / "tte-20"
    two = tmp_path / "two"
    make_dataset(two)
    make_dataset(two, "roi-x2/tte-20")
    (two / "build.json").write_text(json.dumps({"format": "lcprep-build", "format_version": 1,
                                                "datasets": ["roi-x2/tte-20", "roi-x3/tte-20"]}))
    with pytest.raises(ConfigError, match=r"holds 2 datasets; name one: .*roi-x2/tte-20, .*roi-x3/tte-20"):
        open_dataset(two)
    with pytest.raises(MissingInputError, match="no such dataset"):
        open_dataset(tmp_path / "nope")


def test_deterministic_bytes(tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for folder, out in ((tmp_path / "x", a), (tmp_path / "y", b)):
        ds = open_dataset(make_dataset(folder))
        export_samples(ds, select(ds), out)
    assert a.read_bytes() == b.read_bytes()


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    from lcprep.cli import main

    try:
        main(args)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_export_and_preview(tmp_path: Path, capsys) -> None:
    root = make_dataset(tmp_path / "build")
    out = tmp_path / "llc.mcap"
    code, stdout, _ = run_cli(["export-mcap", str(root), "--out", str(out), "--class", "LLC",
                               "--quiet"], capsys)
    assert code == 0 and "1 samples of roi-x3/tte-20" in stdout
    assert read_mcap(out).counts["/sample/rgb"] == N
    png = tmp_path / "sheet.png"
    code, stdout, _ = run_cli(["preview", str(root), SPECS[0][0], "--out", str(png)], capsys)
    assert code == 0 and cv2.imread(str(png)) is not None


@pytest.mark.parametrize("args,message", [
    (["export-mcap", "{root}", "--out", "{out}", "--keys", "r1d1-v000001-en-f000001"],
     "unknown sample key 'r1d1-v000001-en-f000001'"),
    (["export-mcap", "{root}", "--out", "{out}", "--start", "3"], "--start apply to drives"),
    (["export-mcap", "{tmp}/missing", "--out", "{out}"], "not found"),
    (["preview", "{root}", "--out", "{out}"], "give the KEY"),
    (["preview", "{root}", SKIPPED, "--out", "{out}"], "was planned but skipped"),
])
def test_cli_errors_are_one_line(tmp_path: Path, capsys, args: list[str], message: str) -> None:
    root = make_dataset(tmp_path / "build")
    out = tmp_path / "x.out"
    fmt = [a.format(root=root, out=out, tmp=tmp_path) for a in args]
    code, _, err = run_cli(fmt, capsys)
    assert code == 2
    assert message in err and err.count("\n") == 1 and err.startswith("lcprep: error: ")
    assert not out.exists()


def _foxglove_parsable(schema: dict, where: str = "root") -> list[str]:
    """The rules of Foxglove's parseJsonSchema.ts: objects with properties, plain types only."""
    bad = []
    if schema.get("type") != "object" or not isinstance(schema.get("properties"), dict):
        bad.append(f"{where}: not an object with properties")
    for name, prop in schema.get("properties", {}).items():
        if "$ref" in prop or "oneOf" in prop or "anyOf" in prop:
            bad.append(f"{where}.{name}: $ref/oneOf/anyOf")
        kind = prop.get("type")
        if kind not in ("boolean", "string", "number", "integer", "object", "array"):
            bad.append(f"{where}.{name}: type {kind!r}")
        if kind == "object":
            bad += _foxglove_parsable(prop, f"{where}.{name}")
    return bad


def test_json_schemas_are_ones_foxglove_parses(dataset, tmp_path: Path) -> None:
    from lcprep.mcap.schemas import EVENT_SCHEMA, LABEL_SCHEMA

    for schema in (EVENT_SCHEMA, LABEL_SCHEMA):
        assert _foxglove_parsable(schema) == []
    # Every label message uses only declared fields, and no value is null.
    out = tmp_path / "samples.mcap"
    export_samples(dataset, select(dataset), out)
    for m in read_mcap(out).topic("/sample/label"):
        assert set(m.value) <= set(LABEL_SCHEMA["properties"])
        assert None not in m.value.values()


def test_broken_sample_names_its_shard_and_leaves_no_file(tmp_path: Path) -> None:
    from lcprep.errors import FormatError

    root = make_dataset(tmp_path / "build")
    key, label, split, event, speed = SPECS[2]  # the only sample of val-000000.tar
    rgb, flow = sample_arrays(speed)
    meta = meta_for(key, label, split, event)
    meta["boxes"] = meta["boxes"][:-1]  # one box short
    enc = encode_sample(key, rgb, quantise_flow(flow, BOUND), label, meta)
    buf = io.BytesIO()
    write_tar(buf, [(key, [(k, v) for k, v in enc.items() if k != "__key__"])])
    (root / "val-000000.tar").write_bytes(buf.getvalue())
    out = tmp_path / "out" / "samples.mcap"
    with pytest.raises(IntegrityError, match=r"val-000000\.tar: size or sha256 differs"):
        export_samples(open_dataset(root), select(open_dataset(root)), out)  # not vouched for: not read
    _vouch(root)
    ds = open_dataset(root)
    with pytest.raises(FormatError, match=r"val-000000\.tar: expected 6 boxes .* got '.*: 5 boxes'"):
        export_samples(ds, select(ds), out)
    assert not out.parent.exists() or list(out.parent.iterdir()) == []
    (root / "val-000000.tar").write_bytes(b"not a tar")
    _vouch(root)
    ds = open_dataset(root)
    with pytest.raises(IntegrityError, match=r"val-000000\.tar: (not a readable|malformed) tar"):
        export_samples(ds, select(ds, keys=[key]), out)
