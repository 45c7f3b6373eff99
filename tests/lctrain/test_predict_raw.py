"""`lctrain predict` on a raw drive with lens distortion: its inputs are cut from undistorted
frames, as the build cut the training samples (the build's per-drive undistort rule)."""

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
from lcprep.prevention import find_drives, open_drive  # noqa: E402
from lcprep.synth import generate  # noqa: E402
from lctrain.data.manifest import load_manifest  # noqa: E402

FRAMES = 40


def _key_parts(key: str) -> tuple[str, int, int]:
    drive, track, _, last = key.split("-")
    return drive, int(track[1:]), int(last[1:])


@pytest.fixture(scope="module", params=["linear", "cubic"])
def raw_build(tmp_path_factory, request) -> tuple[Path, Path]:
    # cubic: --undistort-interp cubic, which predict must follow from the manifest too.
    base = tmp_path_factory.mktemp("predraw")
    (d,) = generate(base / "raw", drives=1, frames=FRAMES, seed=4, raw=True)
    (d.path / "video_camera1.mp4").unlink()  # the toolkit layout alone: frames come from the raw
    out = base / "shards"
    try:
        lcprep_main(["build", str(base / "raw"), "--out", str(out), "--roi", "x3", "--tte", "0", "--horizon", "8",
                     "--nlc-stride", "8", "--workers", "1", "-q", "--undistort-interp", request.param])
    except SystemExit as exc:
        assert not exc.code, f"lcprep build exited {exc.code}"
    return base / "raw", out / "roi-x3" / "tte-0"


def test_raw_drive_inputs_equal_the_undistorted_training_samples(raw_build) -> None:
    from lctrain.data.recipe import recipe_from_manifest
    from lctrain.data.transforms import ModelInputs
    from lctrain.fit.config import FitConfig
    from lctrain.predict.sweep import sweep_inputs

    src, ds = raw_build
    body = (ds / "manifest.json").read_bytes()
    doc = json.loads(body)
    assert doc["config"]["undistort"] == "auto"
    recipe = recipe_from_manifest(doc, hashlib.sha256(body).hexdigest(), "manifest")
    spec = FitConfig(horizon=8, flow_fields=4).input_spec(train=False)
    stored = {}
    for s in load_manifest(ds).shards:
        for raw in safe_tarfile_to_samples([{"url": s.url}]):
            sample = decode_sample(raw)
            stored[_key_parts(sample.key)] = sample
    assert stored
    drive = open_drive(find_drives(src)[0])
    assert drive.files.video_kind == "raw"
    sweep, items = sweep_inputs(recipe, spec, drive)
    rng = np.random.default_rng(0)
    matched = 0
    for ex, item in items:
        sample = stored.get((drive.name, ex.window.track_id, ex.window.last))
        if sample is None:
            continue
        want = ModelInputs(spec)(sample, rng)
        for k in ("spatial", "temporal"):
            assert torch.equal(item[k], want[k]), (k, sample.key)
        matched += 1
    assert matched == len(stored)
    assert sweep.failed == 0


def test_predict_takes_the_kernel_the_drives_were_undistorted_with(raw_build) -> None:
    import copy

    from lctrain.data.recipe import recipe_from_manifest

    _, ds = raw_build
    doc = json.loads((ds / "manifest.json").read_bytes())
    kernel = doc["config"].get("undistort_interp", "linear")  # recorded only when not the default
    lens = [i for i in doc["inputs"] if (i.get("undistort") or {}).get("apply")]
    assert lens and all(i["undistort"]["kernel"] == kernel for i in lens)
    assert recipe_from_manifest(doc, "0" * 64, "manifest").build.undistort_interp == kernel
    # A manifest written before the kernel was recorded (no kernel on its undistorted drives) was
    # remapped with the default of that time, cubic, unless its config names linear.
    legacy = copy.deepcopy(doc)
    legacy["config"].pop("undistort_interp", None)
    for i in legacy["inputs"]:
        (i.get("undistort") or {}).pop("kernel", None)
    assert recipe_from_manifest(legacy, "0" * 64, "manifest").build.undistort_interp == "cubic"
    legacy["config"]["undistort_interp"] = "linear"
    assert recipe_from_manifest(legacy, "0" * 64, "manifest").build.undistort_interp == "linear"
