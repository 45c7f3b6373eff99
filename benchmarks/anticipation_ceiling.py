"""How much of TTE 20 can video add? Ground truth of the synthetic drives against a study's models.

SYNTHETIC DRIVES ONLY. The study's drives are replanned from their seed (``lcprep.synth.plan_drive``
gives the same plan the generator drew), so for every validation window we know whether the
target's turn indicator is lit in the clip a clip net sees (the horizon's last ``--clip`` frames),
and whether that lit lamp is *visible*: on screen and not behind a nearer vehicle's silhouette
(the synthetic detector reports every planned vehicle, hidden or not, so the box trajectory is
known even where no camera could see the lamp).

    .venv/bin/python benchmarks/anticipation_ceiling.py studies/seed-48 studies/seed-49

For each study (a folder written by anticipation_study.py, with its runs' ``eval-val``) it prints:

- the share of lane-change windows with a lit lamp, and with a visible lit lamp;
- two reference rules: a perfect reader of visible lamps alone, and the same on top of the MLP
  (the MLP's call where it calls a lane change, else the visible lamp's side): what a video model
  that reads every visible lamp could add to the kinematics;
- each model's macro-F1 and its lane-change recall with and without a visible lit lamp;
- the join of two trained experts (framepool or framepool-<variant>, and trajectory) without any
  training, by the two ``lctrain fit --fusion`` rules: ``sum`` (log-probabilities added) and
  ``evidence`` (the MLP's plus the clip net's margin over NLC where positive).
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

import cv2
import numpy as np

from lcprep.synth import SynthConfig, plan_drive
from lcprep.synth.detect import detect, vehicle_outlines
from lcprep.synth.render import lamp_boxes

CLASSES = ("p_NLC", "p_LLC", "p_RLC")
KEY = re.compile(r"r(\d+)d(\d+)-v(\d+)-(?:e\d+|en)-f(\d+)$")


def macro_f1(y: np.ndarray, p: np.ndarray) -> float:
    out = []
    for c in range(3):
        tp = int(((p == c) & (y == c)).sum())
        wrong = int(((p == c) & (y != c)).sum()) + int(((p != c) & (y == c)).sum())
        out.append(0.0 if tp == 0 else 2 * tp / (2 * tp + wrong))
    return float(np.mean(out))


def read_predictions(path: Path) -> dict[str, tuple[int, np.ndarray]]:
    """key -> (label, log-probabilities) of an ``lctrain eval`` predictions.csv."""
    with open(path, newline="") as fh:
        return {r["key"]: (int(r["label"]), np.log(np.array([float(r[c]) for c in CLASSES]) + 1e-7))
                for r in csv.DictReader(fh)}


class Lamps:
    """Lit and visible-lit frames of a window's clip, per side, from the replanned drives."""

    def __init__(self, study: Path, seed: int, clip: int):
        raw = json.loads(next((study / "drives").glob("RECORD*/DRIVE*/synth.json")).read_text())["config"]
        self.cfg = SynthConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})
        self.seed, self.clip = seed, clip
        self.drives: dict[tuple[int, int], tuple] = {}
        self.scene: dict[tuple[int, int, int], list] = {}

    def _drive(self, record: int, drive: int):
        if (record, drive) not in self.drives:
            scn = plan_drive(self.seed, record, drive, self.cfg)
            by_index = {v.index: v for v in scn.vehicles}
            self.drives[(record, drive)] = scn, {t: by_index[i] for t, i in detect(scn).track_vehicle.items()}
        return self.drives[(record, drive)]

    def _others(self, record: int, drive: int, frame: int) -> list:
        """(vehicle, distance, silhouette) of every vehicle on screen at ``frame``."""
        key = (record, drive, frame)
        if key not in self.scene:
            scn, _ = self._drive(record, drive)
            t = np.array([frame])
            self.scene[key] = [(v, float(v.z(t, scn.fps)[0]), vehicle_outlines(scn, v, t)[0].astype(np.float32))
                               for v in scn.vehicles if max(v.first, 0) <= frame <= min(v.last, scn.n_frames - 1)]
        return self.scene[key]

    def __call__(self, key: str) -> tuple[int, int]:
        """(lit side, visible lit side) of the window: 1 left (LLC), 2 right (RLC), 0 none."""
        record, drive, track, last = map(int, KEY.match(key).groups())
        scn, vehicles = self._drive(record, drive)
        v = vehicles[track]
        frames = np.arange(last - self.clip + 1, last + 1)
        left, right = v.indicators(frames, scn.fps)
        lit, seen = [0, 0], [0, 0]
        for i, f in enumerate(frames.tolist()):
            for side, on in ((0, left[i]), (1, right[i])):
                if not on:
                    continue
                lit[side] += 1
                u0, v0, u1, v1 = lamp_boxes(scn, v, f)["ind_l" if side == 0 else "ind_r"]
                cu, cv = (u0 + u1) / 2, (v0 + v1) / 2
                if not (0 <= cu < scn.camera.width and 0 <= cv < scn.camera.height):
                    continue
                z = float(v.z(np.array([f]), scn.fps)[0])
                hidden = any(zz < z and cv2.pointPolygonTest(hull, (float(cu), float(cv)), False) >= 0
                             for other, zz, hull in self._others(record, drive, f) if other is not v)
                seen[side] += not hidden

        def side(counts: list[int]) -> int:
            return 1 if counts[0] else 2 if counts[1] else 0
        return side(lit), side(seen)


