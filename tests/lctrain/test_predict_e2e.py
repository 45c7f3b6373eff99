"""`lctrain predict` end to end on the session's synthetic build: online inputs and probabilities
equal those of `lctrain eval` on every built sample, MCAP read back, anticipation on top."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.torch, pytest.mark.slow]
torch = pytest.importorskip("torch")
pq = pytest.importorskip("pyarrow.parquet")

from lcprep.format import decode_sample, safe_tarfile_to_samples  # noqa: E402
from lcprep.prevention import find_drives, open_drive  # noqa: E402
from lctrain.cli import main  # noqa: E402
from lctrain.data.manifest import load_manifest  # noqa: E402

HORIZON = 12  # shorter than the build's 16: predict's windows are the suffix the model reads


def _cli(argv: list[str]) -> None:
    try:
        main(argv)
    except SystemExit as exc:
        if exc.code:
            raise AssertionError(f"lctrain {' '.join(argv)} exited {exc.code}") from None


@pytest.fixture(scope="module")
def trained(built_dataset, tmp_path_factory) -> Path:
    ds = built_dataset / "roi-x3" / "tte-20"
    out = tmp_path_factory.mktemp("predict") / "run"
    _cli(["fit", str(ds), "--model", "disjoint", "--horizon", str(HORIZON), "--epochs", "1", "--width", "0.125",
          "--batch-size", "4", "--workers", "1", "--quiet", "--out", str(out)])
    return out / "best.pt"


@pytest.fixture(scope="module")
def predicted(trained, synth_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("predict") / "pred"
    # Two drives over two worker processes; test_in_process_equals_workers reruns one in-process.
    _cli(["predict", str(trained), str(synth_root), "--out", str(out), "--workers", "2", "--batch-size", "16",
          "--eval", "--quiet"])
    return out


def _key_parts(key: str) -> tuple[str, int, int]:
    drive, track, _, last = key.split("-")
    return drive, int(track[1:]), int(last[1:])


def test_online_probabilities_equal_eval_on_every_sample(trained, predicted, built_dataset, tmp_path) -> None:
    ds = built_dataset / "roi-x3" / "tte-20"
    info = load_manifest(ds)
    t = pq.read_table(predicted / "predictions.parquet")
    assert t.column_names == ["drive", "track_id", "frame", "p_NLC", "p_LLC", "p_RLC"]
    d = t.to_pydict()
    online = {(a, b, c): (x, y, z) for a, b, c, x, y, z in
              zip(d["drive"], d["track_id"], d["frame"], d["p_NLC"], d["p_LLC"], d["p_RLC"], strict=True)}
    assert len(online) == t.num_rows
    keys = list(zip(d["drive"], d["track_id"], d["frame"], strict=True))
    assert keys == sorted(keys)
    seen = 0
    for split in ("train", "val"):
        if not info.has_split(split):
            continue
        _cli(["eval", str(trained), str(ds), "--split", split, "--out", str(tmp_path / split), "--quiet",
              "--workers", "1"])
        rows = list(csv.DictReader((tmp_path / split / "predictions.csv").open()))
        assert len(rows) == info.split_samples(split)
        for r in rows:
            p = online[_key_parts(r["key"])]  # every sample has its online prediction
            np.testing.assert_allclose([float(r["p_NLC"]), float(r["p_LLC"]), float(r["p_RLC"])], p, atol=1e-4)
            seen += 1
    assert seen == sum(info.split_samples(s) for s in ("train", "val"))
    rec = json.loads((predicted / "predict.json").read_text())
    assert rec["rows"] == t.num_rows and rec["inputs"]["roi_scale"] == 3 and rec["horizon"] == HORIZON
    for dr in rec["drives"]:
        # each crop and flow field once per track: no more than one per vehicle-frame (plus the
        # horizon's lead-in of each track), far fewer than windows x horizon
        assert dr["flows"] < dr["rows"] + dr["tracks"] * HORIZON
        assert dr["rows"] * (HORIZON - 1) > 5 * dr["flows"]


def test_inputs_equal_the_decoded_samples_of_every_input_kind(trained, synth_root, built_dataset) -> None:
    """Tensor for tensor: predict's inputs are the eval transform of the stored samples (a frame and
    a flow stack, clips of both, the last T frames, the box trajectory)."""
    from lctrain.data.recipe import recipe_from_checkpoint
    from lctrain.data.transforms import ModelInputs
    from lctrain.fit import checkpoint
    from lctrain.fit.config import FitConfig
    from lctrain.predict.inputs import InputMaker
    from lctrain.predict.sweep import sweep_inputs

    state = checkpoint.load(trained)
    recipe = recipe_from_checkpoint(state, "ckpt")
    base = FitConfig.from_dict(state["config"])
    specs = {"disjoint": base.input_spec(train=False),
             "multiplier": base.with_(model="multiplier", flow_fields=4, frames=5).input_spec(train=False),
             "fused": base.with_(model="fused", clip_frames=5).input_spec(train=False),
             "trajectory": base.with_(model="trajectory").input_spec(train=False)}
    ds = built_dataset / "roi-x3" / "tte-20"
    info = load_manifest(ds)
    stored = {}
    for s in info.shards:
        for raw in safe_tarfile_to_samples([{"url": s.url}]):
            sample = decode_sample(raw)
            if sample.key.startswith("r1d1-"):
                stored[_key_parts(sample.key)] = sample
    assert stored
    drive = open_drive(find_drives(synth_root / "RECORD1" / "DRIVE1")[0])
    sweep, items = sweep_inputs(recipe, specs["disjoint"], drive)
    makers = {name: InputMaker(recipe, specs[name]) for name in ("multiplier", "fused", "trajectory")}
    rng = np.random.default_rng(0)
    matched = 0
    for ex, item in items:
        sample = stored.get((drive.name, ex.window.track_id, ex.window.last))
        if sample is None:
            continue
        for name, got in (("disjoint", item), *((n, m(ex)) for n, m in makers.items())):
            want = ModelInputs(specs[name])(sample, rng)
            assert sorted(got) == sorted(want), name
            for k in ("spatial", "temporal", "trajectory"):
                if k in want:
                    assert torch.equal(got[k], want[k]), (name, k, sample.key)
        matched += 1
    assert matched == len(stored)
    assert sweep.failed == 0 and sweep.stats.flows <= sweep.stats.crops


def test_models_that_read_no_flow_are_swept_without_it(trained, synth_root, built_dataset) -> None:
    """A clip model (fused: framepool + the box MLP) and the MLP read no flow: predict computes no
    Farneback field for them, and their inputs are still the eval transform of the stored samples."""
    from lctrain.data.recipe import recipe_from_checkpoint
    from lctrain.data.transforms import ModelInputs
    from lctrain.fit import checkpoint
    from lctrain.fit.config import FitConfig
    from lctrain.predict.sweep import sweep_inputs

    state = checkpoint.load(trained)
    recipe = recipe_from_checkpoint(state, "ckpt")
    base = FitConfig.from_dict(state["config"])
    stored = {}
    for s in load_manifest(built_dataset / "roi-x3" / "tte-20").shards:
        for raw in safe_tarfile_to_samples([{"url": s.url}]):
            sample = decode_sample(raw)
            if sample.key.startswith("r1d1-"):
                stored[_key_parts(sample.key)] = sample
    drive = open_drive(find_drives(synth_root / "RECORD1" / "DRIVE1")[0])
    rng = np.random.default_rng(0)
    for spec in (base.with_(model="fused", clip_frames=5).input_spec(train=False),
                 base.with_(model="trajectory").input_spec(train=False)):
        sweep, items = sweep_inputs(recipe, spec, drive)
        matched = 0
        for ex, got in items:
            sample = stored.get((drive.name, ex.window.track_id, ex.window.last))
            if sample is not None:
                want = ModelInputs(spec)(sample, rng)
                assert sorted(got) == sorted(want) and "temporal" not in got, spec.model
                for k in ("spatial", "trajectory"):
                    if k in want:
                        assert torch.equal(got[k], want[k]), (spec.model, k, sample.key)
                matched += 1
        assert matched == len(stored) and sweep.failed == 0
        assert sweep.stats.flows == 0 and sweep.stats.crops > 0, spec.model


def test_mcap_holds_the_drive_and_its_predictions(predicted, synth_root) -> None:
    from lcprep.mcap.readback import read_mcap
    from lctrain.anticipation.score import read_predictions

    c = read_mcap(predicted / "r1d1.mcap")
    drive = open_drive(find_drives(synth_root / "RECORD1" / "DRIVE1")[0])
    assert c.counts["/camera/image"] == drive.n_frames
    assert c.counts["/camera/annotations"] == drive.n_frames  # export-mcap's own topics
    assert c.schemas["/predictions"] == ("lctrain.Predictions", "jsonschema")
    assert c.counts["/predictions"] == drive.n_frames  # one message per frame
    pred = read_predictions(predicted)
    mine = pred.drive == "r1d1"
    want = {(int(t), int(f)): p
            for t, f, p in zip(pred.track_id[mine], pred.frame[mine], pred.probs[mine], strict=True)}
    got = {}
    for m in c.topic("/predictions"):
        for v in m.value["vehicles"]:
            got[(int(v["track_id"]), m.value["frame"])] = v
            assert v["class_name"] == ("NLC", "LLC", "RLC")[int(np.argmax([v["p_NLC"], v["p_LLC"], v["p_RLC"]]))]
    assert set(got) == set(want)
    for k, v in got.items():
        np.testing.assert_allclose([v["p_NLC"], v["p_LLC"], v["p_RLC"]], want[k], atol=1e-6)
    images = c.by_time("/camera/image")
    anns = c.topic("/predictions/annotations")
    assert anns and all(a.log_time in images for a in anns)
    for a in anns:
        texts = {kv.value: t.text for t in a.value.texts for kv in t.metadata if kv.key == "track_id"}
        frame = next(m.value["frame"] for m in c.topic("/predictions") if m.log_time == a.log_time)
        for tid, text in texts.items():
            p = want[(int(tid), frame)]
            assert f"N{p[0]:.2f} L{p[1]:.2f} R{p[2]:.2f}" in text
    rep = json.loads((predicted / "anticipation" / "report.json").read_text())
    episodes_r1d1 = rep["summary"]["episodes"]  # both drives; the MCAP holds r1d1's only
    assert c.counts.get("/events/predicted", 0) <= 2 * episodes_r1d1
    assert any(name == "lctrain.predict" for name, _ in c.metadata)


def test_eval_flag_reports_anticipation(predicted, synth_root) -> None:
    rep = json.loads((predicted / "anticipation" / "report.json").read_text())
    events = 0
    for files in find_drives(synth_root):
        d = open_drive(files)
        events += len({(e.id_d, e.type, e.fe) for e in d.events if e.type in (3, 4)})
    assert rep["summary"]["events"] == events
    assert rep["summary"]["rows"] == pq.read_table(predicted / "predictions.parquet").num_rows
    for name in ("report.md", "recall_vs_anticipation.png", "false_alarms_vs_threshold.png"):
        assert (predicted / "anticipation" / name).stat().st_size > 0


def test_options_that_differ_from_the_training_data_are_refused(trained, synth_root, tmp_path, capsys) -> None:
    for opt in (["--roi", "x2"], ["--size", "96"], ["--jpeg-quality", "80"], ["--horizon", "10"]):
        with pytest.raises(SystemExit) as exc:
            main(["predict", str(trained), str(synth_root), "--out", str(tmp_path / "p"), *opt])
        assert exc.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and opt[0] in err and "roi-x3/tte-20" in err
    # the same values as the training data are accepted (checked up to the first drive)
    with pytest.raises(SystemExit) as exc:
        main(["predict", str(trained), str(tmp_path / "nowhere"), "--out", str(tmp_path / "p"), "--roi", "x3",
              "--size", "112", "--horizon", str(HORIZON)])
    assert "--roi" not in capsys.readouterr().err


def test_checkpoint_without_manifest_needs_the_dataset_manifest(trained, built_dataset, tmp_path, capsys) -> None:
    from lctrain.fit import checkpoint
    from lctrain.predict.sweep import load_model

    state = checkpoint.load(trained)
    del state["dataset_manifest"]
    old = tmp_path / "old.pt"
    checkpoint.save(old, {k: v for k, v in state.items() if k not in ("format", "format_version")})
    with pytest.raises(SystemExit) as exc:
        main(["predict", str(old), str(built_dataset), "--out", str(tmp_path / "p")])
    assert exc.value.code == 2 and "--manifest" in capsys.readouterr().err
    m = load_model(old, "cpu", str(built_dataset / "roi-x3" / "tte-20" / "manifest.json"))
    assert m.recipe.scale == 3 and m.recipe.build.size == 112


def test_in_process_equals_workers(trained, predicted, synth_root, tmp_path) -> None:
    from lctrain.anticipation.score import read_predictions
    from lctrain.predict.sweep import predict

    rep = predict(trained, [synth_root / "RECORD1" / "DRIVE1"], tmp_path / "one", batch_size=16, workers=1,
                  threads=1, mcap=False, progress=False)
    assert rep.rows > 0 and not (tmp_path / "one" / "r1d1.mcap").exists()
    one = read_predictions(tmp_path / "one")
    both = read_predictions(predicted)
    mine = both.drive == "r1d1"
    np.testing.assert_array_equal(one.track_id, both.track_id[mine])
    np.testing.assert_array_equal(one.frame, both.frame[mine])
    np.testing.assert_array_equal(one.probs, both.probs[mine])  # the same units and batches for any --workers


def test_predict_with_the_trajectory_baseline(built_dataset, synth_root, tmp_path) -> None:
    """The kinematic baseline reads the boxes alone: predict runs it over a whole drive."""
    ds = built_dataset / "roi-x3" / "tte-20"
    run = tmp_path / "traj"
    _cli(["fit", str(ds), "--model", "trajectory", "--horizon", str(HORIZON), "--epochs", "1", "--workers", "0",
          "--quiet", "--out", str(run)])
    _cli(["predict", str(run / "best.pt"), str(synth_root / "RECORD1" / "DRIVE1"), "--out", str(tmp_path / "p"),
          "--no-mcap", "--quiet"])
    t = pq.read_table(tmp_path / "p" / "predictions.parquet")
    probs = np.stack([t.column(c).to_numpy() for c in ("p_NLC", "p_LLC", "p_RLC")], axis=1)
    assert t.num_rows > 0 and np.allclose(probs.sum(axis=1), 1.0, atol=1e-5)


def test_rows_and_events_past_the_video_end_are_counted_and_named_once(trained, predicted, synth_root, tmp_path,
                                                                       capsys) -> None:
    import shutil

    from lctrain.predict.sweep import UNUSED_TEXT

    drive = tmp_path / "RECORD1" / "DRIVE1"
    shutil.copytree(synth_root / "RECORD1" / "DRIVE1", drive)
    n_frames = open_drive(find_drives(drive)[0]).n_frames
    det = next(drive.rglob("detections_tracked.txt"))
    lines = det.read_text().splitlines()
    last = [ln for ln in lines if ln.split()[0] == lines[-1].split()[0]]  # the rows of the last labelled frame
    past = [" ".join([str(n_frames + 3), *ln.split()[1:]]) for ln in last]
    det.write_text("\n".join(lines + past) + "\n")
    events = next(drive.rglob("lane_changes.txt"))
    vehicle = int(last[0].split()[1])
    events.write_text(events.read_text() + f"000099 {vehicle:06d} 000004 {n_frames + 1:06d} {n_frames + 2:06d} "
                                           f"{n_frames + 3:06d} 000001\n")
    capsys.readouterr()
    _cli(["predict", str(trained), str(drive), "--out", str(tmp_path / "pred"), "--no-mcap", "--quiet"])
    record = json.loads((tmp_path / "pred" / "predict.json").read_text())
    clean = next(d for d in json.loads((predicted / "predict.json").read_text())["drives"] if d["drive"] == "r1d1")
    got = record["drives"][0]["not_predicted"]
    assert got["detections_outside_video"] == clean["not_predicted"]["detections_outside_video"] + len(past)
    assert got["events_outside_video"] == clean["not_predicted"]["events_outside_video"] + 1
    d = open_drive(find_drives(drive)[0])
    short = sum(1 for t in d.tracks.values() if t.category in (3, 4, 6, 8) and t.last - t.first + 1 < HORIZON)
    assert got["tracks_shorter_than_horizon"] == short and record["not_predicted"] == got
    assert record["rows"] == clean["rows"]  # the same windows: nothing new to predict
    err = capsys.readouterr().err
    named = [ln for ln in err.splitlines() if "predict r1d1: not predicted:" in ln]
    assert len(named) == 1
    assert f"{got['detections_outside_video']} {UNUSED_TEXT['detections_outside_video']}" in named[0]
    assert f"{got['events_outside_video']} {UNUSED_TEXT['events_outside_video']}" in named[0], named
