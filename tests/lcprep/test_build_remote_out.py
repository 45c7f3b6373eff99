"""lcprep build --out s3://... writes to an S3 server on loopback (moto) directly: units by the
workers, shards by the packer, manifests and build.json last. The objects equal a local build's
files byte for byte; an interrupted build leaves no manifest there, and --resume continues from
what is committed at the URL without redoing it."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from servers import s3_bucket, s3_server  # noqa: F401

from lcprep.build import build
from lcprep.cli import main
from lcprep.config import BuildConfig
from lcprep.errors import ConfigError
from lcprep.io import store as store_mod
from lcprep.pipeline.units import run_unit

CFG = BuildConfig(scales=(3,), ttes=(10,), horizon=10, nlc_stride=10, size=32, min_shards=2)
ARGS = ["--roi", "x3", "--tte", "10", "--horizon", "10", "--nlc-stride", "10", "--size", "32",
        "--min-shards", "2", "-q"]
CHUNK = 40  # several units per 120-frame mini drive, so that an interruption leaves some committed


def _fs():
    import s3fs

    fs = s3fs.S3FileSystem()
    fs.invalidate_cache()
    return fs


def objects(url: str) -> dict[str, bytes]:
    """Every object under ``url`` (relative key -> bytes), hidden ones included."""
    fs = _fs()
    root = url[len("s3://"):].rstrip("/")
    return {key[len(root) + 1:]: fs.cat_file(key) for key in sorted(fs.find(root))}


def keys(url: str) -> list[str]:
    """Relative keys under ``url``, contents not read: safe while a build is writing there."""
    root = url[len("s3://"):].rstrip("/")
    return [key[len(root) + 1:] for key in sorted(_fs().find(root))]


def files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(mini_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out-ref") / "out"
    build([mini_root], out, CFG, workers=1, chunk_frames=CHUNK)
    return out


class Interrupted(Exception):
    pass


class Counting:
    """run_unit, counting the units it really runs (in process: --workers 1)."""

    def __init__(self, fail_on: str | None = None):
        self.ran: list[str] = []
        self.fail_on = fail_on

    def __call__(self, spec):
        if self.fail_on and spec.drive.name == self.fail_on:
            raise Interrupted("power cut")
        self.ran.append(spec.unit_id)
        return run_unit(spec)


def test_build_to_s3_writes_the_local_builds_bytes_directly(mini_root, reference, s3_bucket, tmp_path, capsys):
    url = f"{s3_bucket}/team/lc"
    try:
        main(["build", str(mini_root), "--out", url, "--workers", "2", "--chunk-frames", str(CHUNK), *ARGS])
    except SystemExit as exc:  # main() exits only on errors
        pytest.fail(f"exit {exc.code}: {capsys.readouterr().err}")
    out = capsys.readouterr().out
    assert "pushed" not in out and f"built 1 dataset(s) in {url}" in out
    ref = files(reference)
    assert len([k for k in ref if k.endswith(".tar")]) >= 2
    # Every object, hidden ones too: no .work, no shard markers, no temp objects are left behind.
    assert objects(url) == ref
    assert not store_mod.local_cache_for(url).exists()

    main(["verify", url, "--no-progress"])
    assert "ok" in capsys.readouterr().out.lower()


def test_no_manifest_until_every_shard_is_committed_then_resume(mini_root, reference, s3_bucket, monkeypatch):
    url = f"{s3_bucket}/cut"
    real_write = store_mod.UrlStore.write

    def cut_after_shards(self, name, write, inspect=store_mod._no_inspect, durable=True):
        if name == "samples.jsonl":  # every shard of the dataset is up; the index is next
            raise Interrupted("killed after the shards")
        return real_write(self, name, write, inspect, durable)

    monkeypatch.setattr(store_mod.UrlStore, "write", cut_after_shards)
    with pytest.raises(Interrupted):
        build([mini_root], url, CFG, workers=1, chunk_frames=CHUNK)
    there = objects(url)
    shards = sorted(k for k in there if k.endswith(".tar"))
    assert shards == sorted(k for k in files(reference) if k.endswith(".tar"))
    assert all(there[k] == (reference / k).read_bytes() for k in shards)
    assert not any(k.endswith(("manifest.json", "samples.jsonl", "build.json")) for k in there)
    assert any(k.startswith(".work/units/") and k.endswith(".json") for k in there)  # unit markers

    monkeypatch.setattr(store_mod.UrlStore, "write", real_write)
    counting = Counting()
    report = build([mini_root], url, CFG, workers=1, chunk_frames=CHUNK, resume=True, run=counting)
    assert counting.ran == [] and report.units_resumed == report.units > 2
    assert report.datasets[0].shards_kept == len(shards)
    assert objects(url) == files(reference)


def test_resume_at_the_url_redoes_only_uncommitted_units(mini_root, reference, s3_bucket):
    url = f"{s3_bucket}/resume"
    first = Counting(fail_on="r1d2")
    with pytest.raises(Interrupted):
        build([mini_root], url, CFG, workers=1, chunk_frames=CHUNK, run=first)
    committed = sorted(k for k in objects(url) if k.startswith(".work/units/") and k.endswith(".json"))
    assert committed == sorted(f".work/units/{u}.json" for u in first.ran) and first.ran
    assert not any(k.endswith("manifest.json") for k in objects(url))

    again = Counting()
    report = build([mini_root], url, CFG, workers=1, chunk_frames=CHUNK, resume=True, run=again)
    assert report.units_resumed == len(first.ran)
    assert len(again.ran) == report.units - len(first.ran) > 0
    assert not set(again.ran) & set(first.ran)
    assert objects(url) == files(reference)

    # A finished build at the URL: --resume has nothing left to do.
    done = build([mini_root], url, CFG, workers=1, chunk_frames=CHUNK, resume=True, run=Counting(fail_on="r1d1"))
    assert done.already_complete


_CHILD = """
import sys, time
from lcprep.io import store
real = store.UrlStore.write_bytes
def slow(self, name, data):
    real(self, name, data)
    if name.endswith(".json") and "/units" in self.url:
        time.sleep(60)  # the parent kills this process here: a unit is committed, the rest are not
