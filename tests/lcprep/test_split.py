"""Split: deterministic by group, about 15 % val, stable when groups are added, never straddling."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import pytest

from lcprep.config import BuildConfig
from lcprep.errors import ConfigError
from lcprep.pipeline.plan import plan_drive, plan_drives
from lcprep.pipeline.split import assign, group_of, split_of, unit_hash
from tests.lcprep.test_plan import ev, make_drive, make_track


def test_groups_are_named_by_track_or_drive():
    assert group_of("r1d1", 12) == "r1d1/v000012"
    assert group_of("r1d1", 12, "drive") == "r1d1"
    with pytest.raises(ConfigError, match="--split-by"):
        group_of("r1d1", 12, "window")


def test_fraction_close_to_requested_and_seed_matters():
    groups = [f"r{r}d{d}/v{t:06d}" for r in range(1, 6) for d in range(1, 3) for t in range(1000)]
    val = sum(split_of(g, seed=0) == "val" for g in groups) / len(groups)
    assert 0.14 < val < 0.16
    other = [split_of(g, seed=1) for g in groups[:2000]]
    assert other != [split_of(g, seed=0) for g in groups[:2000]]
    assert all(split_of(g, 0, 0.0) == "train" for g in groups[:500])
    assert all(split_of(g, 0, 1.0) == "val" for g in groups[:500])
    assert all(0.0 <= unit_hash(0, g) < 1.0 for g in groups[:500])
    with pytest.raises(ConfigError):
        split_of("r1d1", 0, 1.5)


def test_same_split_in_another_process_with_another_hash_seed():
    # Python's hash() is salted per process; the split must not be.
    groups = [f"r1d1/v{t:06d}" for t in range(200)]
    here = "".join("v" if split_of(g) == "val" else "t" for g in groups)
    code = (
        "from lcprep.pipeline.split import split_of\n"
        f"print(''.join('v' if split_of(g) == 'val' else 't' for g in {groups!r}))"
    )
    for seed in ("1", "12345"):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                             env={"PYTHONHASHSEED": seed, "PATH": ""})
        assert out.stdout.strip() == here


def test_known_answer_pins_the_hash_so_datasets_stay_comparable():
    # Changing the hash input silently reshuffles every published split: this test must then fail.
    assert format(unit_hash(0, "r4d3/v000882"), ".12f") == "0.082934599168"
    got = "".join("v" if assign("r4d3", t) == "val" else "t" for t in range(40))
    assert got == "ttttttttttttttttvtttvvtttttttttttttttttt"


def test_adding_a_drive_does_not_move_other_groups():
    cfg = BuildConfig(ttes=(20,), nlc_per_track=2)
    tracks = [make_track(t, range(0, 300)) for t in range(40)]
    d1 = make_drive(tracks, [ev(3, 3, 200, 230, 250)])
    alone, _ = plan_drives([d1], cfg)
    more, _ = plan_drives([make_drive(tracks, name="r2d1"), d1, make_drive(tracks, name="r0d9")], cfg)
    assert [(w.key, w.split) for w in more["r1d1"][20].windows] == [
        (w.key, w.split) for w in alone["r1d1"][20].windows
    ]


def test_windows_of_one_vehicle_never_straddle_across_ttes_jitter_and_drives():
    cfg = BuildConfig(ttes=(0, 10, 20), jitter=3, nlc_per_track=4)
    sides: dict[str, set[str]] = {}
    for name in ("r1d1", "r1d2", "r3d1"):
        tracks = [make_track(t, range(0, 600)) for t in range(30)]
        events = [ev(t, 3 + t % 2, 300, 330, 350, t + 1) for t in range(0, 30, 2)]
        plan = plan_drive(make_drive(tracks, events, name=name), cfg)
        for tte in cfg.ttes:
            for w in plan[tte].windows:
                sides.setdefault(group_of(w.drive, w.track_id), set()).add(w.split)
    assert all(len(s) == 1 for s in sides.values())
    assert sum(s == {"val"} for s in sides.values()) >= 3  # both sides are used
    by_drive = replace(cfg, split_by="drive")
    for name in ("r1d1", "r1d2", "r3d1"):
        plan = plan_drive(make_drive([make_track(t, range(0, 600)) for t in range(30)], name=name), by_drive)
        assert {w.split for w in plan[0].windows} == {split_of(name)}
