"""`lctrain predict` on a checkpoint trained on `--mark-target` / `--roi-anchor last` shards makes
the same inputs as the shards: the recipe carries both options and the extractor honours them.
The flip keeps its meaning on marked clips (the box is mirrored with the scene, LLC <-> RLC)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.torch, pytest.mark.slow]
torch = pytest.importorskip("torch")

from lcprep.cli import main as lcprep_main  # noqa: E402
from lcprep.format import decode_sample, safe_tarfile_to_samples  # noqa: E402
from lcprep.pipeline.mark import MARK_RGB, mark_thickness, outline_mask  # noqa: E402
from lcprep.prevention import find_drives, open_drive  # noqa: E402
from lcprep.synth import generate  # noqa: E402
from lctrain.data.manifest import load_manifest  # noqa: E402

OPTIONS = {"mark": ["--mark-target"], "last": ["--roi-anchor", "last"],
           "both": ["--mark-target", "--roi-anchor", "last"]}


def _key_parts(key: str) -> tuple[str, int, int]:
    drive, track, _, last = key.split("-")
    return drive, int(track[1:]), int(last[1:])


@pytest.fixture(scope="module")
def src(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("predopt") / "drives"
    generate(root, drives=1, frames=48, seed=7)
    return root


def _build(src: Path, out: Path, extra: list[str]) -> Path:
    try:
        lcprep_main(["build", str(src), "--out", str(out), "--roi", "x2", "--tte", "0", "--horizon", "8",
                     "--nlc-stride", "6", "--workers", "1", "-q", *extra])
    except SystemExit as exc:
        assert not exc.code, f"lcprep build exited {exc.code}"
    return out / "roi-x2" / "tte-0"


def _stored(ds: Path) -> dict:
    out = {}
    for s in load_manifest(ds).shards:
        for raw in safe_tarfile_to_samples([{"url": s.url}]):
            sample = decode_sample(raw)
            out[_key_parts(sample.key)] = sample
    return out


@pytest.mark.parametrize("option", sorted(OPTIONS))
def test_predict_inputs_equal_the_shards_samples(src, tmp_path, option) -> None:
    from lctrain.data.recipe import recipe_from_manifest
    from lctrain.data.transforms import ModelInputs
    from lctrain.fit.config import FitConfig
    from lctrain.predict.sweep import sweep_inputs

    ds = _build(src, tmp_path / "shards", OPTIONS[option])
    body = (ds / "manifest.json").read_bytes()
    recipe = recipe_from_manifest(json.loads(body), hashlib.sha256(body).hexdigest(), "manifest")
    assert recipe.build.mark_target == (option != "last")
    assert recipe.build.roi_anchor == ("vehicle" if option == "mark" else "last")
    described = recipe.describe()
    assert described.get("mark_target", False) == recipe.build.mark_target
    assert described.get("roi_anchor", "vehicle") == recipe.build.roi_anchor
    stored = _stored(ds)
    assert stored
    # A model horizon shorter than the stored one: predict's windows are the suffix it reads, and
    # a last-anchored ROI is the same for the suffix (it hangs on the last frame).
    spec = FitConfig(horizon=6, flow_fields=4).input_spec(train=False)
    drive = open_drive(find_drives(src)[0])
    sweep, items = sweep_inputs(recipe, spec, drive)
    rng = np.random.default_rng(0)
    matched = 0
    for ex, item in items:
        sample = stored.get((drive.name, ex.window.track_id, ex.window.last))
        if sample is None:
            continue
        assert [list(r.box) for r in ex.rois] == sample.meta["roi_boxes"][-6:]
        want = ModelInputs(spec)(sample, rng)
        for k in ("spatial", "temporal"):
            assert torch.equal(item[k], want[k]), (k, sample.key)
        matched += 1
    assert matched == len(stored)
    assert sweep.failed == 0


def test_flip_mirrors_the_mark_and_swaps_the_classes(src, tmp_path) -> None:
    from lctrain.data.transforms import hflip

    samples = _stored(_build(src, tmp_path / "shards", ["--mark-target", "--rgb-codec", "png"]))
    swapped = {0: 0, 1: 2, 2: 1}
    for s in samples.values():
        rgb, flow, label = hflip(s.rgb, s.flow, s.label)
        assert label == swapped[s.label]
        np.testing.assert_array_equal(flow[..., 0], -s.flow[:, :, ::-1, 0])
        size = s.meta["size"]
        for j, (c0, r0, c1, r1) in enumerate(s.meta["mark"]["rects"]):
            mirrored = (size - 1 - c1, r0, size - 1 - c0, r1)
            line = outline_mask(mirrored, size, mark_thickness(size))
            assert line.any() and (rgb[j][line] == MARK_RGB).all()