store.UrlStore.write_bytes = slow
from lcprep.cli import main
main(sys.argv[1:])
"""


def test_sigkill_mid_build_leaves_no_manifest_and_resume_completes(mini_root, reference, s3_bucket, s3_server):
    url = f"{s3_bucket}/killed"
    argv = ["build", str(mini_root), "--out", url, "--workers", "1", "--chunk-frames", str(CHUNK), *ARGS]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, *argv], env=env, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            # Keys only: reading objects the child may be replacing at that moment races with it.
            if any(k.endswith(".json") for k in keys(url) if k.startswith(".work/units/")):
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.stderr.read().decode()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    there = objects(url)
    assert ".work/state.json" in there
    assert not any(k.endswith(("manifest.json", "build.json", ".tar")) for k in there)
    markers = [k for k in there if k.startswith(".work/units/") and k.endswith(".json")]
    assert len(markers) == 1

    again = Counting()
    report = build([mini_root], url, CFG, workers=1, chunk_frames=CHUNK, resume=True, run=again)
    assert report.units_resumed == 1 and len(again.ran) == report.units - 1
    assert objects(url) == files(reference)


def test_other_options_at_the_url_are_refused_and_strangers_data_kept(mini_root, s3_bucket):
    url = f"{s3_bucket}/taken"
    _fs().pipe(f"{url[5:]}/notes.txt", b"someone else's")
    with pytest.raises(ConfigError, match="not empty and holds no lcprep build"):
        build([mini_root], url, CFG, workers=1)
    assert objects(url) == {"notes.txt": b"someone else's"}

    url = f"{s3_bucket}/other"
    with pytest.raises(Interrupted):
        build([mini_root], url, CFG, workers=1, chunk_frames=CHUNK, run=Counting(fail_on="r1d2"))
    other = BuildConfig(scales=(3,), ttes=(10,), horizon=12, nlc_stride=10, size=32, min_shards=2)
    with pytest.raises(ConfigError, match="horizon"):
        build([mini_root], url, other, workers=1, resume=True)
    state = json.loads(objects(url)[".work/state.json"])
    assert state["config"]["horizon"] == 10  # the unfinished build is untouched


def test_cli_refuses_staging_with_a_local_out(mini_root, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["build", str(mini_root), "--out", str(tmp_path / "out"), "--staging", str(tmp_path / "s"), *ARGS])
    assert exc.value.code != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--staging" in err[0]


@pytest.mark.ray
def test_ray_tasks_upload_their_units_to_the_url(mini_root, reference, s3_bucket, s3_server):
    pytest.importorskip("ray")
    url = f"{s3_bucket}/ray"
    # A fresh local Ray in a child process ("local": never one another process started), whose
    # workers get this session's S3 endpoint from the environment.
    argv = ["build", str(mini_root), "--out", url, "--engine", "ray", "--ray-address", "local", "--workers", "2",
            "--chunk-frames", str(CHUNK), *ARGS]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    done = subprocess.run([sys.executable, "-m", "lcprep", *argv], env=env, capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    assert objects(url) == files(reference)


def test_drives_and_out_both_on_s3(mini_root, reference, s3_bucket):
    fs = _fs()
    src = f"{s3_bucket}/fleet"
    for p in sorted(mini_root.rglob("*")):
        if p.is_file():
            fs.put_file(str(p), f"{src[5:]}/{p.relative_to(mini_root).as_posix()}")
    url = f"{s3_bucket}/lc"
    report = build([src], url, CFG, workers=1, chunk_frames=CHUNK)
    assert report.videos_fetched == 2
    assert objects(url) == files(reference)
    assert not store_mod.local_cache_for(url).exists()  # the local input cache goes with the build