def study_report(study: Path, tte: int, clip: int) -> list[str]:
    meta = json.loads((study / "study.json").read_text())
    runs = study / "runs"
    traj = read_predictions(runs / "trajectory" / f"tte-{tte}" / "eval-val" / "predictions.csv")
    keys = sorted(traj)
    y = np.array([traj[k][0] for k in keys])
    t = np.stack([traj[k][1] for k in keys])
    lamps = Lamps(study, int(meta["seed"]), clip)
    lit, seen = map(np.array, zip(*(lamps(k) for k in keys), strict=True))
    lc = y > 0
    mlp = t.argmax(1)
    lines = [f"### {study.name} (seed {meta['seed']}), TTE {tte}, {len(y)} validation windows, "
             f"{int(lc.sum())} lane changes",
             "",
             f"- lane-change windows with the lamp lit in the last {clip} frames: {lit[lc].astype(bool).mean():.2f}; "
             f"lit and visible: {seen[lc].astype(bool).mean():.2f}; NLC windows with a visible lit lamp: "
             f"{int(seen[~lc].astype(bool).sum())} of {int((~lc).sum())}",
             f"- reference rules: visible lamp alone {macro_f1(y, seen):.3f}; MLP {macro_f1(y, mlp):.3f}; "
             f"MLP, else the visible lamp {macro_f1(y, np.where(mlp > 0, mlp, seen)):.3f}",
             "",
             "| model | macro-F1 | LC recall, visible lit lamp | LC recall, none | NLC with a visible lamp called LC |",
             "|---|---:|---:|---:|---:|"]
    with_lamp, without = lc & (seen > 0), lc & (seen == 0)
    nlc_lamp = ~lc & (seen > 0)
    for run in sorted(p.parent.parent.name for p in runs.glob(f"*/tte-{tte}/eval-val")):
        pred = read_predictions(runs / run / f"tte-{tte}" / "eval-val" / "predictions.csv")
        if sorted(pred) != keys:
            continue  # another build variant's validation windows (another ROI scale)
        p = np.array([pred[k][1].argmax() for k in keys])
        lines.append(f"| {run} | {macro_f1(y, p):.3f} | {np.mean(p[with_lamp] == y[with_lamp]):.2f} "
                     f"| {np.mean(p[without] == y[without]):.2f} "
                     f"| {int((p[nlc_lamp] > 0).sum())} of {int(nlc_lamp.sum())} |")
    lines += ["", "| experts joined without training | sum | evidence |", "|---|---:|---:|"]
    for expert in sorted(p.parent.parent.name for p in runs.glob(f"framepool*/tte-{tte}/eval-val")):
        pred = read_predictions(runs / expert / f"tte-{tte}" / "eval-val" / "predictions.csv")
        if sorted(pred) != keys:
            continue
        v = np.stack([pred[k][1] for k in keys])
        evidence = t + np.concatenate([np.zeros((len(y), 1)), np.maximum(v[:, 1:] - v[:, :1], 0)], axis=1)
        lines.append(f"| {expert} + trajectory | {macro_f1(y, (t + v).argmax(1)):.3f} "
                     f"| {macro_f1(y, evidence.argmax(1)):.3f} |")
    return lines + [""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("studies", nargs="+", type=Path, help="anticipation_study.py output folders")
    ap.add_argument("--tte", type=int, default=20)
    ap.add_argument("--clip", type=int, default=8, help="frames a clip net sees (the study's --clip-frames)")
    a = ap.parse_args()
    for study in a.studies:
        print("\n".join(study_report(study, a.tte, a.clip)))


if __name__ == "__main__":
    main()
