"""`lcprep build --mark-target` and `--roi-anchor last` (Liang, Wang & Bhalerao's inputs): recorded
only when used, the mark drawn where the box is, one ROI per window around the last frame's box."""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from lcprep.build.local import build
from lcprep.config import BuildConfig
from lcprep.errors import ConfigError
from lcprep.format import decode_sample, safe_tarfile_to_samples
from lcprep.format.schemas_io import MANIFEST_SCHEMA, SAMPLE_SCHEMA, schema_errors
from lcprep.pipeline.mark import MARK_RGB, mark_thickness
from lcprep.pipeline.roi import square_roi

CFG = BuildConfig(scales=(1, 2), ttes=(0,), horizon=8, size=32, nlc_stride=10, min_shards=1, rgb_codec="png",
                  flow_codec="npy")
DATASETS = ("roi-x1/tte-0", "roi-x2/tte-0")


def _samples(out: Path, name: str) -> dict:
    manifest = json.loads((out / name / "manifest.json").read_text())
    found = {}
    for shard in manifest["shards"]:
        for raw in safe_tarfile_to_samples([{"url": str(out / name / shard["file"])}]):
            s = decode_sample(raw)
            found[s.key] = s
    assert len(found) == manifest["total_samples"] > 0
    return found


@pytest.fixture(scope="module")
def builds(mini_root, tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("inputs")
    outs = {}
    for name, kw in {"plain": {}, "mark": {"mark_target": True}, "last": {"roi_anchor": "last"},
                     "both": {"mark_target": True, "roi_anchor": "last"}}.items():
        outs[name] = base / name
        build([mini_root], outs[name], BuildConfig(**{**CFG.__dict__, **kw}), workers=1)
    return outs


def test_options_are_recorded_only_when_used(builds) -> None:
    assert "mark_target" not in CFG.to_dict() and "roi_anchor" not in CFG.to_dict()
    assert BuildConfig.from_dict(CFG.to_dict()) == CFG
    used = BuildConfig(mark_target=True, roi_anchor="last")
    assert used.to_dict()["mark_target"] is True and used.to_dict()["roi_anchor"] == "last"
    assert BuildConfig.from_dict(json.loads(json.dumps(used.to_dict()))) == used
    assert used.fingerprint() != BuildConfig().fingerprint()
    for name, out in builds.items():
        record = json.loads((out / "build.json").read_text())["config"]
        want = {"mark_target": True} if name in ("mark", "both") else {}
        want |= {"roi_anchor": "last"} if name in ("last", "both") else {}
        assert {k: record[k] for k in ("mark_target", "roi_anchor") if k in record} == want
        for ds in DATASETS:
            manifest = json.loads((out / ds / "manifest.json").read_text())
            assert schema_errors(manifest, MANIFEST_SCHEMA) == []
            assert {k: manifest["config"][k] for k in ("mark_target", "roi_anchor") if k in manifest["config"]} == want
            for s in _samples(out, ds).values():
                assert schema_errors(s.meta, SAMPLE_SCHEMA) == []
                assert ("mark" in s.meta) == ("mark_target" in want)
                assert s.meta.get("roi_anchor") == want.get("roi_anchor")


def _rect(box, roi_box, size: int) -> tuple[int, int, int, int]:
    """The documented rectangle, in exact rational arithmetic (docs/dataset-format.md)."""
    x0, y0, x1, y1 = (Fraction(v) for v in box)
    rx, ry, side = roi_box[0], roi_box[1], roi_box[2] - roi_box[0] + 1
    f = Fraction(size, side)

    def rnd(v: Fraction) -> int:
        return int((v + Fraction(1, 2)) // 1)

    c0, r0 = rnd((x0 - rx) * f), rnd((y0 - ry) * f)
    return c0, r0, max(c0, rnd((x1 + 1 - rx) * f) - 1), max(r0, rnd((y1 + 1 - ry) * f) - 1)


def _outline(rect, size: int, t: int) -> np.ndarray:
    c0, r0, c1, r1 = rect
    rr, cc = np.mgrid[0:size, 0:size]
    inside = (rr >= r0) & (rr <= r1) & (cc >= c0) & (cc <= c1)
    core = (rr >= r0 + t) & (rr <= r1 - t) & (cc >= c0 + t) & (cc <= c1 - t)
    return inside & ~core


@pytest.mark.parametrize("marked,plain", [("mark", "plain"), ("both", "last")])
def test_the_mark_is_drawn_where_the_box_is_and_nowhere_else(builds, marked, plain) -> None:
    t = mark_thickness(CFG.size)
    assert t == 1 and mark_thickness(112) == 2
    drawn = 0
    for ds in DATASETS:
        got, ref = _samples(builds[marked], ds), _samples(builds[plain], ds)
        assert got.keys() == ref.keys()
        for key, s in got.items():
            r = ref[key]
            assert s.meta["roi_boxes"] == r.meta["roi_boxes"] and s.meta["mark"]["rgb"] == list(MARK_RGB)
            np.testing.assert_array_equal(s.flow, r.flow)  # flow comes from the unmarked crops
            for j in range(s.meta["n_frames"]):
                rect = _rect(s.meta["boxes"][j], s.meta["roi_boxes"][j], CFG.size)
                assert list(rect) == s.meta["mark"]["rects"][j]
                line = _outline(rect, CFG.size, t)
                assert (s.rgb[j][line] == MARK_RGB).all()
                np.testing.assert_array_equal(s.rgb[j][~line], r.rgb[j][~line])  # the rest untouched
                drawn += int(line.sum())
    assert drawn > 0


def test_roi_anchor_last_cuts_every_frame_with_the_last_frames_roi(builds) -> None:
    moved = 0
    for ds, scale in zip(DATASETS, (1, 2), strict=True):
        last, vehicle = _samples(builds["last"], ds), _samples(builds["plain"], ds)
        assert last.keys() == vehicle.keys()
        for key, s in last.items():
            want = list(square_roi(tuple(s.meta["boxes"][-1]), scale).box)
            assert s.meta["roi_boxes"] == [want] * s.meta["n_frames"]
            assert vehicle[key].meta["roi_boxes"][-1] == want  # the same square, at the same scale k
            np.testing.assert_array_equal(s.rgb[-1], vehicle[key].rgb[-1])
            moved += vehicle[key].meta["roi_boxes"][0] != want
    assert moved > 0  # the mini drive's vehicles move: earlier frames were cut elsewhere


def test_bad_values_are_refused_in_one_line() -> None:
    with pytest.raises(ConfigError, match="--roi-anchor must be one of vehicle, last"):
        BuildConfig(roi_anchor="first").validate()


def test_help_documents_both_options_with_an_example() -> None:
    from lcprep.cli.build import command

    res = CliRunner().invoke(command, ["--help"], terminal_width=100)
    assert res.exit_code == 0
    text = " ".join(res.output.split())
    assert "--mark-target" in text and "--roi-anchor [vehicle|last]" in text
    assert "--mark-target --roi-anchor last" in text  # the example line
