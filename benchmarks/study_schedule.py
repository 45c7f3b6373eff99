"""The anticipation study's wall time on two cores, simulated from measured stage times.

Runs ``anticipation_study.run_study`` with every stage replaced by a sleep of its measured time
(from one or more ``timings.json`` files, the first that has a stage wins), scaled down, so the
real task graph and scheduler decide the order. ``--time cpu`` (the default) takes each stage's CPU
seconds: its work alone on a core, also when the study that measured it shared the machine (each
stage is one thread); ``--time wall`` its wall seconds as measured. Stages of the graph with no timing count as 0 s
and are listed. Prints the simulated wall time (synth, which runs before the graph, added).

    python benchmarks/study_schedule.py docs/studies/seed-54/timings.json [--seed 54] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import anticipation_study as study  # noqa: E402

SCALE = 0.002  # simulated seconds per measured second


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("timings", nargs="+", type=Path)
    ap.add_argument("--seed", type=int, default=0, help="only recorded in the namespace the study sees")
    ap.add_argument("--budget", default="quick", choices=sorted(study.BUDGETS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--time", choices=("cpu", "wall"), default="cpu")
    ap.add_argument("--also", type=lambda s: [x for x in s.split(",") if x], default=[])
    a = ap.parse_args()
    wall: dict[str, float] = {}
    for f in a.timings:
        for k, v in json.loads(f.read_text()).items():
            if isinstance(v, dict):
                wall.setdefault(k, float(v[f"{a.time}_s"]))
    missing: list[str] = []

    def take(*names: str) -> None:
        s = sum(wall.get(n, 0.0) for n in names)
        if not any(n in wall for n in names):
            missing.append(names[0])
        time.sleep(s * SCALE)

    def fit(out, spec, tte, seed, b, st):
        take(f"fit/{spec.name}/tte-{tte}", f"eval/{spec.name}/tte-{tte}")
        return {}

    def anticipate(out, spec, b, heldout, st):
        take(f"predict/{spec.name}", f"anticipation/{spec.name}")
        return {}

    def build(out, root, seed, b, sources, st, extra=(), roi=0):
        take(f"build/{root}")

    study.fit_and_eval, study.anticipate, study.build = fit, anticipate, build
    study.synth = lambda out, seed, b, st: ([], [])
    study.write_study = lambda *args, **kw: {}
    with tempfile.TemporaryDirectory() as tmp:  # the study's timings.json goes there
        ns = argparse.Namespace(seed=a.seed, budget=a.budget, out=tmp, jobs=a.jobs, device="cpu", models=[],
                                also=a.also, anticipate=[], builds=list(study.DEFAULT_BUILDS))
        t0 = time.perf_counter()
        study.run_study(ns)
        graph = (time.perf_counter() - t0) / SCALE
    synth = wall.get("synth", 0.0)
    print(f"simulated wall from stage {a.time} times, {a.jobs} jobs: {(graph + synth) / 60:.1f} min "
          f"(synth {synth / 60:.1f} + stages {graph / 60:.1f}); untimed: {', '.join(missing) or 'none'}")


if __name__ == "__main__":
    main()
