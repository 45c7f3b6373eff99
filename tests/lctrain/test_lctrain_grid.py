"""`lctrain grid` on a tiny build root (2 ROI x 1 horizon x 2 models, quarter width, 1 epoch)
and `lctrain fit/eval` on a build root."""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import pytest

from lctrain.cli import main

pytestmark = [pytest.mark.torch, pytest.mark.slow]

BUILD_ARGS = ["--roi", "x1,x2", "--tte", "0", "--horizon", "8", "--nlc-stride", "12", "--size", "48",
              "--min-shards", "2", "--workers", "1", "-q"]
# Two models: one visual (disjoint, quarter width) and the trajectory baseline; the multiplier
# takes the same path through the grid and costs ~3x the disjoint net on CPU.
GRID_ARGS = ["--models", "disjoint,trajectory", "--horizons", "8", "--epochs", "1", "--width", "0.25",
             "--resnet-layers", "2,2,2,2", "--flow-fields", "4", "--frames", "2", "--workers", "0",
             "--batch-size", "16", "--quiet"]
TABLES = ("table1.md", "grid.csv", "table1.png")


def run(argv: list[str]) -> int:
    try:
        main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.fixture(scope="session")
def grid_root(mini_root, tmp_path_factory) -> Path:
    from lcprep.cli import main as lcprep_main

    out = tmp_path_factory.mktemp("gridroot") / "shards"
    try:
        lcprep_main(["build", str(mini_root), "--out", str(out), *BUILD_ARGS])
    except SystemExit as exc:
        assert not exc.code
    return out


@pytest.fixture(scope="session")
def full_grid(grid_root, tmp_path_factory) -> Path:
    runs = tmp_path_factory.mktemp("grid") / "runs"
    assert run(["grid", str(grid_root), "--out", str(runs), *GRID_ARGS]) == 0
    return runs


def _count_epochs(monkeypatch) -> list[str]:
    from lctrain.fit.train import Trainer

    calls: list[str] = []
    orig = Trainer.train_epoch

    def counted(self, epoch):
        calls.append(self.opts.out)
        return orig(self, epoch)

    monkeypatch.setattr(Trainer, "train_epoch", counted)
    return calls


