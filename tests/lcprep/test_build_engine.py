"""Work units and engines (lcprep.pipeline.units, lcprep.engine.local)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from lcprep.config import BuildConfig
from lcprep.engine.local import InProcessEngine, ProcessEngine, make_engine
from lcprep.errors import FormatError
from lcprep.pipeline.units import load_unit, make_units, unit_paths
from lcprep.pipeline.windows import Window, sample_key
from lcprep.prevention.model import Drive, DriveFiles, LaneChange


def _drive() -> Drive:
    files = DriveFiles("r1d1", 1, 1, None, "web", None, "mp4", None, None)  # type: ignore[arg-type]
    return Drive(files, {}, [LaneChange(7, 1, 3, 10, 50, 60, 1)], 5000, 10.0, 1920, 600)


def _window(last: int, horizon: int = 40) -> Window:
    return Window(sample_key(1, 1, 1, None, last), "r1d1", 1, 3, 0, 20, last - horizon + 1, last,
                  np.zeros((horizon, 4), np.float32), (), "train")


def test_units_group_windows_by_last_frame_and_decode_the_horizon_before():
    windows = [_window(last) for last in (100, 1999, 2000, 2039, 4100)]
    units = make_units(_drive(), windows, BuildConfig(), "/tmp/u", chunk_frames=2000)
    assert [u.unit_id for u in units] == ["r1d1-000000", "r1d1-000001", "r1d1-000002"]
    assert [(u.start, u.stop) for u in units] == [(61, 2000), (1961, 2040), (4061, 4101)]
    assert [len(u.windows) for u in units] == [2, 2, 1]
    assert units[0].drive.tracks == {} and units[0].event_ids == ((1, 50, 3, 7),)


def _fail(x: int) -> int:
    if x == 3:
        raise FormatError("labels.txt", 4, "oops", "a number")
    return x * 2


def test_process_engine_maps_and_rebuilds_user_errors():
    assert sorted(ProcessEngine(2).map(_fail, [1, 2])) == [2, 4]
    with pytest.raises(FormatError, match="labels.txt:4: expected a number"):
        list(ProcessEngine(2).map(_fail, [1, 3, 2]))
    assert list(InProcessEngine().map(_fail, [1, 2])) == [2, 4]
    assert isinstance(make_engine(1), InProcessEngine) and make_engine(3).workers == 3


def test_a_unit_whose_blob_does_not_hold_the_recorded_bytes_is_redone(tmp_path):
    blob, marker = unit_paths(tmp_path, "r1d1-000000")
    entry = {"dataset": "roi-x3/tte-20", "key": "k", "split": "train", "label": 0, "blob": blob.name,
             "members": [["cls", 0, 100]]}
    good = b"x" * 100
    record = {"unit_id": "r1d1-000000", "drive": "r1d1", "frames": 5, "entries": [entry], "failed": [],
              "stats": {}, "blob": {"bytes": 100, "sha256": hashlib.sha256(good).hexdigest()}}
    marker.write_text(json.dumps(record))
    blob.write_bytes(good)
    assert load_unit(tmp_path, "r1d1-000000").resumed
    blob.write_bytes(b"x" * 50)  # truncated
    assert load_unit(tmp_path, "r1d1-000000") is None
    blob.write_bytes(b"x" * 99 + b"\0")  # same size, other bytes (e.g. lost by a power cut)
    assert load_unit(tmp_path, "r1d1-000000") is None
    blob.unlink()
    assert load_unit(tmp_path, "r1d1-000000") is None
    blob.write_bytes(good)
    marker.write_text(json.dumps({k: v for k, v in record.items() if k != "blob"}))  # an older marker
    assert load_unit(tmp_path, "r1d1-000000") is None
    marker.write_text("{half")
    assert load_unit(tmp_path, "r1d1-000000") is None


def _die(x: int) -> int:
    if x == 2:
        import os
        import signal

        os.kill(os.getpid(), signal.SIGKILL)
    return x


def test_a_killed_worker_stops_the_map_instead_of_hanging():
    from lcprep.engine.local import WorkerDied

    with pytest.raises(WorkerDied, match="worker process died.*--resume"):
        list(ProcessEngine(2).map(_die, [1, 2, 3]))
