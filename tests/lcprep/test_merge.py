"""Static split builds (--num-tasks/--task-index) and lcprep merge, on the tiny hand-made drives."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lcprep.build import build
from lcprep.build.tasks import merge, part_path, run_task
from lcprep.cli import main
from lcprep.config import BuildConfig
from lcprep.engine.local import InProcessEngine
from lcprep.errors import ConfigError, MissingInputError

pytestmark = pytest.mark.slow

CFG = BuildConfig(scales=(2,), ttes=(0, 10), horizon=8, nlc_stride=12, size=32, min_shards=2)
CHUNK = 40  # frames per unit: 120-frame drives make several units each
ARGS = ["--roi", "x2", "--tte", "0,10", "--horizon", "8", "--nlc-stride", "12", "--size", "32",
        "--min-shards", "2", "--chunk-frames", str(CHUNK), "--workers", "1", "-q"]


def tree(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(mini_root: Path, tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("ref") / "out"
    build([mini_root], out, CFG, engine=InProcessEngine(), chunk_frames=CHUNK)
    return tree(out)


def _task(mini_root: Path, out: Path, k: int, i: int, config: BuildConfig = CFG):
    return run_task([mini_root], out, config, num_tasks=k, task_index=i, engine=InProcessEngine(), chunk_frames=CHUNK)


def test_three_tasks_then_merge_equal_a_local_build_byte_for_byte(mini_root: Path, tmp_path: Path, reference):
    out = tmp_path / "out"
    reports = [_task(mini_root, out, 3, i) for i in (2, 0, 1)]  # any order, as an array would
    assert sum(r.units for r in reports) > 3 and all(r.units_resumed == 0 for r in reports)
    assert not (out / "build.json").exists()  # nothing final before the merge
    merge(out)
    assert tree(out) == reference


def test_merge_names_the_tasks_that_have_not_finished(mini_root: Path, tmp_path: Path):
    out = tmp_path / "out"
    _task(mini_root, out, 4, 1)
    _task(mini_root, out, 4, 3)
    with pytest.raises(MissingInputError, match=r"2 of 4 tasks have not finished \(--task-index 0, 2\)"):
        merge(out)
    assert not (out / "build.json").exists()


def test_a_rerun_task_keeps_its_committed_units(mini_root: Path, tmp_path: Path, reference):
    out = tmp_path / "out"
    first = _task(mini_root, out, 2, 0)
    part_path(out, 2, 0).unlink(missing_ok=True)
    again = _task(mini_root, out, 2, 0)
    assert again.units == first.units and again.units_resumed == first.units
    _task(mini_root, out, 2, 1)
    merge(out)
    assert tree(out) == reference
    assert _task(mini_root, out, 2, 1).already_complete


def test_tasks_must_agree_on_config_and_split(mini_root: Path, tmp_path: Path):
    out = tmp_path / "out"
    _task(mini_root, out, 2, 0)
    other = BuildConfig(**{**CFG.__dict__, "size": 48})
    with pytest.raises(ConfigError, match="different config"):
        _task(mini_root, out, 2, 1, other)
    _task(mini_root, out, 3, 1)
    with pytest.raises(ConfigError, match="same --num-tasks"):
        merge(out)
    with pytest.raises(ConfigError, match=r"--task-index must be within 0\.\.1"):
        _task(mini_root, tmp_path / "o2", 2, 2)


def test_recorded_config_round_trips():
    assert BuildConfig.from_dict(json.loads(json.dumps(CFG.to_dict()))) == CFG


def test_cli_split_build_and_merge(mini_root: Path, tmp_path: Path, reference, capsys):
    out = tmp_path / "out"
    for i in range(2):
        main(["build", str(mini_root), "--out", str(out), *ARGS, "--num-tasks", "2", "--task-index", str(i)])
    said = capsys.readouterr().out
    assert "task 1 of 2" in said and f"lcprep merge {out}" in said
    main(["merge", str(out)])
    assert "built 2 dataset(s)" in capsys.readouterr().out
    assert tree(out) == reference

    with pytest.raises(SystemExit) as exc:
        main(["build", str(mini_root), "--out", str(tmp_path / "x"), *ARGS, "--task-index", "1"])
    assert exc.value.code == 2
    assert "--num-tasks and --task-index go together" in capsys.readouterr().err
