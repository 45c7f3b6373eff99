"""Does video anticipate lane changes earlier than box kinematics? (issue 20)

SYNTHETIC DRIVES, NOT THE PAPER'S NUMBERS. On `lcprep synth` drives the turn indicator starts
3-12 frames before the lateral motion (f0), which comes 15-40 frames before the crossing (fe):
here, and only here, we know that a visual cue precedes the kinematic one.

    .venv/bin/python benchmarks/anticipation_study.py --seed 11 --budget quick --out studies/seed-11

One command, every stage through lcprep's and lctrain's own CLIs (one thread per process, so the
same seed and budget give the same study.json on CPU):

1. ``lcprep synth DIR/drives`` (seeded from S; the generator's cue strengths as they are): the
   budget's build drives plus held-out drives that no model ever sees in training;
2. ``lcprep build`` of the build drives into the build root ``DIR/shards`` (ROI, TTEs, size and
   validation fraction of the budget; tracks split between train and val); with variants of the
   build (``--builds``), one more build root each (``DIR/shards-<variant>``);
3. ``lctrain fit`` of every model of the budget at every TTE into ``DIR/runs/<model>/tte-<T>``
   (up to ``--jobs`` at once), then ``lctrain eval RUN/best.pt DIR/shards --roi R --tte T``:
   study.json's validation figures are that report's;
4. ``lctrain predict`` of the anticipation models (TTE = the budget's anticipation TTE) over the
   held-out drives, then ``lctrain anticipation``: median seconds before fe, recall and false
   alarms per hour of predicted vehicle time, and the recall-against-seconds curve of each;
5. DIR/study.json (the schema of issue 20), DIR/study.md (tables, the plot
   DIR/recall_vs_anticipation.png, wall times) and DIR/timings.json (wall and CPU seconds per
   stage; kept out of study.json, which must not change between identical runs).

A stage whose output exists is not run again, so an interrupted study continues where it stopped
(delete a run folder to retrain it). Models (``--budget`` sets epochs and widths):

    trajectory        the kinematic baseline: the box-trajectory MLP (width 1)
    framepool         a 4-layer 2D CNN on each of the horizon's last 8 frames, max over each half
                      of the clip, then over each cell of a 3x3 grid (--clip-pool grid-halves:
                      where the lit lamp is, and which way the vehicle drifts)
                      at TTE > 0 it starts from its own TTE-0 run (a TTE curriculum: on seed 47
                      framepool from scratch never left the class prior at TTE 20, 0.31; from
                      its TTE-0 weights 0.73); so do framepool-<b> and disjoint-<b>
    fused             framepool + trajectory (lctrain's default --fusion evidence: the MLP's logits
                      plus framepool's evidence for a lane change; the seventh recipe, from the
                      sixth's sum), started from the two runs above at the same TTE (--init-from
                      both: a late fusion of experts) and trained as one model
    framepool-global  framepool with the spatial max over the whole map (--clip-pool global, the
                      first recipe; the anticipation TTE only); the quick budget trains it only
                      with --also framepool-global (below framepool on every seed of 51-55)
    fused-scratch     fused trained from scratch (the first recipe; the anticipation TTE only)
    r2plus1d          R(2+1)D-18 on the same clip (the anticipation TTE only): the full budget's;
                      the quick one trains it only with --also r2plus1d (at eighth width on CPU
                      it stayed at the majority on every seed of 43-55, for 7-8 CPU min a seed)
    disjoint          the paper's disjoint two-stream net (spatial: the last frame; temporal: the
                      last 10 flow fields), quarter width on CPU
    framepool-<b>     framepool on the build variant b (--builds: anchor-last by default, mark-target)
    disjoint-<b>      disjoint on the build variant b: on last-anchored crops the flow holds the
                      vehicle's own lateral motion, the TTE-0 cue
    framepool-jitter3 framepool on `lcprep build --jitter 3` shards (4 positives per event)
    fused-jitter3     fused from framepool-jitter3 and trajectory, on the base shards (the eighth
                      recipe)
    fused-<b>         fused on the build variant b, from framepool-<b> and trajectory (and its
                      anticipation)

Every run uses ``--lr-schedule cosine`` (the seed-43 study, at a constant rate, kept best epochs
that were luck). What the first study (seed 41) tried and dropped from the default list: class weights
(``--class-weights auto``) and a TTE curriculum for the fused model on the first recipe;
``--mark-target`` (no gain). They stay options of ``lctrain fit`` and ``lcprep build``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

# Every stage's process: one thread (the study's determinism, and a fair share of a small machine).
THREADS_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}


@dataclass(frozen=True)
class ModelSpec:
    name: str  # run folder and study.json "model"
    model: str  # lctrain fit --model
    kind: str  # visual | kinematic | fused
    args: tuple[str, ...] = ()
    curriculum: bool = False  # TTE > 0: --init-from this spec's own TTE-0 best.pt (a TTE curriculum)
    build: str = ""  # a build variant's root (shards-<build>), "" for the default build
    only_anticipation_tte: bool = False  # trained at the anticipation TTE alone (a variant of a cheap budget)
    experts: tuple[str, ...] = ()  # fused: --init-from these specs' best.pt at the same TTE


@dataclass(frozen=True)
class Budget:
    drives: int
    heldout: int
    frames: int
    roi: int
    size: int
    ttes: tuple[int, ...]
    anticipation_tte: int
    val_fraction: float
    models: tuple[ModelSpec, ...]
    anticipation_models: tuple[str, ...]
    horizon: int = 20
    predict_stride: int = 1
    extra: dict = field(default_factory=dict)
    optional: tuple[str, ...] = ()  # models trained only when --also names them


# Every model on one schedule (the baseline too): with a constant rate a small clip net's validation
# score swings by 0.1-0.2 between epochs, so which epoch best.pt keeps is luck (seed 43).
COSINE = ("--lr-schedule", "cosine")


def _visual(
    epochs: int, fp_width: float, r3_width: float, r3_epochs: int, fused_epochs: int
) -> dict[str, tuple[str, ...]]:
    common = ("--batch-size", "16", "--clip-frames", "8", *COSINE)
    fp = ("--width", str(fp_width), "--clip-pool", "grid-halves")
    return {
        "framepool": ("--epochs", str(epochs), *common, *fp),
        "r2plus1d": ("--epochs", str(r3_epochs), *common, "--width", str(r3_width)),
        "fused": ("--epochs", str(fused_epochs), *common, *fp, "--fused-visual", "framepool"),
        "fused-scratch": ("--epochs", str(epochs), *common, *fp, "--fused-visual", "framepool"),
    }


def _models(epochs: int, traj_epochs: int, fp_width: float, r3_width: float, r3_epochs: int,
            fused_epochs: int, disjoint: tuple[int, float] = (16, 0.25)) -> tuple[ModelSpec, ...]:
    v = _visual(epochs, fp_width, r3_width, r3_epochs, fused_epochs)
    traj = ("--epochs", str(traj_epochs), "--width", "1", *COSINE)
    # The paper's two-stream net: its temporal stream reads the flow of the horizon's last 10 fields,
    # the motion that decides TTE 0 (seed-7 probe: 0.94 on last-anchored crops, framepool 0.88).
    two = ("--epochs", str(disjoint[0]), "--batch-size", "16", "--width", str(disjoint[1]), *COSINE)
    return (
        ModelSpec("trajectory", "trajectory", "kinematic", traj),
        ModelSpec("framepool", "framepool", "visual", v["framepool"], curriculum=True),
        ModelSpec("disjoint", "disjoint", "visual", two),
        ModelSpec("fused", "fused", "fused", v["fused"], experts=("framepool", "trajectory")),
        ModelSpec("framepool-global", "framepool", "visual", v["framepool"][:-2] + ("--clip-pool", "global"),
                  only_anticipation_tte=True),
        ModelSpec("fused-scratch", "fused", "fused", v["fused-scratch"], only_anticipation_tte=True),
        ModelSpec("r2plus1d", "r2plus1d", "visual", v["r2plus1d"], only_anticipation_tte=True),
    )


BUDGETS = {
    # 2-core CPU, one thread per process, two processes at once: <= 45 min with nothing else running.
    # 24 epochs for the clip nets: on seed 45 framepool was still climbing at 12 (0.49; 0.62 at 24).
    # Two ablations only on request (--also): the large worlds (seeds 54, 55: 92-97 CPU min) need
    # their 11-13 CPU min to fit 45 minutes on two cores. R(2+1)D-18 at this width never left the
    # majority; framepool-global stayed below framepool by 0.03-0.34 on every seed of 51-55.
    "quick": Budget(drives=6, heldout=1, frames=1200, roi=1, size=112, ttes=(0, 20), anticipation_tte=20,
                    val_fraction=0.33, models=_models(24, 30, 0.5, 0.125, 8, 6),
                    anticipation_models=("trajectory", "framepool", "fused"),
                    optional=("r2plus1d", "framepool-global")),
    # The script itself end to end in minutes (numbers meaningless): tiny drives, one epoch.
    "smoke": Budget(drives=2, heldout=1, frames=300, roi=1, size=56, ttes=(0, 20), anticipation_tte=20,
                    val_fraction=0.5, models=_models(1, 1, 0.125, 0.125, 1, 1, (1, 0.125)),
                    anticipation_models=("trajectory", "framepool", "fused")),
    # A GPU: more drives, TTE 10 too, full-width R(2+1)D, longer schedules.
    "full": Budget(drives=16, heldout=4, frames=1200, roi=1, size=112, ttes=(0, 10, 20), anticipation_tte=20,
                   val_fraction=0.33, models=_models(30, 60, 1.0, 1.0, 30, 10, (30, 1.0)),
                   anticipation_models=("trajectory", "framepool", "r2plus1d", "fused", "fused-scratch")),
}


DEFAULT_BUILDS = ["anchor-last", "anchor-last-x2", "jitter3"]


class Stage:
    """Runs one CLI command as a child process (one thread) and records its wall and CPU time."""

    def __init__(self, timings: dict, log_dir: Path, device: str):
        self.timings, self.log_dir, self.device = timings, log_dir, device

    def run(self, name: str, cmd: list[str]) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = self.log_dir / (name.replace("/", "_") + ".log")
        t0 = time.perf_counter()
        env = os.environ | THREADS_ENV
        with open(log, "wb") as fh:
            # A session of its own: on a shared machine with autogrouped scheduling each stage
            # then gets a group's share of the CPU rather than splitting the study's one.
            proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, start_new_session=True)
            _, status, usage = os.wait4(proc.pid, 0)
        rc = os.waitstatus_to_exitcode(status)
        if rc != 0:
            tail = log.read_text(errors="replace").strip().splitlines()[-3:]
            raise SystemExit(f"anticipation_study: {name} failed (exit {rc}): {' | '.join(tail)} (log {log})")
        self.timings[name] = {"wall_s": round(time.perf_counter() - t0, 1),
                              "cpu_s": round(usage.ru_utime + usage.ru_stime, 1),
                              "load_avg_1m": round(os.getloadavg()[0], 2)}


def _bin(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def _drive_dirs(root: Path, first: int, count: int) -> list[Path]:
    return [root / "RECORD1" / f"DRIVE{d}" for d in range(first, first + count)]


def synth(out: Path, seed: int, b: Budget, st: Stage) -> tuple[list[Path], list[Path]]:
    drives = out / "drives"
    n = b.drives + b.heldout
    # synth writes drives in order, each whole: the last one's labels mean all are there.
    if not (drives / "RECORD1" / f"DRIVE{n}" / "processed_data" / "detection_camera1" / "lane_changes.txt").exists():
        st.run("synth", [_bin("lcprep"), "synth", str(drives), "--records", "1", "--drives", str(n),
                         "--frames", str(b.frames), "--seed", str(seed), "--quiet", "--overwrite"])
    return _drive_dirs(drives, 1, b.drives), _drive_dirs(drives, b.drives + 1, b.heldout)


def build(out: Path, root: str, seed: int, b: Budget, sources: list[Path], st: Stage,
          extra: tuple[str, ...] = (), roi: int = 0) -> Path:
    shards = out / root
    if not (shards / "build.json").exists():
        st.run(f"build/{root}", [
            _bin("lcprep"), "build", *map(str, sources), "--out", str(shards), "--roi", f"x{roi or b.roi}",
            "--tte", ",".join(map(str, b.ttes)), "--horizon", str(b.horizon), "--size", str(b.size),
            "--val-fraction", str(b.val_fraction), "--seed", str(seed), "--workers", "2", "--overwrite", *extra])
    return shards


def fit_and_eval(out: Path, spec: ModelSpec, tte: int, seed: int, b: Budget, st: Stage) -> dict:
    shards = out / ("shards" if not spec.build else f"shards-{spec.build}")
    roi = roi_of(spec, b)
    run = out / "runs" / spec.name / f"tte-{tte}"
    rel = run.relative_to(out).as_posix()
    if not (run / "report.json").exists():
        args = list(spec.args)
        if spec.curriculum and tte > 0:
            args += ["--init-from", str(out / "runs" / spec.name / "tte-0" / "best.pt")]
        for e in spec.experts:
            args += ["--init-from", str(out / "runs" / e / f"tte-{tte}" / "best.pt")]
        if (run / "last.pt").exists():
            args.append("--resume")
        st.run(f"fit/{spec.name}/tte-{tte}", [
            _bin("lctrain"), "fit", str(shards), "--roi", f"x{roi}", "--tte", str(tte), "--model", spec.model,
            "--horizon", str(b.horizon), "--out", str(run), "--seed", str(seed), "--workers", "0", "--quiet",
            "--device", st.device, "--decoded-cache", str(out / "cache"), *args])
    ev = run / "eval-val"
    judged = out / "shards" if spec.build and BUILD_VARIANTS[spec.build].same_crops else shards
    if not (ev / "report.json").exists():
        st.run(f"eval/{spec.name}/tte-{tte}", [
            _bin("lctrain"), "eval", str(run / "best.pt"), str(judged), "--roi", f"x{roi}", "--tte", str(tte),
            "--out", str(ev), "--workers", "0", "--quiet", "--device", st.device])
    rep = json.loads((ev / "report.json").read_text())
    m = rep["metrics"]
    return {"model": spec.name, "kind": spec.kind, "roi": f"x{roi}", "tte": tte, "horizon": b.horizon,
            "split": rep.get("split", "val"), "n": int(m["samples"]), "accuracy": m["accuracy"],
            "balanced_accuracy": m["balanced_accuracy"], "macro_f1": m["macro_f1"], "run": rel,
            "_majority": rep["majority_baseline"], "_epoch": rep.get("epoch")}


def anticipate(out: Path, spec: ModelSpec, b: Budget, heldout: list[Path], st: Stage) -> dict:
    run = out / "runs" / spec.name / f"tte-{b.anticipation_tte}"
    pred, ant = run / "predict", run / "anticipation"
    if not (pred / "predictions.parquet").exists():
        st.run(f"predict/{spec.name}", [
            _bin("lctrain"), "predict", str(run / "best.pt"), *map(str, heldout), "--out", str(pred), "--no-mcap",
            "--stride", str(b.predict_stride), "--workers", "1", "--threads", "1", "--quiet", "--device", st.device])
    if not (ant / "report.json").exists():
        st.run(f"anticipation/{spec.name}", [_bin("lctrain"), "anticipation", str(pred), *map(str, heldout),
                                             "--out", str(ant)])
    rep = json.loads((ant / "report.json").read_text())
    s = rep["summary"]
    return {"model": spec.name, "kind": spec.kind, "median_anticipation_s": s["anticipation_s"]["median"],
            "recall": s["recall"], "false_alarms_per_hour": s["false_alarms_per_hour"],
            "run": run.relative_to(out).as_posix(), "_summary": s,
            "_curve": rep["curves"]["recall_vs_anticipation_s"],
            "_thresholds": rep["curves"]["false_alarms_vs_threshold"]}


@dataclass
class Task:
    """One stage of the study; runs once everything in ``needs`` has finished."""

    name: str
    run: Callable[[], None]
    needs: tuple[str, ...] = ()
    cost: float = 1.0  # estimated CPU seconds (only the ratios matter)


# CPU seconds per epoch of each model at the quick budget (seed 54, the largest world seen; fit with
# its eval), and the windows of a build variant relative to the base build: the scheduler's cost
# estimates. Only their ratios matter, and only to start the longest chain first.
EPOCH_S = {"trajectory": 1.0, "framepool": 12.5, "fused": 12.0, "disjoint": 12.0, "r2plus1d": 56.0}
BUILD_WINDOWS = {"jitter3": 1.7}
BUILD_S, ANTICIPATE_S = 100.0, 70.0


def fit_cost(spec: ModelSpec) -> float:
    args = list(spec.args)
    epochs = int(args[args.index("--epochs") + 1]) if "--epochs" in args else 1
    return epochs * EPOCH_S.get(spec.model, 12.0) * BUILD_WINDOWS.get(spec.build, 1.0) + 8.0


def schedule(tasks: list[Task], jobs: int, after_each: Callable[[], None]) -> None:
    """Run tasks on ``jobs`` threads (each task one child process), the ready task with the longest
    chain of estimated cost ahead of it (itself and what waits on it) first, ties in list order
    (the order of importance). A long chain listed late (the jitter3 clip net at TTE 0, then at
    TTE 20, then its fused model and its predict, ~25 min of one core on seed 54) otherwise starts
    last and runs alone: seed 54 took 54 min with each prerequisite ranked as its most important
    dependent, the jitter3 chain starting 34 min in."""
    order = {t.name: i for i, t in enumerate(tasks)}
    cost = {t.name: t.cost for t in tasks}
    dependents: dict[str, list[str]] = {t.name: [] for t in tasks}
    for t in tasks:
        for n in t.needs:
            if n in dependents:
                dependents[n].append(t.name)
    chain: dict[str, float] = {}

    def ahead(name: str) -> float:
        if name not in chain:
            chain[name] = cost[name] + max((ahead(d) for d in dependents[name]), default=0.0)
        return chain[name]

    done: set[str] = set()
    pending = sorted(tasks, key=lambda t: (-ahead(t.name), order[t.name]))
    lock = threading.Condition()
    failed: list[BaseException] = []
    running = [0]

    def worker() -> None:
        while True:
            with lock:
                while True:
                    if failed or not pending:
                        return
                    ready = next((t for t in pending if set(t.needs) <= done), None)
                    if ready is not None:
                        pending.remove(ready)
                        running[0] += 1
                        break
                    if running[0] == 0:  # what is left waits on something that will never run
                        failed.append(SystemExit(f"anticipation_study: cannot run {[t.name for t in pending]}"))
                        lock.notify_all()
                        return
                    lock.wait()
            try:
                ready.run()
            except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
                with lock:
                    running[0] -= 1
                    failed.append(exc)
                    lock.notify_all()
                return
            with lock:
                done.add(ready.name)
                running[0] -= 1
                after_each()
                lock.notify_all()

    threads = [threading.Thread(target=worker) for _ in range(max(1, jobs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failed:
        raise failed[0]


def run_study(a: argparse.Namespace) -> dict:
    b = BUDGETS[a.budget]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    timings_file = out / "timings.json"
    timings: dict = json.loads(timings_file.read_text()) if timings_file.exists() else {}
    st = Stage(timings, out / "logs", a.device)
    t_start = time.perf_counter()
    build_drives, heldout = synth(out, a.seed, b, st)
    specs = [s for s in b.models if s.name not in b.optional or s.name in a.also]
    base = next(s for s in b.models if s.name == "framepool")
    fused = next(s for s in b.models if s.name == "fused")
    two = next(s for s in b.models if s.name == "disjoint")
    for v in a.builds:  # the variant's nets on its shards (fused from framepool-<v> and the trajectory run)
        variant = {"framepool": ModelSpec(f"framepool-{v}", "framepool", "visual", base.args, build=v, curriculum=True),
                   "disjoint": ModelSpec(f"disjoint-{v}", "disjoint", "visual", two.args, build=v, curriculum=True),
                   "fused": ModelSpec(f"fused-{v}", "fused", "fused", fused.args,
                                      build=None if BUILD_VARIANTS[v].same_crops else v,
                                      experts=(f"framepool-{v}", "trajectory"))}
        specs += [variant[m] for m in BUILD_VARIANTS[v].models]
    if a.models:  # with the experts a chosen fused run starts from
        keep = set(a.models) | {"trajectory"} | {e for s in specs if s.name in a.models for e in s.experts}
        specs = [s for s in specs if s.name in keep]
    order = [s.name for s in specs]
    results: dict[tuple[str, int], dict] = {}
    antic: dict[str, dict] = {}
    ant_names = [s.name for s in specs if s.name in b.anticipation_models or s.name in a.anticipate
                 or s.name in (f"fused-{v}" for v in a.builds if "fused" in BUILD_VARIANTS[v].models)]

    def fit_task(spec: ModelSpec, tte: int) -> Task:
        needs = ["build/" + (f"shards-{spec.build}" if spec.build else "shards")]
        if spec.build and BUILD_VARIANTS[spec.build].same_crops:
            needs.append("build/shards")  # where it is judged
        if spec.curriculum and tte > 0:
            needs.append(f"fit/{spec.name}/0")
        needs += [f"fit/{e}/{tte}" for e in spec.experts]

        def go() -> None:
            results[(spec.name, tte)] = fit_and_eval(out, spec, tte, a.seed, b, st)
        return Task(f"fit/{spec.name}/{tte}", go, tuple(needs), fit_cost(spec))

    def ant_task(spec: ModelSpec) -> Task:
        def go() -> None:
            antic[spec.name] = anticipate(out, spec, b, heldout, st)
        return Task(f"anticipation/{spec.name}", go, (f"fit/{spec.name}/{b.anticipation_tte}",), ANTICIPATE_S)

    def build_task(root: str, flags: tuple[str, ...], roi: int = 0) -> Task:
        return Task(f"build/{root}", lambda: build(out, root, a.seed, b, build_drives, st, flags, roi),
                    cost=BUILD_S)

    # In order of importance (schedule() starts the first ready task first).
    hi = b.anticipation_tte
    tasks = [build_task("shards", ())]
    runs = [(s, t) for s in specs for t in b.ttes
            if not (s.only_anticipation_tte and t != b.anticipation_tte)]
    key_runs = [r for r in runs if r[0].name in ("trajectory", "fused", "framepool")]
    tasks += [fit_task(s, t) for s, t in sorted(key_runs, key=lambda r: (r[1] != hi, order.index(r[0].name)))]
    tasks += [ant_task(s) for s in specs if s.name in ant_names and s.name in ("trajectory", "fused")]
    tasks += [build_task(f"shards-{v}", BUILD_VARIANTS[v].flags, BUILD_VARIANTS[v].roi) for v in a.builds]
    # Then the other runs at the anticipation TTE, their anticipation, the other TTEs, and last the
    # costly R(2+1)D (at the quick widths ~7x the CPU of a framepool step).
    rest = [r for r in runs if r not in key_runs]
    r3 = [r for r in rest if r[0].model == "r2plus1d"]
    rest = [r for r in rest if r not in r3]
    tasks += [fit_task(s, t) for s, t in rest if t == hi]
    tasks += [ant_task(s) for s in specs if s.name in ant_names and s.name not in ("trajectory", "fused")
              and s.model != "r2plus1d"]
    tasks += [fit_task(s, t) for s, t in rest if t != hi]
    tasks += [fit_task(s, t) for s, t in sorted(r3, key=lambda r: r[1] != hi)]
    tasks += [ant_task(s) for s in specs if s.name in ant_names and s.model == "r2plus1d"]
    state: dict = {}

    def write() -> None:
        timings["total_wall_s_this_invocation"] = round(time.perf_counter() - t_start, 1)
        timings_file.write_text(json.dumps(timings, indent=1, sort_keys=True) + "\n")
        state["study"] = write_study(out, a, b, specs, results, antic, timings, complete=False)

    schedule(tasks, a.jobs, write)
    timings["total_wall_s_this_invocation"] = round(time.perf_counter() - t_start, 1)
    timings_file.write_text(json.dumps(timings, indent=1, sort_keys=True) + "\n")
    return write_study(out, a, b, specs, results, antic, timings, complete=True)


def write_study(out: Path, a: argparse.Namespace, b: Budget, specs: list[ModelSpec], results: dict, antic: dict,
                timings: dict, complete: bool) -> dict:
    """study.json, study.md and the plot from what has finished so far (rewritten after every task)."""
    order = [s.name for s in specs]
    rows = [results[k] for k in sorted(results, key=lambda k: (k[1], order.index(k[0])))]
    ants = [antic[n] for n in order if n in antic]
    majority = []
    for tte in b.ttes:
        r = next((x for x in rows if x["tte"] == tte), None)
        if r is None:
            continue
        mb = r["_majority"]
        majority.append({"model": f"majority ({mb['class']})", "kind": "majority", "roi": r["roi"], "tte": tte,
                         "horizon": r["horizon"], "split": r["split"], "n": r["n"], "accuracy": mb["accuracy"],
                         "balanced_accuracy": mb["balanced_accuracy"], "macro_f1": mb["macro_f1"], "run": r["run"]})
    study = {"seed": a.seed, "budget": a.budget, "shards": "shards",
             "results": [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows + majority],
             "anticipation": [{k: v for k, v in r.items() if not k.startswith("_")} for r in ants],
             "targets": targets(rows, ants, b), "operating_points": operating_points(ants)}
    if not complete:
        study["incomplete"] = True  # absent once every stage has run
    _atomic_text(out / "study.json", json.dumps(study, indent=1, sort_keys=True) + "\n")
    if ants:
        plot(ants, out / "recall_vs_anticipation.png")
    _atomic_text(out / "study.md", markdown(study, rows, majority, ants, b, a, timings, out))
    return study


def _atomic_text(path: Path, text: str) -> None:
    from lcprep.io import atomic_write_bytes

    atomic_write_bytes(path, text.encode(), durable=False)


@dataclass(frozen=True)
class BuildVariant:
    flags: tuple[str, ...]  # lcprep build flags
    models: tuple[str, ...]  # the nets trained on it: framepool-<v>, disjoint-<v>, fused-<v>
    roi: int = 0  # its ROI scale (0: the budget's)
    # The variant changes only which windows are built, not the crops: its nets are judged on the
    # base shards' validation windows (the study's own), and fused-<v> also trains there
    same_crops: bool = False


BUILD_VARIANTS = {  # lcprep build flags of issue 20 item 3 (Liang, Wang & Bhalerao's inputs)
    "mark-target": BuildVariant(("--mark-target",), ("framepool", "fused")),
    "anchor-last": BuildVariant(("--roi-anchor", "last"), ("framepool", "fused")),
    # The TTE-0 recipe (seed-7 probe): the flow of last-anchored crops with some context around the
    # vehicle, x2 (disjoint 0.94 at x2 against 0.89 at x1; framepool 0.89 and 0.88).
    "anchor-last-x2": BuildVariant(("--roi-anchor", "last"), ("disjoint",), roi=2),
    # The clip expert of the eighth recipe: --jitter 3 gives it 4 positives per event (windows ending
    # 0-3 frames earlier, the same lamp), and it reads a visible lit lamp more often (seeds 48-50:
    # 0.96, 0.93, 0.71 of them against 0.83, 0.82, 0.66); the MLP stays on the exact windows
    # (trained on jittered ones it over-calls lane changes: 0.657 against 0.735 on seed 48).
    "jitter3": BuildVariant(("--jitter", "3"), ("framepool", "fused"), same_crops=True),
}


def roi_of(spec: ModelSpec, b: Budget) -> int:
    return (BUILD_VARIANTS[spec.build].roi if spec.build else 0) or b.roi


def _best(rows: list[dict], tte: int, kinds: tuple[str, ...]) -> dict | None:
    got = [r for r in rows if r["tte"] == tte and r["kind"] in kinds]
    return max(got, key=lambda r: r["macro_f1"]) if got else None


def targets(rows: list[dict], antic: list[dict], b: Budget) -> dict:
    """Issue 20's three targets, checked on this study's own numbers."""
    t = {}
    hi = max(b.ttes)
    vis = _best(rows, hi, ("visual", "fused"))
    kin = _best(rows, hi, ("kinematic",))
    if vis and kin:
        t[f"tte{hi}_visual_or_fused"] = {
            "best": vis["model"], "macro_f1": vis["macro_f1"], "kinematic_macro_f1": kin["macro_f1"],
            "met": vis["macro_f1"] >= 0.60 and vis["macro_f1"] >= kin["macro_f1"] + 0.05}
    v0 = _best(rows, 0, ("visual",))
    if v0:
        t["tte0_visual"] = {"best": v0["model"], "macro_f1": v0["macro_f1"], "met": v0["macro_f1"] >= 0.85}
    base = next((r for r in antic if r["kind"] == "kinematic"), None)
    video = [r for r in antic if r["kind"] in ("visual", "fused") and r["median_anticipation_s"] is not None]
    if base and not video and any(r["kind"] in ("visual", "fused") for r in antic):
        t["anticipation"] = {"best": None, "note": "no video model anticipated any lane change", "met": False}
    if base and video:
        fa = base["false_alarms_per_hour"] or 0.0
        ok = [r for r in video if (r["false_alarms_per_hour"] or 0.0) <= fa]
        best = max(ok or video, key=lambda r: r["median_anticipation_s"])
        t["anticipation"] = {
            "best": best["model"], "median_anticipation_s": best["median_anticipation_s"],
            "false_alarms_per_hour": best["false_alarms_per_hour"],
            "kinematic_median_anticipation_s": base["median_anticipation_s"],
            "kinematic_false_alarms_per_hour": base["false_alarms_per_hour"],
            "met": bool(ok) and base["median_anticipation_s"] is not None
            and best["median_anticipation_s"] > base["median_anticipation_s"]}
    return t


def operating_points(antic: list[dict]) -> list[dict]:
    """Each anticipation model at the kinematic baseline's false-alarm rate (its argmax rule's): the
    earliest median among the model's argmax rule and its thresholds 0.05-0.95 within that rate,
    the baseline too. The thresholds are chosen on the held-out drive itself, for every model alike:
    a comparison of operating curves, not of a rule one could deploy, and not the target's test."""
    from lctrain.anticipation.score import earliest_within

    base = next((r for r in antic if r["kind"] == "kinematic"), None)
    if base is None or base["false_alarms_per_hour"] is None:
        return []
    rate = base["false_alarms_per_hour"]
    out = []
    for r in antic:
        p = earliest_within(r["_summary"], r["_thresholds"], rate)
        out.append({"model": r["model"], "kind": r["kind"], "false_alarms_per_hour_at_most": rate,
                    **({"threshold": None, "false_alarms_per_hour": None, "recall": None, "median_anticipation_s": None}
                       if p is None else p)})
    return out


