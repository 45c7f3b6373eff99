"""A build of drives as real ones are (lens distortion, odd label rows, cloud index != frame):
undistortion decided per drive and recorded, odd rows named, and the raw and mp4 versions of one
scene cut into the same crops."""

from __future__ import annotations

import io
import json
import tarfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lcprep.build import build
from lcprep.cli import main
from lcprep.config import BuildConfig
from lcprep.synth import SynthConfig, generate

FRAMES = 40
CFG = BuildConfig(ttes=(0,), horizon=8, nlc_stride=8, rgb_codec="npy", flow_codec="npy", min_shards=1)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The same scene as a raw-only drive (toolkit layout) and as an mp4-only drive."""
    base = tmp_path_factory.mktemp("buildfid")
    cfg = SynthConfig(odd_rows=True)
    (d,) = generate(base / "raw", drives=1, frames=FRAMES, seed=4, raw=True, config=cfg)
    (d.path / "video_camera1.mp4").unlink()
    (m,) = generate(base / "mp4", drives=1, frames=FRAMES, seed=4, config=cfg)
    return base, d, m


def _samples(ds: Path) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for shard in sorted(ds.glob("*.tar")):
        with tarfile.open(shard) as tar:
            for info in tar:
                key, ext = info.name.split(".", 1)
                out.setdefault(key, {})[ext] = tar.extractfile(info).read()
    return out


def _rgb(members: dict) -> np.ndarray:
    return np.load(io.BytesIO(members["rgb.npy"]), allow_pickle=False)


def test_decision_and_counts_are_recorded_and_odd_rows_named(scene, capsys):
    base, d, _ = scene
    out = base / "out-raw-cli"
    main_args = ["build", str(base / "raw"), "--out", str(out), "--tte", "0", "--horizon", "8",
                 "--nlc-stride", "8", "--workers", "1", "-q"]
    try:
        main(main_args)
    except SystemExit as exc:
        assert not exc.code
    err = capsys.readouterr()
    assert "warning: r1d1: event-unknown-type" in err.err and "warning: r1d1: zero-ids" in err.err
    assert "undistort r1d1: frames undistorted" in err.out
    build_json = json.loads((out / "build.json").read_text())
    assert build_json["config"]["undistort"] == "auto"
    assert build_json["config"]["positives_with_other_events"] == "keep"
    (inp,) = build_json["inputs"]
    assert inp["undistort"]["apply"] and inp["undistort"]["decided"]
    assert inp["undistort"]["score_undistorted"] > inp["undistort"]["score_decoded"]
    assert inp["ids"] == {"negative_rows": 1, "zero_rows": 1} and inp["odd_event_rows"] == 2
    ds = out / "roi-x3" / "tte-0"
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["inputs"] == build_json["inputs"]
    assert manifest["codecs"]["rgb"]["sampling"] == "4:4:4"
    rows = [json.loads(line) for line in (ds / "samples.jsonl").read_text().splitlines()]
    odd = [r for r in rows if r.get("reason") == "odd-event-row"]
    assert len(odd) == 2 and all("lane_changes.txt line" in r["detail"] for r in odd)
    for members in _samples(ds).values():
        meta = json.loads(members["json"])
        assert meta["codecs"]["rgb"]["sampling"] == "4:4:4"
        n = meta["n_frames"]
        assert len(meta["other_events"]) == len(meta["other_event_types"]) == n
        if meta["label"] == 0:
            assert meta["other_events"] == [0] * n


def test_raw_and_mp4_of_one_scene_give_the_same_crops(scene):
    base, d, m = scene
    raw = _samples_of(base, "raw", CFG)
    mp4 = _samples_of(base, "mp4", CFG)
    off = _samples_of(base, "raw", replace(CFG, undistort="off"))
    assert sorted(raw) == sorted(mp4) == sorted(off) and raw
    cam = d.scenario.camera
    agree, disagree = [], []
    for key in raw:
        meta = json.loads(raw[key]["json"])
        a, b, c = (_rgb(s[key]).astype(np.int16) for s in (raw, mp4, off))
        for j, box in enumerate(meta["boxes"]):
            cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
            du, dv = cam.distort(cx, cy)
            if np.hypot(du - cx, dv - cy) >= 4.0:  # the lens moves this ROI
                agree.append(float(np.abs(a[j] - b[j]).mean()))
                disagree.append(float(np.abs(c[j] - b[j]).mean()))
    assert len(agree) >= 10
    # raw (undistorted by auto) matches the mp4 up to Bayer and mp4 noise; not undistorting does not
    assert np.median(agree) < 6.0 and np.median(disagree) > 1.3 * np.median(agree)


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def test_the_kernels_are_recorded_and_keep_the_crops_within_the_bar(scene):
    # The default kernel, linear, is cheaper than the toolkit's cubic: its crops must stay within
    # issue 22's bar of the cubic ones on lossless filmstrips (45 dB median, 40 dB worst).
    base, _, _ = scene
    linear = _samples_of(base, "raw", CFG)
    cubic = _samples_of(base, "raw", replace(CFG, undistort_interp="cubic"))
    assert CFG.undistort_interp == "linear"
    assert sorted(linear) == sorted(cubic) and cubic
    db = [_psnr(_rgb(linear[k]), _rgb(cubic[k])) for k in cubic]
    assert np.median(db) >= 45.0 and min(db) >= 40.0
    assert any(np.isfinite(v) for v in db)  # the kernel does change the pixels
    for k in cubic:  # only the pixels: labels and flow's geometry are the same windows
        assert json.loads(linear[k]["json"])["boxes"] == json.loads(cubic[k]["json"])["boxes"]
    from lcprep.format.manifest import parse_manifest

    for out, kernel in ((base / "out-raw-auto", "linear"), (base / "out-raw-auto-cubic", "cubic")):
        config = json.loads((out / "build.json").read_text())["config"]
        # The config names the kernel only when it is not the default; every undistorted drive does.
        assert config.get("undistort_interp", "linear") == kernel
        assert ("undistort_interp" in config) == (kernel != "linear")
        body = (out / "roi-x3" / "tte-0" / "manifest.json").read_bytes()
        raw = parse_manifest(body, schema=True).raw
        assert raw["config"].get("undistort_interp", "linear") == kernel
        lens = [i["undistort"] for i in raw["inputs"] if i["undistort"]["apply"]]
        assert lens and all(u["kernel"] == kernel for u in lens)


def test_a_lens_build_from_before_the_kernel_was_recorded_is_not_taken_for_this_one(scene, tmp_path):
    # A build made while cubic was the default records no kernel; its config's fingerprint is the
    # same as today's linear default. Its undistorted drives' records tell it apart, so the same
    # command over it is refused as a different build, not a no-op over cubic crops.
    import shutil

    from lcprep.errors import ConfigError

    base, _, _ = scene
    _samples_of(base, "raw", CFG)
    old = tmp_path / "old"
    shutil.copytree(base / "out-raw-auto", old)
    record = json.loads((old / "build.json").read_text())
    for i in record["inputs"]:
        i["undistort"].pop("kernel", None)
    (old / "build.json").write_text(json.dumps(record))
    with pytest.raises(ConfigError, match="inputs differ"):
        build([base / "raw"], old, CFG, workers=1)
    build([base / "raw"], base / "out-raw-auto", CFG, workers=1)  # today's build over itself: a no-op


def _samples_of(base: Path, which: str, cfg: BuildConfig) -> dict[str, dict]:
    interp = "" if cfg.undistort_interp == "linear" else f"-{cfg.undistort_interp}"
    out = base / f"out-{which}-{cfg.undistort}{interp}"
    if not out.exists():
        build([base / which], out, cfg, workers=1)
    return _samples(out / "roi-x3" / "tte-0")
