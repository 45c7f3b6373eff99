"""The demo's last words (scripts/demo.sh): its numbers side by side, and what they mean.

Reads only what the demo wrote: each run's report.json and the anticipation report.json.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _pct(v: float) -> str:
    return f"{100 * v:5.1f} %"


def main(out: Path) -> None:
    runs = {name: json.loads((out / "runs" / name / "report.json").read_text()) for name in ("trajectory", "disjoint")}
    traj, disj = runs["trajectory"], runs["disjoint"]
    m = traj["metrics"]
    n = {c: v["support"] for c, v in m["per_class"].items()}
    base = traj["majority_baseline"]
    rows = [("always NLC (the majority baseline)", base),
            (f"trajectory baseline, {traj['config']['epochs']} epochs", traj["metrics"]),
            (f"disjoint two-stream, {disj['config']['epochs']} epochs, width {disj['config']['width']:g}",
             disj["metrics"])]
    say = print
    say("")
    say("Demo finished. What the numbers mean")
    say(f"  Validation split: {m['samples']} windows ({n['NLC']} NLC, {n['LLC']} LLC, {n['RLC']} RLC). "
        "Most hold no lane")
    say("  change, so accuracy flatters a model that always answers NLC. Read balanced accuracy (the")
    say("  mean of the three classes' recall; chance is 33 %) and macro-F1 instead:")
    say("")
    say(f"  {'':<46}{'balanced acc.':>14}{'macro-F1':>10}{'accuracy':>10}")
    for name, r in rows:
        say(f"  {name:<46}{_pct(r['balanced_accuracy']):>14}{_pct(r['macro_f1']):>10}{_pct(r['accuracy']):>10}")
    say("")
    b = base["balanced_accuracy"]
    if traj["metrics"]["balanced_accuracy"] > b + 0.05:
        say("  The trajectory baseline has learnt from the boxes alone how vehicles drift before a lane change.")
    if disj["metrics"]["balanced_accuracy"] <= b + 0.05:
        say("  The two-stream net, a quarter of its width for 4 epochs on ~120 windows, has not learnt yet: it")
        say("  answers NLC like the baseline. It needs more data and epochs (docs/training.md trains it for real).")
    else:
        say("  The two-stream net has started to learn after 4 epochs at a quarter of its width.")
    ant = json.loads((out / "pred" / "anticipation" / "report.json").read_text())["summary"]
    a = ant["anticipation_s"]
    say("")
    say(f"  Predict + anticipation (the baseline on every vehicle at every frame of {', '.join(ant['drives'])}):")
    ahead = f", a median {a['median']:.1f} s before the rear bumper crossed" if a["median"] is not None else ""
    say(f"  {ant['anticipated']} of {ant['events']} lane changes anticipated{ahead} the lane line")
    say(f"  ({ant['wrong_direction']} first predicted in the wrong direction); {ant['false_alarms']} false alarms, "
        f"{ant['false_alarms_per_hour']:.0f} per hour of")
    say("  vehicle time. A short fit with class weights answers 'lane change' often: it catches changes")
    say("  early and raises many false alarms; docs/predict.md reads these figures for a trained model.")
    say("")
    say("Look at:")
    for path, what in (
        ("drives/", "synthetic PREVENTION drives (web layout)"),
        ("shards/", "WebDataset shards + manifest.json per (ROI, TTE)"),
        ("drive.mcap", "a drive for Foxglove (camera, annotations, events)"),
        ("samples.mcap", "20 samples for Foxglove (ROI frames, flow, labels)"),
        ("preview.png", "contact sheet of one lane-change sample"),
        ("runs/*/", "checkpoints (safetensors), metrics.jsonl, report.json, curves.png, confusion.png"),
        ("pred/", "predictions.parquet, r1d1.mcap (drive + predictions), anticipation/ (report, curves)"),
    ):
        say(f"  {out.name}/{path:<14}{what}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "demo"))