def plot(antic: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for r in antic:
        pts = r["_curve"]
        ax.step([p["anticipation_s"] for p in pts], [p["recall"] or 0.0 for p in pts], where="post",
                label=f"{r['model']} ({r['kind']})")
    ax.set_xlabel("seconds before the crossing (fe)")
    ax.set_ylabel("recall: events anticipated at least t s ahead")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("held-out drives: recall against anticipation time")
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)


def _f(x, d: int = 3) -> str:
    return "–" if x is None else f"{x:.{d}f}"


def _options(a: argparse.Namespace) -> str:
    """The study's command-line options that decide its figures (the defaults left out)."""
    opts = [f"--seed {a.seed}", f"--budget {a.budget}"]
    for flag in ("models", "also", "anticipate"):
        if getattr(a, flag):
            opts.append(f"--{flag} {','.join(getattr(a, flag))}")
    if a.builds != DEFAULT_BUILDS:
        opts.append(f"--builds {','.join(a.builds) or chr(39) * 2}")
    return " ".join(opts)


def markdown(study: dict, rows: list[dict], majority: list[dict], antic: list[dict], b: Budget,
             a: argparse.Namespace, timings: dict, out: Path) -> str:
    lines = [f"# Anticipation study: seed {a.seed}, budget {a.budget}", "",
             "**Synthetic drives, not the paper's numbers.** Written by `benchmarks/anticipation_study.py "
             f"{_options(a)}`.", "",
             f"Data: {b.drives} build drives + {b.heldout} held-out drive(s) × {b.frames} frames (`lcprep synth "
             f"--seed {a.seed}`), ROI x{b.roi}, {b.size} px, horizon {b.horizon}, TTE {', '.join(map(str, b.ttes))}, "
             f"{b.val_fraction:.0%} of the tracks for validation.", "",
             "## Validation (`lctrain eval RUN/best.pt shards --roi R --tte T`)", "",
             "| model | kind | TTE | n | accuracy | balanced acc. | macro-F1 | best epoch | run |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows + majority, key=lambda r: r["tte"]):
        lines.append(f"| {r['model']} | {r['kind']} | {r['tte']} | {r['n']} | {_f(r['accuracy'])} | "
                     f"{_f(r['balanced_accuracy'])} | {_f(r['macro_f1'])} | {r.get('_epoch', '')} | {r['run']} |")
    lines += ["", f"## Whole-drive anticipation (held-out drives, TTE-{b.anticipation_tte} models, `lctrain predict` "
              "+ `lctrain anticipation`, argmax rule, lookahead 4 s)", "",
              "| model | kind | events | recall | median s before fe (q1–q3) | false alarms / h | wrong "
              "direction | run |",
              "|---|---|---|---|---|---|---|---|"]
    for r in antic:
        s = r["_summary"]
        q = s["anticipation_s"]
        lines.append(f"| {r['model']} | {r['kind']} | {s['events']} | {_f(r['recall'])} | {_f(q['median'], 2)} "
                     f"({_f(q['q1'], 2)}–{_f(q['q3'], 2)}) | {_f(r['false_alarms_per_hour'], 1)} | "
                     f"{s['wrong_direction']} | {r['run']} |")
    lines += ["", "![recall against seconds before the crossing](recall_vs_anticipation.png)", ""]
    if study["operating_points"]:
        lines += [f"### At the kinematic baseline's false-alarm rate "
                  f"({_f(study['operating_points'][0]['false_alarms_per_hour_at_most'], 1)} / h)", "",
                  "Each model's earliest median among its argmax rule and the thresholds 0.05-0.95 that stay "
                  "within that rate. The thresholds are picked on the held-out drive for every model alike: a "
                  "comparison of operating curves, not a deployable rule and not the target's test.", "",
                  "| model | kind | rule | recall | median s before fe | false alarms / h |",
                  "|---|---|---|---|---|---|"]
        for p in study["operating_points"]:
            rule = "argmax" if p["threshold"] is None and p["recall"] is not None else (
                "none within the rate" if p["threshold"] is None else f"p >= {p['threshold']:g}")
            lines.append(f"| {p['model']} | {p['kind']} | {rule} | {_f(p['recall'])} | "
                         f"{_f(p['median_anticipation_s'], 2)} | {_f(p['false_alarms_per_hour'], 1)} |")
        lines.append("")
    lines += ["## Targets", ""]
    for k, v in study["targets"].items():
        lines.append(f"- {k}: {'MET' if v['met'] else 'NOT MET'} — " + ", ".join(
            f"{kk} {_f(vv) if isinstance(vv, float) else vv}" for kk, vv in v.items() if kk != "met"))
    lines += ["", "## Wall and CPU time per stage (this machine; not in study.json)", "",
              "| stage | wall s | CPU s | load (1 min) at end |", "|---|---|---|---|"]
    for k, v in sorted(timings.items()):
        if isinstance(v, dict):
            lines.append(f"| {k} | {v['wall_s']} | {v['cpu_s']} | {v['load_avg_1m']} |")
    lines.append(f"\nTotal wall time of the last invocation: {timings.get('total_wall_s_this_invocation')} s "
                 f"(`--jobs {a.jobs}`).")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--budget", choices=sorted(BUDGETS), default="quick")
    ap.add_argument("--out", required=True, help="study folder: drives/, shards/, runs/, study.md, study.json")
    ap.add_argument("--jobs", type=int, default=2, help="processes at once (each one thread)")
    ap.add_argument("--device", default="cpu", help="lctrain --device of every run (cpu for the quick budget)")
    ap.add_argument("--models", type=lambda s: [x for x in s.split(",") if x], default=[],
                    help="only these model names (default: the budget's)")
    ap.add_argument("--also", type=lambda s: [x for x in s.split(",") if x], default=[],
                    help="also train these models that the budget leaves out (quick: r2plus1d, framepool-global)")
    ap.add_argument("--anticipate", type=lambda s: [x for x in s.split(",") if x], default=[],
                    help="also run predict + anticipation for these model names")
    ap.add_argument("--builds", type=lambda s: [x for x in s.split(",") if x],
                    default=list(DEFAULT_BUILDS),
                    help=f"build variants ({', '.join(BUILD_VARIANTS)}; default anchor-last,anchor-last-x2,jitter3; "
                         "'' for none), each with its nets (BUILD_VARIANTS) at every TTE")
    a = ap.parse_args()
    unknown = sorted(set(a.builds) - set(BUILD_VARIANTS))
    if unknown:
        ap.error(f"unknown build variants {unknown}")
    extra = sorted(set(a.also) - set(BUDGETS[a.budget].optional))
    if extra:
        ap.error(f"--also {extra}: the {a.budget} budget trains them already or has no such model")
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    study = run_study(a)
    print(json.dumps(study["targets"], indent=1))


if __name__ == "__main__":
    main()