def test_every_table_number_is_its_cells_report(full_grid: Path):
    rows = list(csv.DictReader((full_grid / "grid.csv").open()))
    assert len(rows) == 4 and {r["model"] for r in rows} == {"disjoint", "trajectory"}
    assert {r["roi"] for r in rows} == {"x1", "x2"}
    table = (full_grid / "table1.md").read_text()
    sections = dict(re.findall(r"## (.+?) \(%\)\n\n(.*?)\n\n", table, re.S))
    assert set(sections) == {"Accuracy", "Macro-F1", "Balanced accuracy"}
    for r in rows:
        folder = full_grid / r["run"]
        assert r["run"] == f"{r['model']}/roi-{r['roi']}/tte-0/h8/seed0"
        rep = json.loads((folder / "report.json").read_text())
        for key, section in (("accuracy", "Accuracy"), ("macro_f1", "Macro-F1"),
                             ("balanced_accuracy", "Balanced accuracy")):
            assert float(r[key]) == pytest.approx(rep["metrics"][key], abs=1e-6)
            label = {"disjoint": "Disjoint", "trajectory": "Trajectory (kinematic)"}[r["model"]]
            line = next(x for x in sections[section].splitlines() if x.startswith(f"| {label} | 8 |"))
            cells = [c.strip() for c in line.strip("|").split("|")][2:]
            value = cells[int(r["roi"][1:]) - 1].split()[0]
            assert value == f"{100 * rep['metrics'][key]:.2f}"
            majority = next(x for x in sections[section].splitlines() if x.startswith("| majority"))
            mcells = [c.strip() for c in majority.strip("|").split("|")][2:]
            assert mcells[int(r["roi"][1:]) - 1] == f"{100 * rep['majority_baseline'][key]:.2f}"
        assert int(r["epochs"]) == 1
    # the paper's values sit beside the accuracy cells, marked as the paper's
    assert "| Disjoint | 8 |" in table and not re.search(r"\[paper: \d", table)  # the paper has no horizon 8
    assert (full_grid / "table1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (full_grid / "table2.md").exists()  # no TTE 10/20 dataset in this build root


def test_a_rerun_trains_nothing_and_writes_the_same_tables(full_grid: Path, tmp_path: Path, monkeypatch, capsys):
    before = {n: (full_grid / n).read_bytes() for n in TABLES}
    calls = _count_epochs(monkeypatch)
    runs = tmp_path / "runs"
    shutil.copytree(full_grid, runs)
    for n in TABLES:
        (runs / n).unlink()
    capsys.readouterr()
    assert run(["grid", str(_root_of(full_grid)), "--out", str(runs), *GRID_ARGS]) == 0
    assert calls == []
    assert {n: (runs / n).read_bytes() for n in before} == before
    # the grid names only files it wrote: this root has TTE 0 only, so Table I and no Table II
    out = capsys.readouterr()
    (wrote,) = [line for line in out.err.splitlines() if line.startswith("grid: wrote ")]
    named = [Path(p) for p in wrote.removeprefix("grid: wrote ").split(", ")]
    assert sorted(p.name for p in named) == sorted(TABLES) and all(p.is_file() for p in named)
    assert "table2" not in out.out + out.err


def _root_of(full_grid: Path) -> Path:
    rep = json.loads(next(full_grid.rglob("report.json")).read_text())
    return Path(rep["dataset_root"]).parent.parent


def test_a_killed_grid_resumes_where_it_was(full_grid: Path, tmp_path: Path, monkeypatch):
    import lctrain.fit.train as train

    orig = train.final_report
    seen = []

    def killed_in_second_cell(*a, **k):
        seen.append(1)
        if len(seen) == 2:
            raise KeyboardInterrupt  # as a kill after the cell's last epoch, before its report
        return orig(*a, **k)

    monkeypatch.setattr(train, "final_report", killed_in_second_cell)
    runs = tmp_path / "runs"
    assert run(["grid", str(_root_of(full_grid)), "--out", str(runs), *GRID_ARGS]) == 130
    monkeypatch.setattr(train, "final_report", orig)
    reports = sorted(p.parent.relative_to(runs).as_posix() for p in runs.rglob("report.json"))
    interrupted = sorted(p.parent.relative_to(runs).as_posix() for p in runs.rglob("last.pt")
                         if not (p.parent / "report.json").exists())
    assert len(reports) == 1 and len(interrupted) == 1

    calls = _count_epochs(monkeypatch)
    assert run(["grid", str(_root_of(full_grid)), "--out", str(runs), *GRID_ARGS]) == 0
    # the finished cell is kept, the interrupted one resumes after its epoch, the last two train
    assert len(calls) == 2 and not any(c.endswith(tuple(reports + interrupted)) for c in calls)
    for n in TABLES:
        assert (runs / n).read_bytes() == (full_grid / n).read_bytes()


def test_a_failing_cell_is_named_and_the_others_run(grid_root: Path, tmp_path: Path, capsys):
    runs = tmp_path / "runs"
    args = [a if a != "disjoint,trajectory" else "trajectory,temporal" for a in GRID_ARGS]
    args[args.index("--flow-fields") + 1] = "8"  # more fields than an 8-frame horizon has: temporal fails
    assert run(["grid", str(grid_root), "--out", str(runs), *args]) == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("lctrain: error: 2 of 4 grid cell(s) failed")
    assert "temporal roi-x1 tte-0 h8 seed0: --flow-fields 8 needs a horizon" in last
    rows = list(csv.DictReader((runs / "grid.csv").open()))
    assert sorted(r["run"] for r in rows) == ["trajectory/roi-x1/tte-0/h8/seed0", "trajectory/roi-x2/tte-0/h8/seed0"]
    assert "| Temporal stream | 8 | - | - |" in (runs / "table1.md").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "0"], "0 is not in the range 1<=x<=100"),
    (["--horizons", "20,x"], "expected comma-separated integers"),
    (["--models", "disjoint,resnet"], "choose from disjoint"),
])
def test_grid_options_are_range_checked(grid_root: Path, tmp_path: Path, capsys, argv, message):
    assert run(["grid", str(grid_root), "--out", str(tmp_path / "r"), *argv]) == 2
    assert message in capsys.readouterr().err


