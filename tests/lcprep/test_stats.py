"""stats: one row per (scale, TTE) dataset with per-split, per-class counts and skips per reason."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from lcprep.cli import cli
from lcprep.datasets.stats import collect, format_table, table
from lcprep.errors import MissingInputError
from tests.lcprep.test_verify import write_dataset


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    out = tmp_path_factory.mktemp("grid")
    for scale, tte in ((3, 20), (1, 0), (1, 20)):
        write_dataset(out, scale=scale, tte=tte)
    return out


def test_rows_sorted_by_scale_then_tte_with_counts_from_the_manifests(grid):
    records = collect(grid)
    assert [r["dataset"] for r in records] == ["roi-x1/tte-0", "roi-x1/tte-20", "roi-x3/tte-20"]
    header, rows = table(records)
    assert header[:7] == ["dataset", "train NLC", "train LLC", "train RLC", "val NLC", "val LLC", "val RLC"]
    assert header[7:] == ["total", "skip gap", "skip past-video-end"]
    # write_dataset: train NLC 1 LLC 1 RLC 1, val NLC 1 LLC 1; skipped: 1 gap, 1 past-video-end
    assert rows[0] == ["roi-x1/tte-0", "1", "1", "1", "1", "1", "0", "5", "1", "1"]
    assert collect(grid / "roi-x3" / "tte-20")[0]["total_samples"] == 5


def test_table_text_and_json_from_the_cli(grid):
    res = CliRunner().invoke(cli, ["stats", str(grid)])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].split()[0] == "dataset" and len(lines) == 4 + 1 + 3  # table, then a brace pattern per dataset
    assert lines == format_table(collect(grid)).splitlines()
    assert "  roi-x1/tte-0/  train: train-{000000..000001}.tar  val: val-000000.tar" in lines
    res = CliRunner().invoke(cli, ["stats", str(grid), "--json"])
    data = json.loads(res.output)
    assert data[2]["splits"]["val"]["classes"] == {"NLC": 1, "LLC": 1, "RLC": 0}
    assert data[2]["skipped"] == {"gap": 1, "past-video-end": 1}


def test_reasons_missing_in_one_dataset_show_as_zero():
    records = [
        {"dataset": "roi-x1/tte-0", "splits": {"train": {"classes": {"NLC": 2}}}, "skipped": {"gap": 3},
         "total_samples": 2},
        {"dataset": "roi-x2/tte-0", "splits": {}, "skipped": {"unreadable-frame": 1}, "total_samples": 0},
    ]
    header, rows = table(records)
    assert header[-2:] == ["skip gap", "skip unreadable-frame"]
    assert rows[1][-2:] == ["0", "1"] and rows[0][1] == "2"


def test_no_dataset_is_a_clear_error(tmp_path):
    with pytest.raises(MissingInputError, match="no dataset"):
        collect(tmp_path)
    from lcprep.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["stats", str(tmp_path)])
    assert exc.value.code == 2
