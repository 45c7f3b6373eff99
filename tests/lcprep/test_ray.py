"""The Ray engine on a local Ray with 2 CPUs (started once per test session)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from lcprep.build import build  # noqa: E402
from lcprep.config import BuildConfig  # noqa: E402
from lcprep.engine.local import InProcessEngine  # noqa: E402
from lcprep.engine.ray import RayEngine, UnitsFailed  # noqa: E402
from lcprep.errors import ConfigError, VideoError  # noqa: E402
from lcprep.pipeline.units import run_unit  # noqa: E402

pytestmark = pytest.mark.ray


@pytest.fixture(scope="session")
def local_ray():
    # Workers cannot import this test module by name; ship its functions by value instead.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    if started:
        ray.shutdown()


def square(x: int) -> int:
    return x * x


def die_once(marker: str) -> str:
    """Kills its worker process the first time (as an OOM kill would), succeeds when retried."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os._exit(1)
    return "survived"


def fail_for_drive(item: tuple[str, int]) -> int:
    name, value = item
    if name == "r2d1":
        raise VideoError(f"{name}/video_camera1.mp4: frame 17 cannot be decoded")
    return value


def test_results_are_those_of_a_plain_map(local_ray):
    engine = RayEngine()
    assert engine.workers == 2
    assert sorted(engine.map(square, range(20))) == [x * x for x in range(20)]


def test_a_worker_that_dies_is_retried(local_ray, tmp_path: Path):
    engine = RayEngine(max_retries=2)
    assert list(engine.map(die_once, [str(tmp_path / "marker")])) == ["survived"]


def test_a_worker_that_keeps_dying_is_reported_by_name(local_ray, tmp_path: Path):
    engine = RayEngine(max_retries=0)
    with pytest.raises(UnitsFailed, match=r"1 work unit\(s\) failed .*marker"):
        list(engine.map(die_once, [str(tmp_path / "marker")]))


def test_a_failing_unit_is_named_with_its_error_and_the_others_complete(local_ray):
    engine = RayEngine()
    got = []
    items = [("r1d1", 1), ("r2d1", 2), ("r3d1", 3)]
    with pytest.raises(UnitsFailed) as exc:
        for value in engine.map(fail_for_drive, items):
            got.append(value)
    assert sorted(got) == [1, 3]  # every other unit ran to completion
    assert exc.value.completed == 2
    (name, error), = exc.value.failures
    assert "r2d1" in name and "frame 17 cannot be decoded" in error


def test_ray_missing_is_a_clear_config_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ConfigError, match=r"needs ray, which the \[ray\] extra installs"):
        RayEngine()


# ----------------------------------------------------------------------------- whole builds

CFG = BuildConfig(scales=(2,), ttes=(0, 10), horizon=8, nlc_stride=12, size=32, min_shards=2)
CHUNK = 40


def tree(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def run_unit_but_r1d2_breaks(spec):
    """A unit runner whose drive r1d2 fails for good, as a drive with a corrupt video would."""
    if spec.drive.name == "r1d2":
        raise VideoError(f"{spec.drive.name}/video_camera1.mp4: frame {spec.start} cannot be decoded")
    return run_unit(spec)


def test_a_ray_build_is_byte_identical_to_a_local_build(local_ray, mini_root: Path, tmp_path: Path):
    build([mini_root], tmp_path / "local", CFG, engine=InProcessEngine(), chunk_frames=CHUNK)
    report = build([mini_root], tmp_path / "ray", CFG, engine=RayEngine(), chunk_frames=CHUNK)
    assert report.units > 2  # several units really ran as tasks
    assert tree(tmp_path / "ray") == tree(tmp_path / "local")


def test_a_drive_that_fails_is_named_and_the_rest_is_kept_for_resume(local_ray, mini_root: Path, tmp_path: Path):
    out = tmp_path / "out"
    with pytest.raises(UnitsFailed) as exc:
        build([mini_root], out, CFG, engine=RayEngine(), chunk_frames=CHUNK, run=run_unit_but_r1d2_breaks)
    message = str(exc.value)
    assert "r1d2-000000: " in message and "video_camera1.mp4: frame" in message and "r1d1" not in message
    assert not (out / "build.json").exists()  # never a dataset silently missing a drive
    kept = sorted(p.name for p in (out / ".work" / "units").glob("r1d1-*.json"))
    assert kept and not list((out / ".work" / "units").glob("r1d2-*.json"))

    report = build([mini_root], out, CFG, engine=RayEngine(), chunk_frames=CHUNK, resume=True)
    assert report.units_resumed == len(kept)  # only the failed drive's units ran again
    build([mini_root], tmp_path / "local", CFG, engine=InProcessEngine(), chunk_frames=CHUNK)
    assert tree(out) == tree(tmp_path / "local")


def test_cli_build_with_the_ray_engine(local_ray, mini_root: Path, tmp_path: Path, capsys):
    from lcprep.cli import main

    args = ["--roi", "x2", "--tte", "0,10", "--horizon", "8", "--nlc-stride", "12", "--size", "32",
            "--min-shards", "2", "--chunk-frames", str(CHUNK), "-q"]
    main(["build", str(mini_root), "--out", str(tmp_path / "ray"), *args, "--engine", "ray"])
    assert "built 2 dataset(s)" in capsys.readouterr().out
    build([mini_root], tmp_path / "local", CFG, engine=InProcessEngine(), chunk_frames=CHUNK)
    assert tree(tmp_path / "ray") == tree(tmp_path / "local")


def run_unit_but_r1d2_kills_its_worker(spec):
    """A unit runner whose worker process dies on drive r1d2, every time it is retried."""
    if spec.drive.name == "r1d2":
        os._exit(1)
    return run_unit(spec)


def _payload(out: Path) -> dict[str, bytes]:
    return {k: v for k, v in tree(out).items() if k.endswith((".tar", "samples.jsonl"))}


@pytest.mark.parametrize("runner", [run_unit_but_r1d2_breaks, run_unit_but_r1d2_kills_its_worker],
                         ids=["error", "worker-dies"])
def test_keep_going_on_ray_drops_the_drive_and_writes_the_others(local_ray, mini_root: Path, tmp_path: Path, runner):
    out = tmp_path / "out"
    report = build([mini_root], out, CFG, engine=RayEngine(max_retries=1), chunk_frames=CHUNK, run=runner,
                   keep_going=True)
    assert [f["drive"] for f in report.failed_inputs] == ["r1d2"]
    assert report.failed_inputs[0]["error"].startswith("unit r1d2-000000: ")
    good = tmp_path / "good"
    good.mkdir()
    (good / "RECORD1").mkdir()
    (good / "RECORD1" / "DRIVE1").symlink_to(mini_root / "RECORD1" / "DRIVE1")
    build([good], tmp_path / "local", CFG, engine=InProcessEngine(), chunk_frames=CHUNK)
    assert _payload(out) and _payload(out) == _payload(tmp_path / "local")


def test_drives_at_a_url_are_fetched_by_ray_tasks(local_ray, mini_root: Path, tmp_path: Path):
    # file:// takes the same path as s3:// (listing, input cache, videos fetched by the workers);
    # Ray's workers need no credentials for it. The S3 case is in tests/lcprep/test_build_remote.py.
    report = build([mini_root.as_uri()], tmp_path / "ray", CFG, engine=RayEngine(), chunk_frames=CHUNK)
    assert report.videos_fetched == 2
    build([mini_root], tmp_path / "local", CFG, engine=InProcessEngine(), chunk_frames=CHUNK)
    assert tree(tmp_path / "ray") == tree(tmp_path / "local")