def test_fit_and_eval_on_a_build_root(grid_root: Path, tmp_path: Path, capsys):
    args = ["--model", "trajectory", "--horizon", "8", "--epochs", "1", "--workers", "0", "--quiet"]
    assert run(["fit", str(grid_root), *args, "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds 2 datasets (roi-x1/tte-0, roi-x2/tte-0): pick one with --roi and --tte" in err[0]
    assert run(["fit", str(grid_root), "--roi", "x3", *args, "--out", str(tmp_path / "a")]) == 2
    assert "no dataset for --roi x3; it holds roi-x1/tte-0, roi-x2/tte-0" in capsys.readouterr().err
    assert run(["fit", str(grid_root), "--roi", "x2", "--tte", "0", *args, "--out", str(tmp_path / "a")]) == 0
    rep = json.loads((tmp_path / "a" / "report.json").read_text())
    assert rep["dataset"] == "roi-x2/tte-0"
    # a build root holding one dataset means it
    one = tmp_path / "one"
    (one / "roi-x1").mkdir(parents=True)
    shutil.copytree(grid_root / "roi-x1" / "tte-0", one / "roi-x1" / "tte-0")
    assert run(["fit", str(one), *args, "--out", str(tmp_path / "b")]) == 0
    assert json.loads((tmp_path / "b" / "report.json").read_text())["dataset"] == "roi-x1/tte-0"
    assert run(["eval", str(tmp_path / "a" / "best.pt"), str(grid_root), "--roi", "x2", "--tte", "0",
                "--out", str(tmp_path / "ev"), "--quiet"]) == 0
    assert json.loads((tmp_path / "ev" / "report.json").read_text())["dataset"] == "roi-x2/tte-0"
    assert run(["eval", str(tmp_path / "a" / "best.pt"), str(grid_root), "--out", str(tmp_path / "ev2")]) == 2
    assert "pick one with --roi and --tte" in capsys.readouterr().err


def test_the_papers_values_sit_beside_the_accuracy_cells():
    from lctrain.grid import paper
    from lctrain.grid.plan import Cell
    from lctrain.grid.tables import CellResult, table_md

    cells = [Cell("disjoint", roi, 0, 20, s, "d") for roi in (3, 4) for s in (0, 1)]
    major = {"accuracy": 0.8, "macro_f1": 0.3, "balanced_accuracy": 1 / 3, "class": "NLC"}
    res = [CellResult(c, 0.5 + 0.1 * c.seed, 0.4, 0.3, 2, 2, major, 1.1, 0.9, 10) for c in cells]
    md = table_md("T", "intro", cells, res, "Obs. horizon", lambda c: c.horizon, paper.table1)
    row = next(x for x in md.splitlines() if x.startswith("| Disjoint | 20 |"))
    # mean ± sample std over the two seeds, then the paper's Table I value for that cell
    assert row == "| Disjoint | 20 | 55.00 ± 7.07 **[paper: 86.26]** | 55.00 ± 7.07 **[paper: 87.43]** |"
    assert "| majority (NLC) | 20 | 80.00 | 80.00 |" in md
    assert "| Disjoint | 20 | 1.100 → 0.900 (2 ep.) | 1.100 → 0.900 (2 ep.) |" in md
    f1 = md.split("## Macro-F1")[1].splitlines()
    assert not any("paper" in x for x in f1 if x.startswith("| Disjoint"))  # the paper reports accuracy only


@pytest.mark.ray
def test_the_same_grid_on_a_local_ray_gives_the_same_tables(full_grid: Path, tmp_path: Path):
    ray = pytest.importorskip("ray")
    started = not ray.is_initialized()
    if started:  # as the build's Ray tests run: a local Ray with 2 CPUs
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        runs = tmp_path / "runs"
        assert run(["grid", str(_root_of(full_grid)), "--out", str(runs), *GRID_ARGS, "--engine", "ray"]) == 0
    finally:
        if started:
            ray.shutdown()
    for n in TABLES:
        assert (runs / n).read_bytes() == (full_grid / n).read_bytes()


def test_a_build_root_lists_only_the_datasets_whose_manifest_is_there(grid_root: Path, tmp_path: Path):
    from lctrain.data.buildroot import datasets, resolve

    root = tmp_path / "root"
    shutil.copytree(grid_root, root)
    shutil.rmtree(root / "roi-x1")  # build.json still names roi-x1/tte-0
    assert [r.name for r in datasets(str(root))] == ["roi-x2/tte-0"]
    assert resolve(str(root)) == str(root / "roi-x2" / "tte-0")
