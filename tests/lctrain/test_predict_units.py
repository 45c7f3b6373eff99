"""predict's parts without a model: the planner's sweep, the JPEG neighbour round trip, the recipe."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lcprep.config import BuildConfig
from lcprep.errors import ConfigError, IntegrityError
from lcprep.format.sample import decode_rgb, encode_rgb
from lcprep.pipeline.plan import cut_window, sweep_drive
from tests.lcprep.test_plan import make_drive, make_track


def test_sweep_every_frame_with_a_full_horizon_gaps_and_categories() -> None:
    frames = [f for f in range(10, 60) if f not in (30, 31, 40, 41, 42, 43, 44)]  # a 2-gap and a 5-gap
    drive = make_drive([make_track(1, frames), make_track(2, range(0, 30), category=1)], n_frames=55)
    cfg = BuildConfig(max_gap=3)
    ws = sweep_drive(drive, cfg, horizon=8)
    lasts = [w.last for w in ws]
    # category 1 is not kept; windows need 8 frames, no run of more than 3 missing, inside the video
    assert {w.track_id for w in ws} == {1}
    want = [f for f in range(17, 55) if not (f >= 40 and f - 7 <= 44)]
    assert lasts == want
    for w in ws:
        np.testing.assert_array_equal(w.boxes, cut_window(drive.tracks[1], w.first, w.last, 3).boxes)
        assert (w.label, w.split, w.tte) == (0, "predict", 0)
    assert [w.last for w in sweep_drive(drive, cfg, 8, stride=5)] == [f for f in want if f % 5 == 0]
    with pytest.raises(ConfigError):
        sweep_drive(drive, cfg, 8, stride=0)


def _frames(n: int, size: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (n, size // 8, size // 8, 3), dtype=np.uint8)
    big = np.stack([cv2.resize(s, (size, size), interpolation=cv2.INTER_LINEAR) for s in small])
    return np.clip(big.astype(int) + rng.integers(-25, 25, big.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("sampling", ["420", "444"])
def test_a_strip_frame_decodes_as_its_neighbours_strip(sampling: str) -> None:
    n = 9
    rgb = _frames(n, 112)

    def enc(x):
        return encode_rgb(x, "jpg", 90, sampling)[1]

    strip = decode_rgb("jpg", enc(rgb), n)
    for i in range(1, n - 1):
        mid = decode_rgb("jpg", enc(rgb[i - 1 : i + 2]), 3)[1]
        np.testing.assert_array_equal(mid, strip[i])
    last = decode_rgb("jpg", enc(rgb[-2:]), 2)[1]
    np.testing.assert_array_equal(last, strip[-1])
    alone = np.abs(decode_rgb("jpg", enc(rgb[-1:]), 1)[0].astype(int) - strip[-1]).max()
    if sampling == "420":
        # why predict round-trips with neighbours: 4:2:0 chroma upsampling reads across frames
        assert alone > 10
    else:
        # 4:4:4 (the default) has no chroma upsampling: a frame alone decodes as in the strip
        assert alone == 0


@pytest.mark.parametrize("sampling", ["420", "444"])
@pytest.mark.parametrize("model", ["disjoint", "multiplier"])
def test_predict_frames_equal_the_stored_strip_decoded(sampling: str, model: str) -> None:
    """InputMaker's JPEG round trip with the dataset's own sampling: every frame the model reads
    equals that frame of the window's whole strip as a reader decodes it (4:4:4 frames are
    round-tripped alone, 4:2:0 ones with their neighbours)."""
    from types import SimpleNamespace

    from lcprep.pipeline.roi import Roi
    from lctrain.data import Recipe
    from lctrain.data.transforms import InputSpec
    from lctrain.predict import InputMaker
    from lctrain.predict.inputs import frames_read

    b = BuildConfig(scales=(3,), horizon=20, jpeg_sampling=sampling)
    maker = InputMaker(Recipe(b, 3, 20, "roi-x3/tte-20", ""), InputSpec(model, horizon=20))
    rgb = _frames(20, 112, seed=3)
    ex = SimpleNamespace(rgb=rgb, window=SimpleNamespace(first=100, track_id=7),
                         rois=[Roi(10 + i, 20, 300) for i in range(20)])
    got = maker.rgb(ex)
    strip = decode_rgb("jpg", encode_rgb(rgb, "jpg", b.jpeg_quality, sampling)[1], 20)
    for i in frames_read(maker.spec, 20):
        np.testing.assert_array_equal(got[i], strip[i])
    assert maker.alone == (sampling == "444")


def _manifest(**config) -> dict:
    cfg = BuildConfig(scales=(3,), ttes=(20,), horizon=16)
    d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.to_dict().items()}
    d.update(config)
    return {"dataset": "roi-x3/tte-20", "roi_scale": 3, "size": d["size"], "horizon": d["horizon"],
            "flow": {"bound": 20.0}, "config": d}


def test_recipe_from_a_manifest_and_hostile_ones() -> None:
    from lctrain.data.recipe import recipe_from_manifest, refuse_differences
    from lctrain.data.transforms import InputSpec
    from lctrain.predict.inputs import sweep_horizon

    r = recipe_from_manifest(_manifest(), "abc", "m.json")
    assert (r.scale, r.build.size, r.stored_horizon, r.jpeg, r.build.jpeg_quality) == (3, 112, 16, True, 90)
    spec = InputSpec("disjoint", horizon=12)
    assert sweep_horizon(r, spec) == 12
    # 120 px frames straddle 16-row MCUs: the whole stored window is round-tripped
    assert sweep_horizon(recipe_from_manifest(_manifest(size=120) | {"size": 120}, "", "m"), spec) == 16
    refuse_differences(r, 12, {"--roi": 3, "--size": 112, "--jpeg-quality": None})
    with pytest.raises(ConfigError, match="--roi x2: .* roi-x3/tte-20 .*--roi x3"):
        refuse_differences(r, 12, {"--roi": 2})
    with pytest.raises(ConfigError, match="--flow-bound 10.0"):
        refuse_differences(r, 12, {"--flow-bound": 10})
    for bad in ({"size": "112"}, {"scales": ["x"]}, {"rgb_codec": "gif"}, {"flow": {"algorithm": "farneback",
                "params": {"levels": "many"}, "bound": 20.0}}, {"unknown_option": 1}):
        with pytest.raises(IntegrityError, match="m.json"):
            recipe_from_manifest(_manifest(**bad), "", "m.json")
    doc = _manifest()
    doc["roi_scale"] = 2
    with pytest.raises(IntegrityError, match="roi_scale"):
        recipe_from_manifest(doc, "", "m.json")


def test_workers_forked_while_opencv_pool_is_stopped_can_set_their_threads():
    # predict forks its extractor workers after the parent has used cv2's thread pool; a child
    # forked with the pool running hangs for ever in cv2.setNumThreads (its inherited pool has no
    # threads). run_sweeps forks inside opencv_pool_stopped: the child must get through.
    import os
    import time

    import cv2

    from lctrain.predict.sweep import opencv_pool_stopped

    img = np.zeros((600, 960, 3), np.uint8)
    mx, my = np.meshgrid(np.arange(960, dtype=np.float32), np.arange(600, dtype=np.float32))
    threads = cv2.getNumThreads()
    cv2.setNumThreads(max(2, threads))
    try:
        for _ in range(3):
            cv2.remap(img, mx, my, cv2.INTER_CUBIC)  # the pool's threads now exist in this process
            with opencv_pool_stopped():
                pid = os.fork()
                if pid == 0:
                    cv2.setNumThreads(1)
                    cv2.remap(img, mx, my, cv2.INTER_CUBIC)
                    os._exit(0)
                deadline = time.monotonic() + 60
                while (done := os.waitpid(pid, os.WNOHANG))[0] == 0 and time.monotonic() < deadline:
                    time.sleep(0.05)
                if done[0] == 0:
                    os.kill(pid, 9)
                    os.waitpid(pid, 0)
                assert done[0] == pid and done[1] == 0, "a forked worker hung in cv2.setNumThreads"
    finally:
        cv2.setNumThreads(threads)


def test_workers_reuse_their_batch_buffers_only_once_the_model_has_read_them():
    # Worker batches are stacked into a few shared buffers per worker, reused once this process
    # gives them back: every batch must still arrive intact (no worker writes a buffer the model
    # has not read yet, even with a prefetch deep enough to lap its buffers), and the buffers are
    # reused (the same shared-memory files), not made anew.
    import os
    import time

    import torch
    from torch.utils.data import IterableDataset, get_worker_info

    from lctrain.data.stream import _Loader
    from lctrain.predict.sweep import SLOTS_PER_WORKER, BatchSlots

    workers, per_worker = 2, 5 * SLOTS_PER_WORKER
    slots = BatchSlots(workers)

    class Batches(IterableDataset):
        def __iter__(self):
            wid = get_worker_info().id
            for i in range(per_worker):
                v = float(100 * wid + i)
                slot = slots.take()
                rows = [torch.full((3, 8, 8), v)] * (1 + i % 4)  # short batches too
                yield {"slot": slot, "v": v, "spatial": slots.stack(slot, "spatial", rows, 4)}

    seen, buffers = [], set()
    for it in _Loader(Batches(), batch_size=None, num_workers=workers, multiprocessing_context="fork",
                      prefetch_factor=3 * SLOTS_PER_WORKER, in_order=False, timeout=60):
        time.sleep(0.005)  # the workers run ahead meanwhile
        assert bool((it["spatial"] == it["v"]).all()), "a buffer was written before the model read it"
        seen.append(it["v"])
        fd, _ = it["spatial"].untyped_storage()._share_fd_cpu_()
        st = os.fstat(fd)
        buffers.add((st.st_dev, st.st_ino))
        slots.release(it)
    assert sorted(seen) == sorted(float(100 * w + i) for w in range(workers) for i in range(per_worker))
    assert len(buffers) <= workers * SLOTS_PER_WORKER < len(seen)
