"""lcprep build end to end on tiny hand-made drives: contract, determinism, resume, refusals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import lcprep.prevention as prevention
from lcprep.build import build
from lcprep.build.state import BuildState, claim
from lcprep.config import BuildConfig
from lcprep.errors import ConfigError, FormatError, MissingInputError
from lcprep.format.schemas_io import MANIFEST_SCHEMA, SAMPLE_SCHEMA, schema_errors
from lcprep.pipeline.pack import iter_tar

pytestmark = pytest.mark.slow

CFG = BuildConfig(scales=(1, 3), ttes=(0, 10), horizon=10, nlc_stride=10, size=48, min_shards=2)
ARGS = ["--roi", "x1,x3", "--tte", "0,10", "--horizon", "10", "--nlc-stride", "10", "--size", "48", "--min-shards", "2"]


def tree(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def cli(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lcprep", *argv], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def reference(mini_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "out"
    build([mini_root], out, CFG, workers=1)
    return out


def test_outputs_follow_the_dataset_contract(reference, mini_root):
    record = json.loads((reference / "build.json").read_text())
    assert record["format"] == "lcprep-build" and record["config"]["scales"] == [1, 3]
    assert record["datasets"] == ["roi-x1/tte-0", "roi-x1/tte-10", "roi-x3/tte-0", "roi-x3/tte-10"]
    assert [i["drive"] for i in record["inputs"]] == ["r1d1", "r1d2"]
    assert not any(str(mini_root) in json.dumps(i) for i in record["inputs"])  # relative paths only
    assert not (reference / ".work").exists()
    for name in record["datasets"]:
        folder = reference / name
        manifest = json.loads((folder / "manifest.json").read_text())
        assert schema_errors(manifest, MANIFEST_SCHEMA) == []
        assert manifest["codecs"]["rgb"]["lossy"] is True and manifest["codecs"]["flow"]["lossy"] is False
        assert manifest["flow"]["algorithm"] == "farneback" and manifest["flow"]["params"]["winsize"] == 15
        rows = [json.loads(line) for line in (folder / "samples.jsonl").read_text().splitlines()]
        assert [r["key"] for r in rows] == sorted(r["key"] for r in rows)
        written = {r["key"]: r for r in rows if r["status"] == "written"}
        assert len(written) == manifest["total_samples"] > 0
        seen = 0
        for shard in manifest["shards"]:
            members = list(iter_tar(folder / shard["file"]))
            keys = {n.split(".", 1)[0] for n, _ in members}
            assert len(keys) == shard["samples"]
            for name_, data in members:
                if name_.endswith(".json"):
                    meta = json.loads(data)
                    assert schema_errors(meta, SAMPLE_SCHEMA) == []
                    assert meta["roi_scale"] == manifest["roi_scale"] and meta["tte"] == manifest["tte"]
                    assert written[meta["key"]]["shard"] == shard["file"]
                    assert len(meta["roi_boxes"]) == meta["n_frames"] == 10
                    seen += 1
        assert seen == manifest["total_samples"]


def test_byte_identical_whatever_the_workers_and_chunking(reference, mini_root, tmp_path):
    out = tmp_path / "two"
    build([mini_root], out, CFG, workers=2, chunk_frames=25)
    assert tree(out) == tree(reference)


def test_all_scales_and_ttes_decode_each_drive_once(mini_root, tmp_path, monkeypatch):
    calls = []
    real = prevention.iter_frames

    def counting(drive, start=0, stop=None, **kw):
        calls.append((drive.name, start, stop))
        yield from real(drive, start, stop, **kw)

    monkeypatch.setattr(prevention, "iter_frames", counting)
    cfg = BuildConfig(scales=(1, 2, 3, 4), ttes=(0, 10, 20), horizon=10, nlc_stride=10, size=32)
    report = build([mini_root], tmp_path / "grid", cfg, workers=1)
    assert sorted(c[0] for c in calls) == ["r1d1", "r1d2"]
    assert report.frames_decoded <= 2 * 120
    assert len(report.datasets) == 12


def test_dry_run_prints_the_plan_and_writes_nothing(mini_root, tmp_path):
    out = tmp_path / "dry"
    r = cli("build", str(mini_root), "--out", str(out), *ARGS, "--dry-run")
    assert r.returncode == 0, r.stderr
    assert "plan:" in r.stdout and "roi-x3/tte-10" in r.stdout
    assert not out.exists()


def test_missing_input_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "o"
    r = cli("build", str(tmp_path / "nope"), "--out", str(out), "-q")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not found" in r.stderr
    assert not out.exists()


def test_malformed_labels_name_file_and_line_and_write_nothing(mini_root, tmp_path):
    import shutil

    src = tmp_path / "src"
    shutil.copytree(mini_root / "RECORD1" / "DRIVE1", src / "RECORD1" / "DRIVE1")
    lc = src / "RECORD1" / "DRIVE1" / "processed_data" / "detection_camera1" / "lane_changes.txt"
    lc.write_text(lc.read_text() + "-00001 000003 banana\n")
    out = tmp_path / "o"
    r = cli("build", str(src), "--out", str(out), "-q")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "lane_changes.txt:3" in r.stderr and "banana" in r.stderr
    assert not out.exists()
    with pytest.raises(FormatError):
        build([src], tmp_path / "o2", CFG)


def test_bad_options_are_one_line_errors(mini_root, tmp_path):
    for bad in (["--roi", "x5"], ["--roi", "big"], ["--flow-param", "winsiz=3"], ["--tte", "-1"]):
        r = cli("build", str(mini_root), "--out", str(tmp_path / "o"), *bad, "-q")
        assert r.returncode == 2 and r.stderr.count("\n") == 1, (bad, r.stderr)
    assert not (tmp_path / "o").exists()


def test_finished_out_with_other_config_needs_overwrite(reference, mini_root, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(reference, out)
    other = BuildConfig(**{**CFG.__dict__, "horizon": 12})
    with pytest.raises(ConfigError, match="horizon: 10 \\(in OUT\\) != 12"):
        build([mini_root], out, other, workers=1)
    assert tree(out) == tree(reference)  # untouched
    report = build([mini_root], out, CFG, workers=1, resume=True)
    assert report.already_complete and tree(out) == tree(reference)
    # Rerunning the same finished build without --resume does no work either.
    report = build([mini_root], out, CFG, workers=1)
    assert report.already_complete and report.units_resumed == 0 and tree(out) == tree(reference)
    build([mini_root], out, other, workers=1, overwrite=True)
    assert json.loads((out / "build.json").read_text())["config"]["horizon"] == 12
    assert json.loads((out / "roi-x1" / "tte-0" / "manifest.json").read_text())["horizon"] == 12


def test_resume_with_other_config_names_the_difference(mini_root, tmp_path):
    out = tmp_path / "o"
    claim(out, BuildState.of(CFG, [], 2000), resume=False, overwrite=False)  # an unfinished build
    other = BuildConfig(**{**CFG.__dict__, "seed": 5})
    with pytest.raises(ConfigError, match="--resume.*seed: 0 \\(in OUT\\) != 5"):
        build([mini_root], out, other, resume=True)


def test_non_build_folder_is_refused(mini_root, tmp_path):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "mine.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="not empty"):
        build([mini_root], tmp_path / "o", CFG)
    assert (tmp_path / "o" / "mine.txt").read_text() == "keep me"


def test_sigkill_mid_build_then_resume_is_byte_identical_and_skips_done_units(reference, mini_root, tmp_path):
    out = tmp_path / "killed"
    argv = [sys.executable, "-m", "lcprep", "build", str(mini_root), "--out", str(out), *ARGS,
            "--workers", "1", "--chunk-frames", "8", "-q"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    units = out / ".work" / "units"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(units.glob("*.json"))) < 3 and proc.poll() is None:
        time.sleep(0.005)
    assert proc.poll() is None, "the build finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(list(units.glob("*.json")))
    assert done_before >= 3
    assert not (out / "build.json").exists() and not list(out.glob("roi-x*/tte-*/manifest.json"))
    assert not [p for p in out.glob("roi-x*/tte-*/*.tar")], "no shard before all units are done"
    r = cli("build", str(mini_root), "--out", str(out), *ARGS, "--workers", "1", "--chunk-frames", "8",
            "--resume", "-q")
    assert r.returncode == 0, r.stderr
    kept = int(r.stdout.split("units: ")[1].split("(")[1].split(" kept")[0])
    assert kept >= done_before
    assert tree(out) == tree(reference)


def test_stock_webdataset_reads_every_sample(reference):
    manifest = json.loads((reference / "roi-x3" / "tte-10" / "manifest.json").read_text())
    urls = [str(reference / "roi-x3" / "tte-10" / s["file"]) for s in manifest["shards"]]
    code = (
        "import sys, webdataset as wds\n"
        "n = 0\n"
        "for s in wds.WebDataset(sys.argv[1:], shardshuffle=False).decode():\n"  # default decoding
        "    assert s['flow.png'][:4] == b'\\x89PNG' and s['rgb.jpg'][:2] == b'\\xff\\xd8'\n"
        "    assert s['json']['key'] == s['__key__'] and s['cls'] == s['json']['label']\n"
        "    n += 1\n"
        "for s in wds.WebDataset(sys.argv[1:], shardshuffle=False).decode('rgb8'):\n"  # images via PIL
        "    assert s['rgb.jpg'].shape == (10 * 48, 48, 3) and s['flow.png'].shape[:2] == (9 * 48, 2 * 48)\n"
        "assert 'lcprep' not in sys.modules\n"
        "print(n)\n"
    )
    r = subprocess.run([sys.executable, "-c", code, *urls], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert int(r.stdout.strip()) == manifest["total_samples"]


def test_verify_passes_on_the_build(reference):
    r = cli("verify", str(reference))
    assert r.returncode == 0, r.stderr + r.stdout


def test_lcprep_build_never_imports_torch():
    code = ("import sys, lcprep.build.local, lcprep.engine.local, lcprep.pipeline.units, lcprep.cli.build; "
            "assert 'torch' not in sys.modules")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_missing_src_error_type(tmp_path):
    with pytest.raises(MissingInputError):
        build([tmp_path / "none"], tmp_path / "o", CFG)
    with pytest.raises(MissingInputError):
        build([], tmp_path / "o", CFG)


def test_shared_crops_flows_and_members_across_ttes_change_no_byte(reference, mini_root, tmp_path):
    # One TTE alone must give the very shards (and samples.jsonl) the multi-TTE build gave it.
    alone = BuildConfig(**{**CFG.__dict__, "ttes": (10,), "scales": (3,)})
    build([mini_root], tmp_path / "alone", alone, workers=1)
    mine, ref = tree(tmp_path / "alone" / "roi-x3" / "tte-10"), tree(reference / "roi-x3" / "tte-10")
    shards = [k for k in ref if k.endswith(".tar")]
    assert shards and all(mine[k] == ref[k] for k in shards)
    assert mine["samples.jsonl"] == ref["samples.jsonl"]


def test_unreadable_frame_skips_its_windows_and_records_why(mini_root, tmp_path, monkeypatch):
    real = prevention.iter_frames

    def damaged(drive, start=0, stop=None, **kw):
        for f, frame in real(drive, start, stop, **kw):
            yield f, (None if (drive.name, f) == ("r1d1", 35) else frame)

    monkeypatch.setattr(prevention, "iter_frames", damaged)
    cfg = BuildConfig(**{**CFG.__dict__, "scales": (1,), "ttes": (0,)})
    report = build([mini_root], tmp_path / "o", cfg, workers=1)
    (ds,) = report.datasets
    rows = [json.loads(x) for x in (tmp_path / "o" / "roi-x1" / "tte-0" / "samples.jsonl").read_text().splitlines()]
    bad = [r for r in rows if r.get("reason") == "unreadable-frame"]
    assert bad and all(r["key"].startswith("r1d1-") and "35" in r["detail"] for r in bad)
    assert ds.manifest.skipped["unreadable-frame"] == len(bad)
    for r in bad:  # the window covered frame 35
        last = int(r["key"].rsplit("-f", 1)[1])
        assert last - 9 <= 35 <= last


def test_shards_and_manifests_are_fsynced_and_their_folder_after_them(mini_root, tmp_path, monkeypatch):
    """Power-loss safety: the data of every shard, samples.jsonl and manifest reaches the disk before
    its rename, and each dataset folder is fsynced once its manifest is in place. Done-markers are
    not fsynced (a resume re-hashes the shard they vouch for)."""
    synced: list[tuple[str, bool]] = []  # (path, is a folder), in order
    real = os.fsync

    def fsync(fd: int) -> None:
        path = os.readlink(f"/proc/self/fd/{fd}")
        synced.append((path, os.path.isdir(path)))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    out = tmp_path / "out"
    build([mini_root], out, CFG, workers=1)
    files = [Path(p).name for p, d in synced if not d]
    folders = [p for p, d in synced if d]
    for ds in ("roi-x1/tte-0", "roi-x3/tte-10"):
        tars = sorted(p.name for p in (out / ds).glob("*.tar"))
        assert tars and all(any(f.startswith(f".{t}.") for f in files) for t in tars)
        last = max(i for i, (p, d) in enumerate(synced) if d and p == str(out / ds))
        manifest = max(i for i, (p, d) in enumerate(synced) if not d and f"/{ds}/.manifest.json." in p)
        assert manifest < last  # the folder after its manifest
    assert not any(".done.json" in f for f in files)
    assert folders[-1] == str(out)  # build.json, then the out folder: the build is finished
    # one folder sync per commit point, not one per file
    assert len(folders) < len([f for f in files if f.endswith(".tmp")])
